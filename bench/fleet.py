"""Fleet benchmarks: whole troop runs through the launcher, as users run them.

Prints (issue 7, item 5):

(a) the paper obstacle mission (configs/missions/paper_obstacles.toml), three vehicles,
    lockstep: real-time factor = simulated s / wall s, median of ``--repeats`` runs, both
    of the whole run (launch to the last exit: process start-up, take-off to landing, SITL
    + 3 companions + swarm links) and in flight (the SITL's own loop factor: from the
    world's start, once every companion has sent its first setpoint, to its stop);
(b) the largest fleet that holds at least 1.0x real time: a hover mission (diamond shape,
    15 m spacing, 20 s hover; far peers beyond ``--far-peer-m`` at 2 Hz, docs/swarm.md)
    for N = 3, 5, 8, 12, 16, 20, 24, 28, 32, 36, 40, 44, 50 vehicles in
    lockstep, one companion process per vehicle with the SITL's full default telemetry;
    the last N whose in-flight factor is >= 1 (lockstep runs as fast as the processes
    allow, so >= 1 means the fleet can keep up with the wall clock once flying; start-up
    of N processes, ~0.5 s of CPU each, is in the whole-run column); then that N once
    more with the real-time clock, as a check that the fleet flies it at 1x (the SITL's
    kept factor in flight, from every companion's first setpoint on; the share of its
    50 Hz ticks every companion ran; every companion's exit code), stepping down while
    it does not;
(c) memory per companion process: resident set size (VmRSS) of every companion, sampled
    every 0.2 s during the runs; median of the per-process peaks.

After every run it also prints the CPU time per simulated second of the SITL and of the
median companion (user + system), which says where a run's time goes: of the whole run
(sampled from /proc, start-up included), then in flight as each process counts it (the
SITL from the world's start, its end line; each companion from its first control tick,
summary.json ``loop_cpu``).

    .venv/bin/python bench/fleet.py [--repeats 3] [--max-vehicles 50] [--quick] [--sizes 24,28]
        [--far-peer-m 30]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench._common import machine_line  # noqa: E402
from fleet.launch import FleetOutcome, run_fleet  # noqa: E402
from fleet.setup import ClockChoice, prepare_run  # noqa: E402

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


_CLK_TCK = os.sysconf("SC_CLK_TCK")


def _proc_sample(pid: int) -> tuple[str, int, float] | None:
    """(kind "sitl"/"companion"/"", VmRSS [KiB], user+system CPU [s]) of ``pid``, or None."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    kind = "sitl" if "sitl_sim" in cmd else "companion" if "companion --config" in cmd else ""
    fields = stat.rsplit(")", 1)[1].split()
    cpu_s = (int(fields[11]) + int(fields[12])) / _CLK_TCK
    rss = next((int(ln.split()[1]) for ln in status.splitlines() if ln.startswith("VmRSS:")), 0)
    return kind, rss, cpu_s


