"""Wall time per 0.5 s control period of the 3-D tissue, without pixels, and per stereo pair.

Run: ``python benchmarks/bench_env3d.py`` (prints a table; takes about half a minute). Each
period moves both wrists by a random step of up to ``--step-mm`` along each camera axis, kept
within ``--workspace-mm`` of their rest positions (and out of the support by the sim itself).
Real-time factor = control period / wall time per period; the bar for the 3-D task is 4x real
time without pixels (<= 125 ms a period). A stereo pair is ``TissueSim3D.render_pair()``:
two offscreen renders of one GL context, with the springs drawn or not (``fast=True``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from tissuerl.envs import Scene3DConfig, TissueSim3D  # noqa: E402

PERIOD_S = 0.5


def time_periods(
    sim: TissueSim3D, periods: int, step_mm: float, workspace_mm: float, seed: int = 0
) -> tuple[list[float], float]:
    """Per-period wall times (seconds) of ``move_wrists`` under random 3-D wrist moves, and
    the largest marker displacement from rest seen, mm."""
    rng = np.random.default_rng(seed)
    sim.reset()
    rest_wrist, rest_tissue = sim.wrist_mm(), sim.tissue_mm()
    wrist = rest_wrist.copy()
    times, moved = [], 0.0
    for _ in range(periods):
        step = rng.uniform(-step_mm, step_mm, wrist.shape)
        wrist = np.clip(wrist + step, rest_wrist - workspace_mm, rest_wrist + workspace_mm)
        t = time.perf_counter()
        sim.move_wrists(wrist, PERIOD_S)
        times.append(time.perf_counter() - t)
        wrist = sim.wrist_mm()  # where the sim put them (clipped out of the support)
        moved = max(moved, float(np.linalg.norm(sim.tissue_mm() - rest_tissue, axis=-1).max()))
    return times, moved


def time_renders(sim: TissueSim3D, pairs: int, fast: bool = False) -> list[float]:
    """Wall times (seconds) of ``render_pair``, after one untimed pair (GL context set-up)."""
    sim.render_pair(fast=fast)
    times = []
    for _ in range(pairs):
        t = time.perf_counter()
        sim.render_pair(fast=fast)
        times.append(time.perf_counter() - t)
    return times


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--periods", type=int, default=40, help="control periods timed")
    parser.add_argument("--pairs", type=int, default=10, help="stereo pairs timed")
    parser.add_argument("--step-mm", type=float, default=5.0, help="random wrist step per axis")
    parser.add_argument(
        "--workspace-mm", type=float, default=15.0, help="wrist range per axis around rest"
    )
    args = parser.parse_args(argv)
    cfg = Scene3DConfig()
    sim = TissueSim3D(cfg)
    steps = sim.substeps(PERIOD_S)
    nodes = cfg.nodes[0] * cfg.nodes[1]
    print(
        f"scene: {cfg.nodes[0]} x {cfg.nodes[1]} nodes ({sim.model.nv} dof), "
        f"{cfg.timestep * 1e3:g} ms step ({steps} steps a period), {sim.data.ncon} contacts"
    )
    period_times, moved = time_periods(sim, args.periods, args.step_mm, args.workspace_mm)
    med = statistics.median(period_times)
    render = statistics.median(time_renders(sim, args.pairs))
    render_fast = statistics.median(time_renders(sim, args.pairs, fast=True))
    print(f"{'measure':<28} {'ms':>9} {'x real time':>12}")
    print(f"{'period, no pixels':<28} {med * 1e3:9.1f} {PERIOD_S / med:12.1f}")
    print(f"{'physics step':<28} {med / steps * 1e3:9.3f}")
    print(f"{'stereo pair (2 renders)':<28} {render * 1e3:9.1f}")
    print(f"{'stereo pair, fast look':<28} {render_fast * 1e3:9.1f}")
    both = med + render
    print(f"{'period + stereo pair':<28} {both * 1e3:9.1f} {PERIOD_S / both:12.1f}")
    print(f"largest marker displacement from rest: {moved:.1f} mm ({nodes} nodes)")
    sim.close()


if __name__ == "__main__":
    main()
