"""Time marker tracking of one 644 x 482 frame on one core.

Measures ``MarkerTracker.track`` (segmentation of both classes, labelling and Kalman
update) over a moving sequence, plus the full-frame search alone (first frame, or after a
miss). Target: median <= 3 ms, so tracking keeps up with a 30 Hz camera with room to spare.

Run:
    python benchmarks/bench_tracking.py            # synthetic frames (no rendering)
    python benchmarks/bench_tracking.py --env 20   # 20 frames rendered by TissueEnv
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from tissuerl.vision import MarkerTracker, TrackerConfig
from tissuerl.vision.synthetic import render_scene


def synthetic_frames(n: int, seed: int = 0):
    """A random walk of 4 tissue points and 2 wrists, drawn like the simulated scene."""
    rng = np.random.default_rng(seed)
    t0 = np.array([[260.0, 200.0], [380.0, 200.0], [260.0, 300.0], [380.0, 300.0]])
    r0 = np.array([[200.0, 120.0], [440.0, 120.0]])
    t, r = t0.copy(), r0.copy()
    out = []
    for _ in range(n):
        r = np.clip(r + rng.uniform(-10, 10, r.shape), r0 - 60, r0 + 60)
        t = np.clip(t + rng.uniform(-5, 5, t.shape), t0 - 30, t0 + 30)
        out.append((render_scene(t, r, rng=rng), t.copy(), r.copy()))
    return out


def env_frames(n: int, seed: int = 0):
    """Frames of TissueEnv under random actions (renders in software: ~1 s a frame)."""
    import torch

    from tissuerl.envs import TissueEnv

    env = TissueEnv(seed=seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    out = []
    for _ in range(n):
        out.append((env.render(), td["tissue_px"].numpy(), td["robot_px"].numpy()))
        action = (torch.rand(env.num_arms, 2, generator=gen) * 2 - 1) * env.config.max_step_px
        td = env.step(td.set("action", action))["next"]
    env.close()
    return out


def _median_ms(fn, items, repeats: int) -> tuple[float, float]:
    """Median wall time and median CPU time of this thread per call, milliseconds.

    On a machine shared with other jobs the wall time includes waiting for a core; the
    thread's CPU time does not, so both are reported.
    """
    wall, cpu = [], []
    for _ in range(repeats):
        for item in items:
            t0, c0 = time.perf_counter(), time.thread_time()
            fn(item)
            cpu.append(time.thread_time() - c0)
            wall.append(time.perf_counter() - t0)
    return float(np.median(wall)) * 1e3, float(np.median(cpu)) * 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100, help="synthetic frames")
    parser.add_argument("--env", type=int, default=0, help="use N TissueEnv frames instead")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)  # one core, as the target says

    frames = env_frames(args.env) if args.env else synthetic_frames(args.frames)
    source = f"{len(frames)} TissueEnv frames" if args.env else f"{len(frames)} synthetic frames"
    h, w = frames[0][0].shape[:2]

    tracker = MarkerTracker(TrackerConfig())
    errs = []

    def track(item):
        frame, t, r = item
        res = tracker.track(frame)
        errs.append(np.abs(res.positions["tissue"] - t).max())

    # Each repeat restarts the tracks, so every pass has one first (full-search) frame.
    results = []
    for _ in range(args.repeats):
        tracker.reset(expected={"tissue": frames[0][1], "robot": frames[0][2]})
        results.append(_median_ms(track, frames, 1))
    wall = float(np.median([w for w, _ in results]))
    cpu = float(np.median([c for _, c in results]))
    full = MarkerTracker(TrackerConfig(near_margin_px=None))
    full_wall, full_cpu = _median_ms(lambda item: full.detect(item[0]), frames, args.repeats)

    print(f"frames: {source}, {w} x {h}, cv2 threads: {cv2.getNumThreads()}")
    print(
        f"MarkerTracker.track: median {wall:.2f} ms wall, {cpu:.2f} ms CPU (target: median <= 3 ms)"
    )
    print(
        f"full-frame search alone (first frame, after a miss): median {full_wall:.2f} ms "
        f"wall, {full_cpu:.2f} ms CPU"
    )
    print(f"max tissue error over the run: {max(errs):.3f} px")
    print(f"load average while measuring: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
