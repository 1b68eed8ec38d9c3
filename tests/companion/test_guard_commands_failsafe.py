"""Setpoint guard, command resend policy, failsafe detection (pure, fast)."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest

from companion.link.api import CommandResult
from companion.link.commands import CommandTracker
from companion.link.profiles import ARDUPILOT, PX4
from companion.link.telemetry import TelemetrySnapshot
from companion.runtime.failsafe import ExitCode, FailsafeKind, FailsafeMonitor
from companion.runtime.guard import SetpointGuard, check, tilt_rad
from uavcore.rotation import quat_from_euler_zyx

MAX_TILT = math.radians(35.0)
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("q", "thrust", "why"),
    [
        ([math.nan, 0, 0, 0], 0.5, "non-finite"),
        ([1.0, 0, 0, 0], math.inf, "non-finite"),
        ([1.01, 0, 0, 0], 0.5, "norm"),
        ([0.5, 0, 0, 0], 0.5, "norm"),
        ([1.0, 0, 0, 0], -0.01, "thrust"),
        ([1.0, 0, 0, 0], 1.2, "thrust"),
        (list(quat_from_euler_zyx(math.radians(50), 0, 0)), 0.5, "tilt"),
        ([1.0, 0, 0], 0.5, "shape"),
    ],
)
def test_guard_rejects(q: list[float], thrust: float, why: str) -> None:
    reason = check(np.array(q), thrust, MAX_TILT)
    assert reason is not None and why in reason


def test_guard_passes_and_holds_the_last_good() -> None:
    g = SetpointGuard(MAX_TILT)
    q = quat_from_euler_zyx(0.1, -0.2, 2.0)
    sp, reason = g.filter(q * (1 + 5e-4), 0.6)
    assert reason is None and np.linalg.norm(sp.q_frd_to_ned) == pytest.approx(1.0, abs=1e-12)
    bad, reason = g.filter(np.array([math.nan, 0, 0, 0]), 0.6)
    assert reason is not None and bad == sp and g.consecutive == 1 and g.rejected == 1
    g.filter(q, 0.5)
    assert g.consecutive == 0
    assert tilt_rad(quat_from_euler_zyx(0.3, 0.0, 1.0)) == pytest.approx(0.3)


def test_guard_without_a_good_one_sends_idle() -> None:
    sp, reason = SetpointGuard(MAX_TILT).filter(np.array([0.0, 0.0, 0.0, 0.0]), 0.5)
    assert reason is not None and sp.thrust == 0.0 and list(sp.q_frd_to_ned) == [1, 0, 0, 0]


class _Sent(list[tuple[int, tuple[float, ...], int]]):
    def __call__(self, cmd: int, params: tuple[float, ...], conf: int) -> None:
        self.append((cmd, params, conf))


def test_commands_resend_three_times_then_timeout() -> None:
    sent = _Sent()
    tr = CommandTracker(sent)
    fut = tr.submit(400, [1.0], 0.0)
    assert len(sent) == 1 and sent[0][1] == (1.0, 0, 0, 0, 0, 0, 0)
    for t in (0.4, 0.51, 1.02, 1.53):
        tr.tick(t)
    assert [s[2] for s in sent] == [0, 1, 2, 3] and not fut.done()
    tr.tick(2.04)
    assert fut.result() is CommandResult.TIMEOUT and tr.pending() == 0


def test_commands_ack_in_progress_and_supersede() -> None:
    sent = _Sent()
    tr = CommandTracker(sent)
    fut = tr.submit(176, [1, 6], 0.0)
    assert tr.on_ack(176, 5, 0.1)  # IN_PROGRESS: wait 3 s
    tr.tick(2.0)
    assert len(sent) == 1 and not fut.done()
    assert tr.on_ack(176, 0, 2.5) and fut.result() is CommandResult.ACCEPTED
    a = tr.submit(400, [1], 3.0)
    b = tr.submit(400, [1], 3.1)
    assert a.result() is CommandResult.CANCELLED and not b.done()
    tr.on_ack(400, 1, 3.2)
    assert b.result() is CommandResult.TEMPORARILY_REJECTED and not b.result().ok
    assert not tr.on_ack(22, 0, 3.3)  # nothing pending for it


def _snap(**kw: object) -> TelemetrySnapshot:
    return TelemetrySnapshot(**kw)  # type: ignore[arg-type]


def test_failsafe_stale_uses_wall_time() -> None:
    m = FailsafeMonitor(PX4, stale_s=1.0)
    assert m.check(_snap(), 100.0, in_control=False) is None  # no position yet
    s = _snap(position_wall_s=10.0, base_mode=157, custom_mode=PX4.offboard_mode)
    assert m.check(s, 10.9, in_control=True) is None
    f = m.check(s, 11.2, in_control=True)
    assert f is not None and f.kind is FailsafeKind.STALE and f.exit_code == ExitCode.STALE


def test_failsafe_takeover() -> None:
    m = FailsafeMonitor(PX4, stale_s=1.0)
    loiter = _snap(position_wall_s=0.0, base_mode=157, custom_mode=PX4.hold_mode)
    assert m.check(loiter, 0.1, in_control=False) is None
    f = m.check(loiter, 0.1, in_control=True)
    assert f is not None and f.kind is FailsafeKind.TAKEOVER and "AUTO.LOITER" in f.reason
    disarmed = _snap(position_wall_s=0.0, base_mode=29, custom_mode=PX4.offboard_mode)
    f = m.check(disarmed, 0.1, in_control=True)
    assert f is not None and "disarmed" in f.reason
    assert m.check(disarmed, 0.1, in_control=True, expect_armed=False) is None
    ap = FailsafeMonitor(ARDUPILOT, 1.0)
    f = ap.check(_snap(base_mode=209, custom_mode=5), 0.0, in_control=True)
    assert f is not None and "LOITER" in f.reason


def test_failsafe_signal_first() -> None:
    m = FailsafeMonitor(PX4, stale_s=1.0)
    m.on_signal(signal.SIGTERM)
    m.on_signal(signal.SIGINT)  # the first one counts
    f = m.check(_snap(), 0.0, in_control=False)
    assert f is not None and f.kind is FailsafeKind.SIGNAL and f.exit_code == 143