class ProcSampler:
    """Every 0.2 s: peak VmRSS [KiB] and last CPU time [s] of this run's SITL and companions.

    CPU time is read from /proc while the process lives, so up to 0.2 s of a process's
    last moments is missed; over runs of tens of seconds that is a few per cent at most.
    """

    def __init__(self) -> None:
        self.peak_rss_kib: dict[int, int] = {}
        self.cpu_s: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        me = os.getpid()
        while not self._stop.wait(0.2):
            for pid in _descendants(me):
                got = _proc_sample(pid)
                if got is None or not got[0]:
                    continue
                kind, rss, cpu = got
                self.peak_rss_kib[pid] = max(self.peak_rss_kib.get(pid, 0), rss)
                self.cpu_s[pid] = (kind, cpu)

    def peak_rss_kib_of(self, kind: str) -> list[int]:
        """Peak VmRSS [KiB] of each process of ``kind``."""
        return [self.peak_rss_kib[p] for p, (k, _) in self.cpu_s.items() if k == kind]

    def cpu_of(self, kind: str) -> list[float]:
        """CPU seconds of each process of ``kind``."""
        return [c for k, c in self.cpu_s.values() if k == kind]

    def __enter__(self) -> ProcSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (children of children too), from /proc."""
    parent: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            parent[int(d)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parent.items() if pp == p]
        out += kids
        todo += kids
    return out


def cpu_line(tag: str, sampler: ProcSampler, sim_s: float, run_dir: Path) -> str:
    """CPU per simulated second [ms / simulated s], the SITL's and the median companion's:
    of the whole run (sampled from /proc: start-up included), then in flight as each
    process counts it (the SITL's end line, from the world's start; each member's
    summary.json ``loop_cpu``, from its first control tick), when they are there."""
    sitl = sum(sampler.cpu_of("sitl"))
    comp = sampler.cpu_of("companion")
    med = statistics.median(comp) if comp else 0.0
    line = (f"{tag} CPU per simulated s: SITL {1e3 * sitl / sim_s:.0f} ms, companion "
            f"{1e3 * med / sim_s:.0f} ms each (median of {len(comp)})")  # fmt: skip
    flight = flight_cpu(run_dir)
    if flight is not None:
        line += f"; in flight SITL {flight[0]:.0f} ms, companion {flight[1]:.1f} ms"
    return line


def flight_cpu(run_dir: Path) -> tuple[float, float] | None:
    """(the SITL's, the median member's) CPU per simulated second in flight [ms], as the
    processes count it, or None when a figure is missing."""
    try:
        text = (run_dir / "sitl.out").read_text(errors="replace")
    except OSError:
        return None
    found = _SITL_CPU.findall(text)
    per_member = member_loop_cpu(run_dir, "cpu_ms_per_loop_s")
    if not found or not per_member:
        return None
    return float(found[-1]), statistics.median(per_member)


def member_loop_cpu(run_dir: Path, key: str) -> list[float]:
    """Field ``key`` of each member's summary.json ``loop_cpu``, where it is recorded."""
    out = []
    for summary in sorted(run_dir.glob("member*/summary.json")):
        try:
            cpu = json.loads(summary.read_text()).get("loop_cpu") or {}
        except (OSError, ValueError):
            continue
        if cpu.get(key) is not None:
            out.append(float(cpu[key]))
    return out


def one_run(
    mission: Path, out: Path, vehicles: int | None, timeout_s: float, clock: str = "lockstep"
) -> tuple[FleetOutcome, ProcSampler]:
    """One fleet run (lockstep unless ``clock`` says "realtime"), its processes sampled."""
    plan = prepare_run(mission, out, ClockChoice(clock), vehicles)
    with ProcSampler() as sampler:
        o = run_fleet(plan, timeout_s, quiet=True)
    return o, sampler


def sitl_end(run_dir: Path) -> tuple[float, float]:
    """(simulated s, in-flight factor) from the SITL's end line. In flight: its loop from
    the moment every companion had sent its first setpoint to its stop, the companions'
    start-up excluded (the line's "flew at x"). Lockstep waits for them to start: up to
    ~10 s at 40 vehicles (printed since session 7; before, the factor of the whole SITL
    run, that wait included). With the real-time clock the world runs meanwhile, and on
    2 cores N companions importing at once starve it: it falls behind the wall clock
    while no vehicle flies yet (printed since session 9; before, the whole SITL run).
    (0, 0) when the line is missing. The launcher's progress lines come every 2 s of wall
    time, so at x10 they lag the end by up to 20 simulated seconds: not used here."""
    try:
        text = (run_dir / "sitl.out").read_text(errors="replace")
    except OSError:
        return 0.0, 0.0
    found = _SITL_END.findall(text)
    if not found:
        return 0.0, 0.0
    sim_s, wall_s, _ = (float(v) for v in found[-1])  # the printed factor has one decimal
    flew = _SITL_FLEW.findall(text)
    if flew:
        return sim_s, float(flew[-1])
    return sim_s, sim_s / wall_s if wall_s > 0 else 0.0


