"""Benchmark of one companion control tick, in process: prints figures, asserts nothing.

    .venv/bin/python bench/companion_tick.py      (about 30 s)

Times, in CPU microseconds per call (``time.process_time``; median of repeats, each the
mean over a batch of about 0.2 s), the parts of :meth:`companion.runtime.loop.FlightLoop._send`
for the ``x500_quadx`` airframe and gains flying the paper's leader reference
(:class:`companion.control.references.PaperLeaderReference`), cycling through 500
precomputed ticks (t = 0..100 s, the vehicle 0.3..2 m off the reference so that the
error clamp, the limits and the anti-windup all take turns):

- ``ControlStep.step``: the position law and the wire thrust;
- ``SetpointGuard.filter``;
- ``RunLogs.row`` (one loop.csv row, written to a temporary folder);
- ``SET_ATTITUDE_TARGET, pymavlink``: pymavlink's ``set_attitude_target_send`` on a
  ``MAVLink`` object whose file is a dummy (pack and CRC only);
- ``SET_ATTITUDE_TARGET, attitude_packet``: the same packet from
  :func:`companion.link.attitude_packet.pack_attitude_target`;
- ``PymavlinkLink.send_attitude``: the link's whole send path (pack, the dummy file's
  write instead of ``sendto``, the tlog record to a temporary file);
- ``tick``: all of the above in the order of a tick (control, guard, send, track, row);
- ``tick until the set-point is out``: its part before and with ``send_attitude``
  (control, guard, send), the lockstep critical path; track and row come after.
"""

from __future__ import annotations

import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import machine_line, per_call_us  # noqa: E402

from companion.control.gains import load_gains, position_params  # noqa: E402
from companion.control.references import PaperLeaderParams, PaperLeaderReference  # noqa: E402
from companion.link import pymavlink_link  # noqa: E402
from companion.link.api import AttitudeCommand  # noqa: E402
from companion.link.attitude_packet import pack_attitude_target  # noqa: E402
from companion.link.profiles import PX4  # noqa: E402
from companion.link.telemetry import VehicleState  # noqa: E402
from companion.runtime.guard import SetpointGuard  # noqa: E402
from companion.runtime.logs import RunLogs  # noqa: E402
from companion.runtime.loop import ControlStep  # noqa: E402
from uavcore.airframe import load_airframe  # noqa: E402
from uavcore.rotation import euler_zyx_from_quat, quat_from_euler_zyx  # noqa: E402

AIRFRAME = "x500_quadx"
RATE_HZ = 50.0
TICKS = 500
"""Precomputed ticks the timed calls cycle through."""


class _NullFile:
    """A file that swallows writes (pymavlink's ``MAVLink(file)``)."""

    def write(self, data: bytes) -> int:
        return len(data)


class _FakeConn:
    """What :class:`PymavlinkLink` needs of a pymavlink connection to send."""

    def __init__(self, mav: Any) -> None:
        self.mav = mav


def _cycle(items: list[Any]) -> Callable[[], Any]:
    """A function returning the next item of ``items`` on each call (wrapping)."""
    state = {"i": 0}

    def nxt() -> Any:
        i = state["i"]
        state["i"] = (i + 1) % len(items)
        return items[i]

    return nxt


def _ticks() -> list[tuple[VehicleState, Any]]:
    """(state, reference sample) of each precomputed tick (see the module docstring)."""
    ref = PaperLeaderReference(PaperLeaderParams())
    rng = np.random.default_rng(7)
    out = []
    for t in np.linspace(0.0, 100.0, TICKS):
        r = ref.sample(float(t))
        off = rng.normal(size=3)
        off *= rng.uniform(0.3, 2.0) / np.linalg.norm(off)
        q = quat_from_euler_zyx(*rng.normal(scale=0.1, size=3))
        state = VehicleState(
            pos_ned_m=r.pos_ned_m + off,
            vel_ned_m_s=r.vel_ned_m_s + rng.normal(scale=0.3, size=3),
            q_frd_to_ned=q,
            euler_rad=euler_zyx_from_quat(q),
            time_boot_ms=int(t * 1000),
        )
        out.append((state, r))
    return out


