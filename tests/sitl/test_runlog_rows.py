"""RunLog's state rows: the direct row formatting and the taken-then-written rows write the
same bytes as the csv.writer code they replaced (frozen copy below)."""

from __future__ import annotations

import csv
import math
import random
from pathlib import Path

import numpy as np

from sitl_sim.runlog import STATE_COLUMNS, RunLog

_Rows = list[tuple[float, np.ndarray, np.ndarray, list, list]]


def _reference_rows(path: Path, rows: _Rows) -> None:
    """``RunLog.state`` as it was (csv.writer of f-string fields), one file per vehicle."""
    n = rows[0][1].shape[0]
    files = [(path / f"vehicle{i}.csv").open("w", newline="") for i in range(n)]
    writers = [csv.writer(fh) for fh in files]
    for w in writers:
        w.writerow(STATE_COLUMNS)
    for t_s, state, pwm_us, armed, modes in rows:
        for i, w in enumerate(writers):
            x = state[i]
            w.writerow(
                [f"{t_s:.4f}"]
                + [f"{v:.6g}" for v in x[:13]]
                + [f"{v:.1f}" for v in pwm_us[i]]
                + [int(armed[i]), modes[i]]
            )
    for fh in files:
        fh.close()


_HOSTILE = [math.nan, math.inf, -math.inf, -0.0, 0.0, 1e-300, -1e300, 5e-324, 123456.5, 0.5]
_MODES = ["OFFBOARD", "AUTO.LAND", "", "a,b", 'q"uote', "line\nbreak", "cr\r", None, "Hold"]


def _value(rng: random.Random) -> float:
    if rng.random() < 0.15:
        return rng.choice(_HOSTILE)
    return rng.uniform(-1e4, 1e4) * 10.0 ** rng.randint(-8, 3)


def _pwm(rng: random.Random) -> float:
    return rng.choice([1000.0, 1499.95, 2000.0, math.nan, -0.04, rng.uniform(900, 2100)])


def _random_rows(rng: random.Random, n: int, count: int) -> _Rows:
    rows = []
    t = 0.0
    for _ in range(count):
        t += rng.choice([0.02, 0.004, 1e-7, 12345.678])
        state = np.array([[_value(rng) for _ in range(17)] for _ in range(n)])
        pwm = np.array([[_pwm(rng) for _ in range(4)] for _ in range(n)])
        armed = [rng.random() < 0.5 for _ in range(n)]
        modes = [rng.choice(_MODES) for _ in range(n)]
        rows.append((t, state, pwm, armed, modes))
    return rows


def test_state_rows_match_the_csv_writer_bytes(tmp_path: Path) -> None:
    rng = random.Random(5)
    for trial in range(20):
        n = rng.randint(1, 4)
        rows = _random_rows(rng, n, 60)
        ref, new = tmp_path / f"ref{trial}", tmp_path / f"new{trial}"
        ref.mkdir()
        _reference_rows(ref, rows)
        log = RunLog(new, n)
        for k, (t, state, pwm, armed, modes) in enumerate(rows):
            if k % 3 == 0:
                log.state(t, state, pwm, armed, modes)
            else:  # taken now, changed afterwards, written later: the values of the take
                log.take_state(t, state, pwm, armed, modes)
                state[:] = 7.0
                pwm[:] = 8.0
                if k % 5 == 0:
                    log.write_taken()
        log.close()
        for i in range(n):
            a = (ref / f"vehicle{i}.csv").read_bytes()
            b = (new / f"vehicle{i}.csv").read_bytes()
            assert a == b, (trial, i)


def test_take_state_advances_the_schedule(tmp_path: Path) -> None:
    log = RunLog(tmp_path, 1)
    assert log.state_due(0.0)
    log.take_state(0.0, np.zeros((1, 17)), np.zeros((1, 4)), [False], ["Hold"])
    assert not log.state_due(0.01)
    assert log.state_due(0.02)
    log.close()
    lines = (tmp_path / "vehicle0.csv").read_bytes().split(b"\r\n")
    assert len(lines) == 3 and lines[1].startswith(b"0.0000,0,0,0,")
