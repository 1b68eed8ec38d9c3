"""Starting, watching and always stopping the processes of a fleet run.

:func:`run_fleet` starts the SITL, waits until its last API port is bound, starts one
companion per vehicle, prints a progress line every ``progress_s`` of wall time
(simulated time and speed from the SITL's own progress line, each member's phase and
position from its output), and ends when every companion has exited, on the wall
``timeout_s``, when the SITL dies, or on Ctrl-C. Then it stops what still runs (SIGINT,
SIGTERM, SIGKILL, each with a bounded wait) and writes ``run.json``.

No orphans: every child is started with ``PR_SET_PDEATHSIG`` (Linux), so it gets SIGTERM
if the launcher itself dies, and is stopped by PID in a ``finally``. A companion that
crashes does not stop the run: its autopilot fails safe and the troop goes on (the
member's exit status is recorded and fails the report). Ctrl-C makes every companion
command its ``[failsafe] on_signal`` (land) and exit; the SITL runs until they have
exited (at most ``SIGNAL_GRACE_S``), then everything is stopped; a second Ctrl-C stops
at once.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import re
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import IO

from fleet.setup import RunPlan
from uavcore.localhost import stop_process

NORMAL_END = "all companions exited"
"""run.json ``reason`` of a run that ended by itself (every companion exited; the report
reads it, fleet/report/integrity.py)."""
SIGNAL_GRACE_S = 30.0
"""After Ctrl-C, wall seconds the companions get to command their safe state and exit."""
_PR_SET_PDEATHSIG = 1
_SITL_READY = "vehicle i: API UDP"
"""In sitl-sim's first line, printed once every socket is bound."""
_SITL_LINE = re.compile(r"t=\s*([\d.]+)s\s+x\s*([\d.]+)")
_PHASE_LINE = re.compile(r"phase (\w+)")
_POS_LINE = re.compile(r"(\w+): pos \(([-\d.]+), ([-\d.]+), ([-\d.]+)\) m")


MEMBER_NICE = 5
"""With a wall clock (real time, speed-up), companions run this much nicer than the SITL:
the world keeps time first. On 2 cores a large fleet's companions all wake at each tick
and, at equal priority, delay the SITL's frames (28 vehicles: the SITL fell to x0.96;
x1.00 with this). A late companion is what a slow companion computer does, and the troop
copes with it; a world that falls behind the wall clock is not physical. Lockstep does
not need it: there the SITL and the companions take turns."""


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    os.setpgrp()  # Ctrl-C in the terminal reaches the launcher only; it decides


def _member_preexec(nice: int) -> Callable[[], None]:
    def preexec() -> None:  # pragma: no cover - runs in the child
        _die_with_parent()
        if nice:
            with contextlib.suppress(OSError):
                os.nice(nice)

    return preexec


@dataclass
class Child:
    """A started process with its output file."""

    name: str
    proc: subprocess.Popen[bytes]
    out_path: Path
    _fh: IO[bytes] | None = None
    _pos: int = 0
    lines: list[str] = field(default_factory=list)

    def new_lines(self) -> list[str]:
        """Lines written since the last call."""
        try:
            with self.out_path.open("rb") as f:
                f.seek(self._pos)
                data = f.read()
        except OSError:
            return []
        cut = data.rfind(b"\n") + 1
        self._pos += cut
        new = data[:cut].decode("utf-8", errors="replace").splitlines()
        self.lines = (self.lines + new)[-200:]
        return new

    def stop(self, grace_s: float = 5.0) -> int | None:
        """SIGINT, SIGTERM, SIGKILL by PID, each with a bounded wait; the exit status."""
        stop_process(self.proc, grace_s)
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        return self.proc.returncode


def start_child(name: str, cmd: list[str], out_path: Path, cwd: Path, nice: int = 0) -> Child:
    """Start ``cmd`` with stdout+stderr to ``out_path`` (dies with the launcher), ``nice``
    steps below the launcher's priority."""
    fh = out_path.open("wb")
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=fh, stderr=subprocess.STDOUT,
                            preexec_fn=_member_preexec(nice))  # fmt: skip
    return Child(name, proc, out_path, fh)


