"""Time stereo marker tracking of one pair of 644 x 482 frames on one core.

Measures ``StereoTracker.update`` (both views' segmentation and 2-D tracking, matching
across views, triangulation and the 3-D Kalman filters) over a moving sequence, beside the
single-view ``MarkerTracker.track`` on the left frames of the same run (the baseline: a pair
costs about two of those plus the stereo stage). Target: median and p90 <= 5 ms per pair.

The frames are drawn, not rendered: the markers' exact projections into a parallel stereo
pair (8 mm baseline, 0.12 m above the tissue, f = 582 px as in a 45 degree endoscope) as the
anti-aliased discs of ``tissuerl.vision.synthetic``, so the run needs no GL.

Run:
    python benchmarks/bench_stereo.py
    python benchmarks/bench_stereo.py --pairs 300 --repeats 5
    python benchmarks/bench_stereo.py --profile   # cProfile of the stereo run, top 25
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

import cv2
import numpy as np
import torch

from tissuerl.vision import MarkerTracker, StereoCalibration, StereoTracker, TrackerConfig, project
from tissuerl.vision.synthetic import render_scene

SIZE = (644, 482)
FOCAL_PX = 0.5 * SIZE[1] / np.tan(np.radians(45.0) / 2)
K = np.array([[FOCAL_PX, 0.0, SIZE[0] / 2 - 0.5], [0.0, FOCAL_PX, SIZE[1] / 2 - 0.5], [0, 0, 1]])
CALIBRATION = StereoCalibration(K, None, K, None, np.eye(3), (-8.0, 0.0, 0.0), SIZE)


def stereo_frames(n: int, seed: int = 0):
    """A random walk of 4 tissue points (on a plane 120 mm away) and 2 wrists (100 mm away)
    in the left camera's frame, mm, drawn into both views."""
    rng = np.random.default_rng(seed)
    t0 = np.array([[-12.0, -10, 120], [12, -10, 120], [-12, 10, 120], [12, 10, 120]])
    r0 = np.array([[-22.0, -18, 100], [22, -18, 100]])
    t, r = t0.copy(), r0.copy()
    out = []
    for _ in range(n):
        r = np.clip(r + rng.uniform(-1.5, 1.5, r.shape), r0 - 10, r0 + 10)
        t = np.clip(t + rng.uniform(-0.8, 0.8, t.shape) * (1, 1, 0.3), t0 - 5, t0 + 5)
        views = [
            render_scene(project(CALIBRATION, t, v), project(CALIBRATION, r, v), size=SIZE, rng=rng)
            for v in ("left", "right")
        ]
        out.append((views[0], views[1], t.copy(), r.copy()))
    return out


def _ms(samples: list[float]) -> tuple[float, float]:
    a = np.asarray(samples) * 1e3
    return float(np.median(a)), float(np.percentile(a, 90))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=150)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--profile", action="store_true", help="print a cProfile of the run")
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)  # one core, as the target says
    torch.set_num_threads(1)

    frames = stereo_frames(args.pairs)
    config = TrackerConfig()  # the discs are drawn at the paper's 6 / 7 px radii
    stereo = StereoTracker(CALIBRATION, config)
    single = MarkerTracker(config)
    expected = {"tissue": frames[0][2], "robot": frames[0][3]}
    expected_px = {k: project(CALIBRATION, v, "left") for k, v in expected.items()}

    pair_wall, pair_cpu, single_wall, single_cpu, errs = [], [], [], [], []
    stages: dict[str, list[float]] = {}
    profiler = cProfile.Profile() if args.profile else None
    for _ in range(args.repeats):
        stereo.reset(expected_mm=expected)
        single.reset(expected=expected_px)
        for left, right, t, r in frames:
            if profiler:
                profiler.enable()
            t0, c0 = time.perf_counter(), time.thread_time()
            obs = stereo.update(left, right)
            pair_cpu.append(time.thread_time() - c0)
            pair_wall.append(time.perf_counter() - t0)
            if profiler:
                profiler.disable()
            for stage, ms in obs.timings_ms.items():
                stages.setdefault(stage, []).append(ms)
            errs.append(
                np.linalg.norm(np.concatenate([obs.tissue_mm - t, obs.robot_mm - r]), axis=1)
            )
            t0, c0 = time.perf_counter(), time.thread_time()
            single.track(left)
            single_cpu.append(time.thread_time() - c0)
            single_wall.append(time.perf_counter() - t0)

    (pw, pw90), (pc, pc90) = _ms(pair_wall), _ms(pair_cpu)
    (sw, sw90), (sc, sc90) = _ms(single_wall), _ms(single_cpu)
    errs = np.concatenate(errs)
    print(
        f"pairs: {len(frames)} drawn stereo pairs x {args.repeats}, {SIZE[0]} x {SIZE[1]}, "
        f"cv2 threads: {cv2.getNumThreads()}, torch threads: {torch.get_num_threads()}"
    )
    print(
        f"StereoTracker.update: median {pw:.2f} ms / p90 {pw90:.2f} ms wall, "
        f"{pc:.2f} / {pc90:.2f} ms CPU per pair (target: <= 5 ms)"
    )
    print(
        f"MarkerTracker.track (one view, baseline): median {sw:.2f} / p90 {sw90:.2f} ms wall, "
        f"{sc:.2f} / {sc90:.2f} ms CPU per frame"
    )
    print(
        "stages (median wall ms): "
        + ", ".join(f"{k} {np.median(v):.2f}" for k, v in stages.items())
    )
    print(f"pair / single-view frame: {pc / sc:.2f}x (CPU medians)")
    print(f"3-D error over the run: mean {errs.mean():.3f} mm, worst {errs.max():.3f} mm")
    print(f"load average while measuring: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if profiler:
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