def main() -> int:
    af = load_airframe(ROOT / "configs" / "vehicles" / f"{AIRFRAME}.toml")
    gains = load_gains(ROOT / "configs" / "gains" / f"{AIRFRAME}.toml")
    pp = position_params(gains, af)
    period_s = 1.0 / RATE_HZ
    control = ControlStep(pp, period_s)
    guard = SetpointGuard(pp.max_tilt_rad + 0.1)
    ticks = _ticks()
    results = [control.step(s, r, period_s) for s, r in ticks]
    nxt_tick = _cycle(ticks)
    nxt_res = _cycle(results)

    mav = pymavlink_link.mavutil.mavlink.MAVLink(_NullFile(), srcSystem=1, srcComponent=191)
    tmp = tempfile.TemporaryDirectory(prefix="bench_tick_")
    link = pymavlink_link.PymavlinkLink(
        "udpout:127.0.0.1:9", 1, PX4, tlog_path=Path(tmp.name) / "t.tlog"
    )
    link._conn = _FakeConn(pymavlink_link.mavutil.mavlink.MAVLink(_NullFile(), 1, 191))
    link._conn.mav.set_send_callback(link._on_send)
    link._tlog = link.tlog_path.open("wb")  # type: ignore[union-attr]
    logs = RunLogs(Path(tmp.name), "bench", echo=False)

    def do_control() -> object:
        s, r = nxt_tick()
        return control.step(s, r, period_s)

    def do_guard() -> object:
        res = nxt_res()
        return guard.filter(res.q_frd_to_ned, res.thrust)

    def terms_of(res: Any) -> dict[str, Any]:
        o = res.output
        return {
            "thrust_norm": o.setpoint.thrust_norm,
            "error": o.error_ned_m,
            "vel_des": o.vel_des_ned_m_s,
            "chi1": o.chi1,
            "chi2": o.chi2,
            "saturation": o.saturation,
        }

    rows = [
        (s, r, res, guard.filter(res.q_frd_to_ned, res.thrust)[0], terms_of(res))
        for (s, r), res in zip(ticks, results, strict=True)
    ]
    nxt_row = _cycle(rows)

    def do_row() -> None:
        s, r, _, sp, terms = nxt_row()
        logs.row(1.0, 1000, "mission", s.pos_ned_m, s.vel_ned_m_s, s.euler_rad, r.pos_ned_m,
                 r.vel_ned_m_s, sp.q_frd_to_ned, sp.thrust, terms, "ok")  # fmt: skip

    def do_pack() -> None:
        sp = nxt_row()[3]
        q = [float(x) for x in sp.q_frd_to_ned]
        mav.set_attitude_target_send(123456, 1, 1, 7, q, 0.0, 0.0, 0.0, sp.thrust)

    def do_packer() -> None:
        sp = nxt_row()[3]
        q = sp.q_frd_to_ned.tolist()
        pack_attitude_target(0, 1, 191, 123456, 1, 1, 7, q, (0.0, 0.0, 0.0), sp.thrust)

    def do_send() -> None:
        sp = nxt_row()[3]
        link.send_attitude(AttitudeCommand(123456, sp.q_frd_to_ned, sp.thrust))

    def do_tick() -> None:
        s, r = nxt_tick()
        res = control.step(s, r, period_s)
        sp, reason = guard.filter(res.q_frd_to_ned, res.thrust)
        link.send_attitude(AttitudeCommand(123456, sp.q_frd_to_ned, sp.thrust))
        logs.track(s.pos_ned_m, r.pos_ned_m)
        logs.row(1.0, 1000, "mission", s.pos_ned_m, s.vel_ned_m_s, s.euler_rad, r.pos_ned_m,
                 r.vel_ned_m_s, sp.q_frd_to_ned, sp.thrust, terms_of(res),
                 reason or "ok")  # fmt: skip

    def do_until_sent() -> None:
        s, r = nxt_tick()
        res = control.step(s, r, period_s)
        sp, _ = guard.filter(res.q_frd_to_ned, res.thrust)
        link.send_attitude(AttitudeCommand(123456, sp.q_frd_to_ned, sp.thrust))

    print(f"machine: {machine_line()}")
    print(
        f"companion tick: {AIRFRAME}, paper leader reference, {TICKS} ticks cycled; "
        "CPU us per call, median of 7 repeats"
    )
    print()
    print(f"{'part':<38} {'CPU us/call':>12}")
    print("-" * 51)
    for name, fn in (
        ("ControlStep.step", do_control),
        ("SetpointGuard.filter", do_guard),
        ("RunLogs.row", do_row),
        ("SET_ATTITUDE_TARGET, pymavlink", do_pack),
        ("SET_ATTITUDE_TARGET, attitude_packet", do_packer),
        ("PymavlinkLink.send_attitude", do_send),
        ("tick (all of the above + track)", do_tick),
        ("tick until the set-point is out", do_until_sent),
    ):
        print(f"{name:<38} {per_call_us(fn, clock=time.process_time):>12.1f}")
    logs.close()
    link.close()
    tmp.cleanup()
    print()
    print("(the machine is shared, so compare figures from one run only)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