@dataclass
class MemberStatus:
    phase: str = "starting"
    pos: tuple[float, float, float] | None = None


@dataclass
class FleetOutcome:
    """How the run ended."""

    reason: str
    member_codes: list[int | None]
    sitl_code: int | None
    wall_s: float
    sim_s: float | None
    interrupted: bool
    signal: int | None = None
    """The first signal that interrupted the run (SIGINT: Ctrl-C, or SIGTERM)."""


def _progress_line(sim: tuple[float, float] | None, status: list[MemberStatus],
                   codes: list[int | None]) -> str:  # fmt: skip
    head = f"t = {sim[0]:7.1f} s (x{sim[1]:.1f})" if sim else "t = (world starting)"
    parts = []
    for i, (st, code) in enumerate(zip(status, codes, strict=True)):
        if code is not None:
            parts.append(f"m{i} exit {code}")
        elif st.pos is not None:
            p = st.pos
            parts.append(f"m{i} {st.phase} ({p[0]:.0f},{p[1]:.0f},{-p[2]:.0f}m)")
        else:
            parts.append(f"m{i} {st.phase}")
    if len(parts) > 6:  # big fleets: a summary of phases
        counts: dict[str, int] = {}
        for st, code in zip(status, codes, strict=True):
            key = f"exit {code}" if code is not None else st.phase
            counts[key] = counts.get(key, 0) + 1
        parts = [f"{v} {k}" for k, v in sorted(counts.items())]
    return f"{head}  " + "  ".join(parts)


def run_fleet(plan: RunPlan, timeout_s: float, progress_s: float = 2.0,
              quiet: bool = False) -> FleetOutcome:  # fmt: skip
    """Run ``plan``'s processes to the end (module docstring); returns how it ended."""
    out = plan.out
    cwd = Path.cwd()
    wall0 = time.monotonic()
    interrupted = {"count": 0, "signal": 0}

    def on_sigint(signum: int, _f: FrameType | None) -> None:
        interrupted["count"] += 1
        interrupted["signal"] = interrupted["signal"] or signum

    old = {s: signal.signal(s, on_sigint) for s in (signal.SIGINT, signal.SIGTERM)}
    sitl: Child | None = None
    members: list[Child] = []
    status = [MemberStatus() for _ in range(plan.vehicles)]
    sim: tuple[float, float] | None = None
    reason = NORMAL_END
    signalled_at: float | None = None
    try:
        sitl = start_child("sitl", plan.sitl_cmd, out / "sitl.out", cwd)
        # ready once it says so: it prints its port line after binding every socket. A
        # bound port alone could be another process's (e.g. a sitl-sim started by hand)
        deadline = time.monotonic() + 60.0
        while not any(_SITL_READY in line for line in sitl.new_lines()):
            if sitl.proc.poll() is not None:
                sitl.new_lines()
                raise RuntimeError("sitl-sim exited at start:\n" + "\n".join(sitl.lines[-20:]))
            if time.monotonic() > deadline:
                raise RuntimeError("sitl-sim did not bind its ports within 60 s")
            time.sleep(0.05)
        nice = 0 if plan.clock.kind == "lockstep" else MEMBER_NICE
        for i, cmd in enumerate(plan.member_cmds):
            members.append(start_child(f"member{i}", cmd, out / f"member{i}.out", cwd, nice))
        next_progress = time.monotonic() + progress_s
        while True:
            time.sleep(0.1)
            for line in sitl.new_lines():
                m = _SITL_LINE.search(line)
                if m:
                    sim = (float(m.group(1)), float(m.group(2)))
            for i, c in enumerate(members):
                for line in c.new_lines():
                    pm = _PHASE_LINE.search(line)
                    if pm:
                        status[i].phase = pm.group(1)
                    pp = _POS_LINE.search(line)
                    if pp:
                        status[i].pos = (float(pp.group(2)), float(pp.group(3)),
                                         float(pp.group(4)))  # fmt: skip
            codes = [c.proc.poll() for c in members]
            if all(code is not None for code in codes):
                break
            if sitl.proc.poll() is not None:
                reason = f"sitl-sim exited ({sitl.proc.returncode})"
                break
            now = time.monotonic()
            if now - wall0 > timeout_s:
                reason = f"timeout: still running after {timeout_s:.0f} s of wall time"
                break
            if interrupted["count"] and signalled_at is None:
                signalled_at = now
                by = _signal_name(interrupted["signal"])
                reason = f"interrupted ({by}): companions asked to land"
                print(f"fleet: interrupted ({by}); asking every companion to land (Ctrl-C "
                      "again to stop at once)", flush=True)  # fmt: skip
                for c in members:
                    if c.proc.poll() is None:
                        with contextlib.suppress(ProcessLookupError):
                            os.kill(c.proc.pid, signal.SIGINT)
            if interrupted["count"] > 1 or (
                signalled_at is not None and now - signalled_at > SIGNAL_GRACE_S
            ):
                reason = f"interrupted ({_signal_name(interrupted['signal'])}): stopped"
                break
            if not quiet and now >= next_progress:
                next_progress = now + progress_s
                print(_progress_line(sim, status, codes), flush=True)
    finally:
        for c in members:
            c.stop(grace_s=5.0)
        sitl_code = sitl.stop(grace_s=5.0) if sitl is not None else None
        for s, h in old.items():
            signal.signal(s, h)
        if plan.port_lease is not None:
            plan.port_lease.release()  # the ports are free again
    wall = time.monotonic() - wall0
    codes = [c.proc.returncode for c in members]
    # the SITL's own log, not its last progress line (every 2 s of wall time: up to
    # 20 simulated s behind the end at x10)
    sim_s = _sim_time(out / "sitl") or (sim[0] if sim else None)
    outcome = FleetOutcome(reason, codes, sitl_code, wall, sim_s, interrupted["count"] > 0,
                           interrupted["signal"] or None)  # fmt: skip
    write_run_json(plan, outcome)
    return outcome


