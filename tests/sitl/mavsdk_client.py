"""Small helpers around MAVSDK 4's native Python binding (``pip install mavsdk`` >= 4).

Not the old gRPC MAVSDK-Python: there is no ``System().connect()`` and no
``mavsdk_server``. The 4.x binding wraps libcmavsdk with ctypes; every call is
blocking (an ``mavsdk.asyncio`` twin exists) and plugins are built on a
``System``::

    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.telemetry import Telemetry

    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    mavsdk.add_any_connection("udpin://0.0.0.0:14540")
    system = mavsdk.first_autopilot(5.0)          # None on timeout
    print(Telemetry(system).position())
    mavsdk.destroy()                              # stops its threads and its setpoint stream

:class:`MavsdkSession` does exactly that and destroys the instance when the
``with`` block ends, before the SITL fixture stops the simulator.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk, System
from mavsdk.plugins.action import Action
from mavsdk.plugins.info import Info
from mavsdk.plugins.offboard import Offboard
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry

T = TypeVar("T")


def udpin_url(port: int) -> str:
    """MAVSDK 4 URL to listen on ``port`` (what PX4 SITL's API link sends to)."""
    return f"udpin://0.0.0.0:{port}"


def wait_until(fn: Callable[[], T | None], timeout_s: float, what: str, poll_s: float = 0.02) -> T:
    """Poll ``fn`` until it returns something truthy; fail with ``what`` after ``timeout_s``.

    Exceptions from ``fn`` count as "not yet" (a MAVSDK getter raises until the
    first answer), the last one is shown on failure.
    """
    deadline = time.monotonic() + timeout_s
    last: Any = None
    while True:
        try:
            last = fn()
            if last:
                return last
        except Exception as e:  # retried, reported below
            last = e
        if time.monotonic() >= deadline:
            raise AssertionError(f"waited {timeout_s} s in vain for {what}; last: {last!r}")
        time.sleep(poll_s)


def quaternion_to_euler_deg(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Z-Y-X (yaw, pitch, roll) Euler angles of a unit quaternion, in degrees (roll, pitch, yaw)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def angle_diff_deg(a: float, b: float) -> float:
    """|a - b| on the circle, in degrees."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


class Recorder:
    """Collects the values of a MAVSDK subscription (callbacks run on MAVSDK's thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[tuple[float, Any]] = []

    def __call__(self, value: Any, _user_data: Any = None) -> None:
        with self._lock:
            self._items.append((time.monotonic(), value))

    def values(self) -> list[Any]:
        with self._lock:
            return [v for _, v in self._items]

    def changes(self) -> list[Any]:
        """The recorded values with consecutive repeats collapsed."""
        out: list[Any] = []
        for v in self.values():
            if not out or out[-1] != v:
                out.append(v)
        return out


class MavsdkSession:
    """One MAVSDK instance (as a ground station) on one or more ``udpin`` ports.

    ``system`` is the first autopilot (``first_autopilot``); the plugins for it
    are made on first use. :meth:`close` (or leaving the ``with`` block)
    destroys the instance: its sockets close, its heartbeats and any Offboard
    setpoint stream stop at once.
    """

    def __init__(self, *ports: int, timeout_s: float = 5.0, wait_autopilot: bool = True) -> None:
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self._plugins: dict[str, Any] = {}
        self.system: System | None = None
        try:
            for port in ports:
                result = self.mavsdk.add_any_connection(udpin_url(port))
                if result != ConnectionResult.SUCCESS:
                    raise RuntimeError(f"add_any_connection({udpin_url(port)}) -> {result.name}")
            if wait_autopilot:
                self.system = self.mavsdk.first_autopilot(timeout_s)
                if self.system is None:
                    raise AssertionError(f"no autopilot on ports {ports} within {timeout_s} s")
        except BaseException:
            self.close()
            raise

    def _plugin(self, cls: Callable[[System], T]) -> T:
        name = getattr(cls, "__name__", repr(cls))
        if name not in self._plugins:
            assert self.system is not None, "no system"
            self._plugins[name] = cls(self.system)
        return self._plugins[name]

    @property
    def telemetry(self) -> Telemetry:
        return self._plugin(Telemetry)

    @property
    def action(self) -> Action:
        return self._plugin(Action)

    @property
    def offboard(self) -> Offboard:
        return self._plugin(Offboard)

    @property
    def param(self) -> Param:
        return self._plugin(Param)

    @property
    def info(self) -> Info:
        return self._plugin(Info)

    def wait_connected(self, timeout_s: float = 3.0) -> None:
        assert self.system is not None
        wait_until(self.system.is_connected, timeout_s, "is_connected()")

    def close(self) -> None:
        self._plugins.clear()
        self.system = None
        self.mavsdk.destroy()

    def __enter__(self) -> MavsdkSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
