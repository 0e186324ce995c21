"""How well ``tissuerl.bench`` uses Ray: speed-up with workers, per-cell overhead, driver memory.

1. **Speed-up.** The same grid of real cells (three tasks x four seeds, small RL runs) on a
   local Ray of 1 and of 2 workers, each started afresh: the cells' wall time (worker
   start-up included) and, apart, Ray's own start. On this 2-core machine 2 workers should
   be at least 1.7x faster.
2. **Overhead.** A study of cells that do nothing (``Method(mode="idle")``) on the 1-worker
   Ray, its worker warm from the grid: wall time per cell is what Ray and the runner add to
   every cell (bar: 1 s).
3. **Driver memory.** A study of 200 cells, each returning about 25 kB of results, driven
   from a fresh process: its peak resident memory (bar: under 1 GiB; results go to disk as
   they come).

    python benchmarks/bench_study.py          # about 3 minutes
    python benchmarks/bench_study.py --quick  # a smoke run (fewer, smaller cells)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import ray  # noqa: E402

from tissuerl.bench import Method, Study, parse_method, register_mode, run_study  # noqa: E402


def grid(quick: bool) -> Study:
    """Twelve small RL cells (three tasks x four seeds); ``quick``: two servo cells."""
    if quick:
        servo = Method(mode="none", planner="jacobian")
        return Study(("paper", "surface"), {"jacobian": servo}, targets=1, actions=2)
    label, method = parse_method("rl:budget=300,candidates=1000,horizon=3,explore_envs=2")
    tasks = ("paper", "surface", "viscoelastic")
    return Study(tasks, {label: method}, seeds=(0, 1, 2, 3), targets=3, actions=20)


def speed_up(quick: bool, idle_cells: int) -> dict:
    """Wall time of the grid on a fresh local Ray of 1 and of 2 workers: Ray's own start
    (``ray.init``) apart, then the cells (worker start-up included). The 1-worker Ray, its
    worker warm from the grid, then measures the overhead of ``idle_cells`` idle cells."""
    out = {}
    for workers in (1, 2):
        t0 = time.perf_counter()
        ray.init(address="local", num_cpus=workers, include_dashboard=False, log_to_driver=False)
        start = time.perf_counter() - t0
        try:
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                run = run_study(grid(quick), tmp, progress=False)
                cells = time.perf_counter() - t0
            if workers == 1:
                out["overhead_s"] = overhead(idle_cells)
        finally:
            ray.shutdown()
        assert not run.failed, run.failed
        out[workers] = {"ray_start_s": start, "cells_s": cells}
        print(f"  {workers} worker(s): Ray started in {start:.1f} s, "
              f"{len(run.computed)} cells in {cells:.1f} s")  # fmt: skip
    out["speed_up"] = out[1]["cells_s"] / out[2]["cells_s"]
    out["speed_up_with_start"] = sum(out[1].values()) / sum(out[2].values())
    return out


def overhead(cells: int) -> float:
    """Seconds per idle cell on the running Ray (one warm worker)."""
    study = Study(("paper",), {"idle": Method(mode="idle")}, seeds=tuple(range(cells)))
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        run_study(study, out, progress=False)
        return (time.perf_counter() - t0) / cells


def payload(cell, work):
    """A mode with no learning and no evaluation that returns about 25 kB of results (20
    episodes x 150 errors, what a real cell returns), so the driver handles real sizes."""
    return {}, {"curves": [[float(i + j) for j in range(151)] for i in range(20)]}


def memory_driver(out: str, cells: int) -> None:
    """The driver of a ``cells``-cell study; prints its own peak RSS in MiB as JSON."""
    register_mode("payload", payload)
    study = Study(("paper",), {"p": Method(mode="payload")}, seeds=tuple(range(cells)))
    run = run_study(study, out, workers=2, progress=False)
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kB
    print(json.dumps({"cells": len(run.computed), "peak_rss_mib": peak_mib}))


def memory(cells: int) -> dict:
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, __file__, "--memory-driver", out, "--cells", str(cells)]
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:  # say why, not only that it failed
            raise RuntimeError(f"the memory driver exited {res.returncode}:\n{res.stderr[-3000:]}")
        wall = time.perf_counter() - t0
        on_disk = sum(p.stat().st_size for p in (Path(out) / "cells").glob("*.json"))
    out = json.loads(res.stdout.strip().splitlines()[-1])
    return out | {"wall_s": wall, "results_mib": on_disk / 2**20}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a smoke run")
    p.add_argument("--memory-driver", metavar="OUT", help=argparse.SUPPRESS)
    p.add_argument("--cells", type=int, default=200, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.memory_driver:
        memory_driver(args.memory_driver, args.cells)
        return {}
    print(f"speed-up: {len(grid(args.quick).cells())} cells with 1 and with 2 local workers")
    s = speed_up(args.quick, idle_cells=5 if args.quick else 50)
    print(
        f"  2 workers are {s['speed_up']:.2f}x faster than 1 (bar: >= 1.7x on 2 cores); "
        f"{s['speed_up_with_start']:.2f}x counting Ray's start"
    )
    per_cell = s.pop("overhead_s")
    print(f"overhead: {per_cell * 1000:.0f} ms per idle cell on a warm worker (bar: <= 1 s)")
    m = memory(10 if args.quick else 200)
    print(
        f"memory: {m['cells']} cells ({m['results_mib']:.1f} MiB of results) in "
        f"{m['wall_s']:.0f} s, driver peak RSS {m['peak_rss_mib']:.0f} MiB (bar: < 1024)"
    )
    return {"speed_up": s, "overhead_s": per_cell, "memory": m}


if __name__ == "__main__":
    main()