def write_run_json(plan: RunPlan, o: FleetOutcome) -> Path:
    """``run.json``: what ran and how it ended (the report reads it)."""
    sim_s = _sim_time(plan.out / "sitl") or o.sim_s
    data = {
        "mission": "mission.toml",
        "mission_name": plan.mission.mission.name,
        "vehicles": plan.vehicles,
        "clock": plan.clock.kind,
        "speedup": plan.clock.factor if plan.clock.kind == "speedup" else None,
        "port_offset": plan.port_offset,
        "wall_time_s": round(o.wall_s, 3),
        "sim_time_s": sim_s,
        "reason": o.reason,
        "interrupted": o.interrupted,
        "signal": _signal_name(o.signal) if o.signal else None,
        "sitl_dir": "sitl",
        "sitl_exit_code": o.sitl_code,
        "members": [
            {"member": i, "dir": f"member{i}", "config": f"member{i}.toml", "exit_code": c}
            for i, c in enumerate(o.member_codes)
        ],
        "faults": [{"member": m, "exit_at_s": t_s} for m, t_s in plan.fault_exits],
    }
    p = plan.out / "run.json"
    p.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return p


def _signal_name(signum: int) -> str:
    """``Ctrl-C`` for SIGINT, else the signal's name (``SIGTERM``)."""
    if signum == signal.SIGINT:
        return "Ctrl-C"
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _sim_time(sitl_dir: Path) -> float | None:
    """Last simulated time in the SITL's vehicle0.csv [s] (None without it)."""
    p = sitl_dir / "vehicle0.csv"
    try:
        with p.open("rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 4096))
            last = f.read().decode(errors="replace").strip().splitlines()[-1]
        return float(last.split(",")[0])
    except (OSError, ValueError, IndexError):
        return None