_SITL_END = re.compile(r"([0-9.]+) s simulated in ([0-9.]+) s wall \(x([0-9.]+)\)")
_SITL_CPU = re.compile(r"; CPU ([0-9.]+) ms per simulated s")
_SITL_FLEW = re.compile(r"first set-point.{0,40}, then (?:the world )?flew at x([0-9.]+)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-vehicles", type=int, default=50)
    ap.add_argument("--quick", action="store_true", help="one repeat, fleet sizes 3, 8 only")
    ap.add_argument("--part", choices=["a", "b", "all"], default="all", help="(a), (b) or both")
    ap.add_argument(
        "--far-peer-m",
        type=float,
        default=30.0,
        metavar="M",
        help="(b)'s [formation] far_peer_m: peers beyond M get 2 of the 10 publishes a "
        "second (docs/swarm.md); 0 = every publish to every peer (default 30)",
    )
    ap.add_argument(
        "--sizes",
        type=lambda v: [int(x) for x in v.split(",")],
        default=None,
        metavar="N,N,...",
        help="(b)'s fleet sizes (default 3, 5, 8, ... 50)",
    )
    args = ap.parse_args()
    print(f"machine: {machine_line()}")
    rss_peaks: list[int] = []
    with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmp:
        tmpd = Path(tmp)
        if args.part in ("a", "all"):
            rss_peaks += part_a(tmpd, 1 if args.quick else args.repeats)
        if args.part in ("b", "all"):
            every = (3, 5, 8, 12, 16, 20, 24, 28, 32, 36, 40, 44, 50)
            sizes = [3, 8] if args.quick else [n for n in every if n <= args.max_vehicles]
            sizes = args.sizes or sizes
            rss_peaks += part_b(tmpd, sizes, args.far_peer_m)
    peaks = sorted(rss_peaks)
    if peaks:
        med = statistics.median(peaks) / 1024
        print(f"(c) companion RSS: median of per-process peaks {med:.1f} MiB, max "
              f"{peaks[-1] / 1024:.1f} MiB over {len(peaks)} processes")  # fmt: skip
    return 0


def part_a(tmpd: Path, repeats: int) -> list[int]:
    """(a): the paper obstacle mission, 3 vehicles, lockstep; returns companion RSS peaks."""
    rss_peaks: list[int] = []
    factors: list[float] = []
    flights: list[float] = []
    for r in range(repeats):
        o, sampler = one_run(ROOT / "configs" / "missions" / "paper_obstacles.toml",
                             tmpd / f"paper{r}", None, 900.0)  # fmt: skip
        rss_peaks += sampler.peak_rss_kib_of("companion")
        ok = all(c == 0 for c in o.member_codes)
        note = "" if ok else f" (a companion failed: {o.member_codes})"
        sim_s, flight = sitl_end(tmpd / f"paper{r}")
        flights.append(flight)
        factors.append(sim_s / o.wall_s)
        print(f"(a) run {r + 1}/{repeats}: {sim_s:.1f} s simulated in {o.wall_s:.1f} s "
              f"wall, x{factors[-1]:.2f} (in flight x{flight:.2f}){note}", flush=True)  # fmt: skip
        print(cpu_line("(a)    ", sampler, sim_s or 1.0, tmpd / f"paper{r}"), flush=True)
    print(f"(a) paper_obstacles, 3 vehicles, lockstep: real-time factor median "
          f"x{statistics.median(factors):.2f} whole run, x{statistics.median(flights):.2f} "
          f"in flight (target >= 25)")  # fmt: skip
    return rss_peaks


REALTIME_HELD = 0.99
"""A real-time SITL does not run ahead of the wall clock: its in-flight factor is 1.00
when it keeps up (a little more if it was behind by under a second when the flight
started, and caught up). Below this (its end line rounds to 2 digits) it fell behind."""


