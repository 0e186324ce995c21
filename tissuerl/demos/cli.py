"""``tissuerl-demo``: record demonstrations (scripted or teleoperated) and inspect them.

Examples::

    tissuerl-demo record demos --num 3 --seed 0       # three scripted demonstrations
    tissuerl-demo record demos3d --task tissue3d      # stereo: both views in one video
    tissuerl-demo record demos3d --task tissue3d --layout two-files   # one video per view
    tissuerl-demo teleop demos/mine.mkv --seed 1       # drive with WASD / arrows, Q to stop
    tissuerl-demo inspect demos/demo_000.mkv --plot demo_000_error.png
    tissuerl-demo load demos/*.mkv                     # transitions kept and dropped
    tissuerl-demo to-bag demos/demo_000.mkv demo_000.bag
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["main"]


def _is_stereo_task(name: str) -> bool:
    from tissuerl.envs import task_entry

    frame = getattr(task_entry(name).demo_config(), "frame", None)
    return getattr(frame, "name", "image") == "camera"


def _record(args: argparse.Namespace) -> int:
    from tissuerl.demos.scripted import record_scripted_demos

    t0 = time.perf_counter()
    from tissuerl.envs import task_entry

    if _is_stereo_task(args.task):
        from tissuerl.demos.stereo import record_stereo_demos

        recs = record_stereo_demos(
            args.task,
            seeds=range(args.seed, args.seed + args.num),
            out_dir=args.out_dir,
            max_actions=args.max_actions,
            layout=args.layout.replace("-", "_"),
            verbose=True,
        )
        print(f"recorded {len(recs)} stereo demonstrations in {time.perf_counter() - t0:.1f} s")
        return 0
    paths = record_scripted_demos(
        args.out_dir,
        num_demos=args.num,
        seed=args.seed,
        config=task_entry(args.task).demo_config(),
        frames_per_period=args.frames_per_period,
        fast_render=not args.full_render,
        verbose=True,
    )
    print(f"recorded {len(paths)} demonstrations in {time.perf_counter() - t0:.1f} s")
    return 0


def _teleop(args: argparse.Namespace) -> int:
    # Any MUJOCO_GL works: MuJoCo renders offscreen and the window is a software surface
    # (see tissuerl.demos.teleop).
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError:
        return _fail("teleoperation needs pygame: pip install pygame")
    from tissuerl.demos.teleop import NoDisplayError, TeleopSession

    try:
        from tissuerl.envs import task_entry

        session = TeleopSession(
            args.path,
            config=task_entry(args.task).demo_config(),
            seed=args.seed,
            step_px=args.step_px,
            frames_per_period=args.frames_per_period,
        )
    except NoDisplayError as exc:
        return _fail(str(exc))
    except pygame.error as exc:
        return _fail(f"cannot open a window ({exc}); run it on a desktop, or under xvfb-run")
    try:
        with session:
            demo = session.run(max_steps=args.max_steps)
    except KeyboardInterrupt:
        return _fail(f"interrupted: nothing recorded at {args.path}", status=130)
    print(f"recorded {demo}")
    return 0


def _one_line_warning(
    message: Warning | str, category: type[Warning], *args: Any, **kw: Any
) -> None:
    # A command's user wants what is wrong (an unverified demonstration), not a source line.
    from tqdm.auto import tqdm

    tqdm.write(f"tissuerl-demo: warning: {message}", file=sys.stderr)  # clear of progress bars


def _fail(message: str, status: int = 2) -> int:
    """Prints one error line (no traceback) and returns the exit status."""
    print(f"tissuerl-demo: error: {message}", file=sys.stderr)
    return status


def _is_stereo(path: Path) -> bool:
    """Whether ``path`` names a stereo demonstration (or its sidecar), by its sidecar."""
    from tissuerl.demos.metadata import DemoMetadata, sidecar_path
    from tissuerl.demos.stereo_video import demonstration_path

    path = demonstration_path(path)
    side = sidecar_path(path)
    if path.suffix == ".bag" or not side.is_file():
        return False
    return DemoMetadata.read(side, video=path).is_stereo


def _inspect_stereo(args: argparse.Namespace) -> int:
    import numpy as np

    from tissuerl.demos.inspect import stereo_error_over_time

    time_s, err, m = stereo_error_over_time(args.path)
    s = m.stereo
    print(f"{args.path}")
    print(f"  source {m.source}, tissuerl {m.tissuerl_version}, codec {m.codec}")
    print(
        f"  {m.num_frames} stereo pairs, {m.width}x{m.height}, {m.fps:g} fps, {m.duration_s:.1f} s"
    )
    print(f"  control period {m.control_period:g} s ({m.frames_per_period()} frames)")
    print("  classes: " + ", ".join(f"{c.name} x{c.num_points}" for c in m.classes))
    for line in s.summary().splitlines():
        print(f"  {line}")
    if len(err):
        print(
            f"  error: start {err[0]:.2f} mm^2, end {err[-1]:.2f} mm^2, "
            f"min {np.nanmin(err):.2f} mm^2 (tracked, {len(time_s)} control periods)"
        )
    return 0


def _inspect(args: argparse.Namespace) -> int:
    from tissuerl.demos.inspect import error_over_time, plot_error

    if _is_stereo(args.path):
        if args.plot:
            return _fail("--plot is for single-view demonstrations; this one is stereo")
        return _inspect_stereo(args)

    curve = plot_error(args.path, args.plot) if args.plot else error_over_time(args.path)
    m = curve.metadata
    print(f"{args.path}")
    print(f"  source {m.source}, tissuerl {m.tissuerl_version}, codec {m.codec}")
    print(f"  {m.num_frames} frames, {m.width}x{m.height}, {m.fps:g} fps, {m.duration_s:.1f} s")
    print(f"  control period {m.control_period:g} s ({m.frames_per_period()} frames)")
    print("  classes: " + ", ".join(f"{c.name} x{c.num_points}" for c in m.classes))
    err = curve.error_px2
    print(f"  error: start {err[0]:.1f} px^2, end {err[-1]:.1f} px^2, min {err.min():.1f} px^2")
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0


def _load(args: argparse.Namespace) -> int:
    from tissuerl.demos.loading import load_demonstrations

    stereo = [_is_stereo(p) for p in args.paths]
    if any(stereo):
        if not all(stereo):
            return _fail("load stereo and single-view demonstrations separately")
        from tissuerl.demos.stereo_loading import load_stereo_demonstrations

        load_stereo_demonstrations(args.paths, control_period=args.control_period)
        return 0
    load_demonstrations(args.paths, control_period=args.control_period, progress=True)
    return 0


def _to_bag(args: argparse.Namespace) -> int:
    from tissuerl.demos.rosbag import demo_to_bag

    print(f"wrote {demo_to_bag(args.video, args.bag, topic=args.topic)}")
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tissuerl-demo", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("record", help="record scripted demonstrations in simulation")
    r.add_argument("out_dir", type=Path)
    r.add_argument("--num", type=int, default=3, help="number of demonstrations")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument(
        "--task",
        default="paper",
        help="registered task (its demonstrations' tissue); a stereo task (tissue3d) records "
        "both views, as --layout says",
    )
    r.add_argument(
        "--layout",
        choices=("side-by-side", "two-files"),
        default="side-by-side",
        help="stereo tasks: both views side by side in one video (X.mkv), or one video per "
        "view (X.left.mkv, X.right.mkv; the sidecar X.mkv.json names both)",
    )
    r.add_argument("--frames-per-period", type=int, default=1, help="video frames per 0.5 s")
    r.add_argument(
        "--max-actions", type=int, default=60, help="stereo tasks: most actions per demonstration"
    )
    r.add_argument(
        "--full-render", action="store_true", help="render exactly like TissueEnv (slower)"
    )
    r.set_defaults(func=_record)

    t = sub.add_parser("teleop", help="drive the simulated arms from the keyboard")
    t.add_argument("path", type=Path, help="video to record (.mkv)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--task", default="paper", help="registered task (its demonstrations' tissue)")
    t.add_argument("--step-px", type=float, default=3.0)
    t.add_argument("--frames-per-period", type=int, default=1)
    t.add_argument("--max-steps", type=int, default=None)
    t.set_defaults(func=_teleop)

    i = sub.add_parser("inspect", help="frames, duration and error over time of a demonstration")
    i.add_argument("path", type=Path)
    i.add_argument("--plot", type=Path, default=None, help="write the error plot here (PNG)")
    i.set_defaults(func=_inspect)

    ld = sub.add_parser("load", help="load demonstrations and print what was kept and dropped")
    ld.add_argument("paths", type=Path, nargs="+")
    ld.add_argument("--control-period", type=float, default=None)
    ld.set_defaults(func=_load)

    b = sub.add_parser("to-bag", help="convert a video demonstration into a ROS 1 bag")
    b.add_argument("video", type=Path)
    b.add_argument("bag", type=Path)
    b.add_argument("--topic", default="/camera/image_raw")
    b.set_defaults(func=_to_bag)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``tissuerl-demo``; returns the exit status."""
    args = _parser().parse_args(argv)  # before heavy imports, so --help answers at once
    from tissuerl.demos.metadata import DemoError

    with warnings.catch_warnings():  # restores the hook for callers of main() in-process
        warnings.showwarning = _one_line_warning
        try:
            return args.func(args)
        except DemoError as exc:
            return _fail(str(exc))


if __name__ == "__main__":
    sys.exit(main())
