"""Fleet benchmarks: whole troop runs through the launcher, as users run them.

Prints (issue 7, item 5):

(a) the paper obstacle mission (configs/missions/paper_obstacles.toml), three vehicles,
    lockstep: real-time factor = simulated s / wall s of the whole run (take-off to
    landing, SITL + 3 companions + swarm links), median of ``--repeats`` runs;
(b) the largest fleet that holds at least 1.0x real time: a hover mission (diamond shape,
    15 m spacing, 20 s hover) for N = 3, 5, 8, 12, ... vehicles in lockstep, one companion
    process per vehicle with the SITL's full default telemetry; the last N with a
    real-time factor >= 1 (lockstep runs as fast as the processes allow, so >= 1 means
    the fleet can keep up with the wall clock);
(c) memory per companion process: resident set size (VmRSS) of every companion, sampled
    every 0.5 s during the runs; median of the per-process peaks.

    .venv/bin/python bench/fleet.py [--repeats 3] [--max-vehicles 24] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._common import machine_line  # noqa: E402
from fleet.launch import FleetOutcome, run_fleet  # noqa: E402
from fleet.setup import ClockChoice, RunPlan, prepare_run  # noqa: E402

HOVER_MISSION = """
[mission]
name = "bench_hover"
[origin]
lat_deg = 47.397742
lon_deg = 8.545594
alt_amsl_m = 488.0
[takeoff]
altitude_m = 10.0
climb_speed_m_s = 2.0
settle_s = 1.0
[reference]
kind = "hover"
[reference.hover]
duration_s = 20.0
[formation]
vehicles = 3
shape = "diamond"
spacing_m = 15.0
[landing]
descent_speed_m_s = 2.0
"""


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


class RssSampler:
    """Peak VmRSS [KiB] of every companion process of the running fleet."""

    def __init__(self) -> None:
        self.peaks: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        import subprocess

        while not self._stop.wait(0.5):
            out = subprocess.run(["pgrep", "-f", "companion --config"],
                                 capture_output=True, text=True).stdout  # fmt: skip
            for tok in out.split():
                pid = int(tok)
                rss = _rss_kib(pid)
                if rss is not None:
                    self.peaks[pid] = max(self.peaks.get(pid, 0), rss)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def one_run(mission: Path, out: Path, vehicles: int | None, timeout_s: float) -> tuple[
    RunPlan, FleetOutcome
]:  # fmt: skip
    plan = prepare_run(mission, out, ClockChoice("lockstep"), vehicles)
    o = run_fleet(plan, timeout_s, quiet=True)
    return plan, o


def rtf(o: FleetOutcome) -> float:
    return (o.sim_s or 0.0) / o.wall_s if o.wall_s > 0 else 0.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-vehicles", type=int, default=24)
    ap.add_argument("--quick", action="store_true", help="one repeat, fleet sizes 3, 8 only")
    args = ap.parse_args()
    print(f"machine: {machine_line()}")
    sampler = RssSampler()
    with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmp, sampler:
        tmpd = Path(tmp)
        repeats = 1 if args.quick else args.repeats
        factors = []
        for r in range(repeats):
            _, o = one_run(ROOT / "configs" / "missions" / "paper_obstacles.toml",
                           tmpd / f"paper{r}", None, 900.0)  # fmt: skip
            ok = all(c == 0 for c in o.member_codes)
            factors.append(rtf(o))
            note = "" if ok else f" (a companion failed: {o.member_codes})"
            print(f"(a) run {r + 1}/{repeats}: {o.sim_s:.1f} s simulated in {o.wall_s:.1f} s "
                  f"wall, x{factors[-1]:.2f}{note}", flush=True)  # fmt: skip
        print(f"(a) paper_obstacles, 3 vehicles, lockstep: real-time factor median "
              f"x{statistics.median(factors):.2f} (target >= 25)")  # fmt: skip
        mission = tmpd / "hover.toml"
        mission.write_text(HOVER_MISSION)
        sizes = [3, 8] if args.quick else [n for n in (3, 5, 8, 12, 16, 24, 32, 50)
                                           if n <= args.max_vehicles]  # fmt: skip
        best = 0
        print("(b)  vehicles  sim_s   wall_s   x real time  exit codes ok")
        for n in sizes:
            _, o = one_run(mission, tmpd / f"hover{n}", n, 600.0 + 30.0 * n)
            f = rtf(o)
            ok = all(c == 0 for c in o.member_codes)
            print(f"(b)  {n:8d}  {o.sim_s or 0:5.1f}  {o.wall_s:7.1f}  {f:11.2f}  {ok}",
                  flush=True)  # fmt: skip
            if f >= 1.0 and ok:
                best = n
            else:
                break
        print(f"(b) largest fleet at >= 1.0x real time (lockstep, one companion per vehicle): "
              f"{best} vehicles (target >= 50)")  # fmt: skip
    peaks = sorted(sampler.peaks.values())
    if peaks:
        med = statistics.median(peaks) / 1024
        print(f"(c) companion RSS: median of per-process peaks {med:.1f} MiB, max "
              f"{peaks[-1] / 1024:.1f} MiB over {len(peaks)} processes")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