TICKS_KEPT_HELD = 0.99
"""With the real-time clock each companion ticks on the wall clock, and one that falls a
whole period behind skips to the next tick (companion/runtime/clock.py): a fleet holds
real time only if every companion ran at least this share of its 50 Hz ticks in flight
(summary.json ``loop_cpu.ticks_kept``; 1.00 at 3 vehicles)."""


def ticks_kept(run_dir: Path) -> list[float]:
    """Each member's ``loop_cpu.ticks_kept`` (summary.json), where it is recorded."""
    return member_loop_cpu(run_dir, "ticks_kept")


def part_b(tmpd: Path, sizes: list[int], far_peer_m: float) -> list[int]:
    """(b): growing hover fleets in lockstep, then the largest at 1x with the real-time
    clock; returns companion RSS peaks."""
    rss_peaks: list[int] = []
    mission = tmpd / "hover.toml"
    mission.write_text(
        HOVER_MISSION.replace("[formation]\n", f"[formation]\nfar_peer_m = {far_peer_m!r}\n")
    )
    far = f"beyond {far_peer_m:g} m at 2 Hz" if far_peer_m > 0 else "all at 10 Hz"
    print(f"(b) hover, diamond 15 m, swarm publishes at 10 Hz, far peers {far}")
    passed: list[int] = []
    print("(b)  vehicles  sim_s   wall_s   x whole run  x in flight  exit codes ok")
    for n in sizes:
        o, sampler = one_run(mission, tmpd / f"hover{n}", n, 600.0 + 30.0 * n)
        rss_peaks += sampler.peak_rss_kib_of("companion")
        sim_s, f = sitl_end(tmpd / f"hover{n}")
        ok = all(c == 0 for c in o.member_codes)
        print(f"(b)  {n:8d}  {sim_s:5.1f}  {o.wall_s:7.1f}  {sim_s / o.wall_s:11.2f}  "
              f"{f:11.2f}  {ok}", flush=True)  # fmt: skip
        print(cpu_line("(b)   ", sampler, sim_s or 1.0, tmpd / f"hover{n}"), flush=True)
        if f >= 1.0 and ok:
            passed.append(n)
        else:
            break
    best = passed[-1] if passed else 0
    print(f"(b) largest fleet at >= 1.0x real time in flight (lockstep, one companion per "
          f"vehicle): {best} vehicles (target >= 50)")  # fmt: skip
    held = 0
    for n in reversed(passed):  # the lockstep figure, checked against the wall clock
        o, sampler = one_run(mission, tmpd / f"realtime{n}", n, 600.0 + 30.0 * n,
                             clock="realtime")  # fmt: skip
        ok = all(c == 0 for c in o.member_codes)
        sim_s, f = sitl_end(tmpd / f"realtime{n}")
        share = ticks_kept(tmpd / f"realtime{n}")
        low = min(share) if len(share) == n else 0.0
        kept = f >= REALTIME_HELD and low >= TICKS_KEPT_HELD and ok
        ticks = (f"companions ran {100 * low:.1f} % (least) / {100 * statistics.median(share):.1f} "
                 "% (median) of their ticks" if share else "no companion tick count")  # fmt: skip
        print(f"(b) check, {n} vehicles with the real-time clock: the SITL kept x{f:.2f} "
              f"in flight (x{sim_s / o.wall_s:.2f} whole run), {ticks}, every companion exit "
              f"0: {ok}: {'held' if kept else 'NOT held'} real time", flush=True)  # fmt: skip
        print(cpu_line("(b)   ", sampler, sim_s or 1.0, tmpd / f"realtime{n}"), flush=True)
        if kept:
            held = n
            break
    if passed:
        print(f"(b) largest fleet that held real time with the real-time clock: "
              f"{held or f'fewer than {passed[0]}'} vehicles (target >= 50)")  # fmt: skip
    return rss_peaks


if __name__ == "__main__":
    sys.exit(main())
