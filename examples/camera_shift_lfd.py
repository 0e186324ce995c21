"""Demonstrations from another camera: LfD through a homography of the tissue plane.

The paper's LfD assumed that the demonstrations' camera is the robot's. On the ``camera``
task the robot's camera is turned 25 degrees, moved 10 and 6 mm and zoomed 13 % against the
one that recorded ``--num-demos`` scripted demonstrations (the ``paper`` task's). A study
(``tissuerl.bench``) compares, on ``--targets`` held-out episodes from ``--target-seed`` on:

- ``LfD, as recorded``: the demonstrations used as they are (the naive use);
- ``LfD, through a homography``: every tracked position, so every action, mapped into the
  robot's images by the homography from the demonstrations' view of the tissue at rest (in
  their sidecar) to the robot camera's first view of it (``Method(demo_map="homography")``);
- ``LfD, recorded by this camera``: the same demonstrator recorded by the robot's own camera
  (what a new recording would give: the reference);
- ``Jacobian servo``: the model-free baseline, learning nothing from the demonstrations.

Every LfD method pretrains ``--pretrain-steps`` steps and learns online (Algorithm 2), with
the paper's simulation MPC (N = ``--candidates``, H = ``--horizon``, variable step) for at
most ``--actions`` actions. Before the study the homography's own error is measured: the
paper camera's markers of ``--check-states`` settled states (random wrist placements, the
same physical state in both scenes) mapped into the robot camera's image, against where that
camera sees them (``homography.json``). The report (``report.md``, ``report.csv``,
``error_curves.png``, ``success_vs_budget.png``) goes to ``--out``.

    python examples/camera_shift_lfd.py --out docs/images/camera_shift
    python examples/camera_shift_lfd.py --targets 2 --pretrain-steps 50  # a smoke run
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))


def methods(args: argparse.Namespace, own_demos: Path) -> dict:
    """The study's methods by label."""
    from tissuerl.bench import Method

    mpc = {"candidates": args.candidates, "horizon": args.horizon}
    lfd = dict(mode="lfd", demos=args.num_demos, pretrain_steps=args.pretrain_steps, **mpc)
    return {
        "LfD, as recorded": Method(**lfd),
        "LfD, through a homography": Method(**lfd, demo_map="homography"),
        "LfD, recorded by this camera": Method(**lfd, demo_path=str(own_demos)),
        "Jacobian servo": Method(mode="none", planner="jacobian"),
    }


def check_homography(demo: Path, task: str, states: int, seed: int) -> dict:
    """The homography from ``demo``'s rest state to ``task``'s first view, and its error
    over ``states`` settled states (:func:`tissuerl.demos.homography_error`), pixels."""
    from tissuerl.demos import demo_homography, homography_error
    from tissuerl.envs import TissueTask, task_entry

    view = TissueTask(task_entry(task).config)
    homography = demo_homography(demo, view.rest_tissue_px, view.rest_wrist_px)
    view.sim.close()
    mapped, naive = homography_error(task, homography, states=states, seed=seed)
    return {
        "homography": homography.round(9).tolist(),
        "states": states,
        "mean_px": round(float(mapped.mean()), 4),
        "max_px": round(float(mapped.max()), 4),
        "as_recorded_mean_px": round(float(naive.mean()), 2),
    }


def main(argv: list[str] | None = None) -> str:
    from fig7_step_size import (
        add_held_out_options,
        add_mpc_options,
        add_study_options,
        report_study,
    )

    from tissuerl.demos import record_scripted_demos
    from tissuerl.envs import task_entry
    from tissuerl.training import LfDConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/camera_shift"), help="report outputs")
    p.add_argument("--task", default="camera", help="a task whose demos come from another camera")
    p.add_argument("--num-demos", type=int, default=3)
    p.add_argument("--pretrain-steps", type=int, default=LfDConfig.pretrain_steps)
    add_held_out_options(p)
    p.add_argument("--check-states", type=int, default=20, help="states the homography maps")
    add_mpc_options(p)
    add_study_options(p, "runs/camera_shift_study")
    args = p.parse_args(argv)
    entry = task_entry(args.task)
    if entry.demo_task is None:
        p.error(f"--task {args.task}: its demonstrations come from its own camera")

    args.out.mkdir(parents=True, exist_ok=True)
    # The reference's demonstrations, by the robot's own camera (the study records the others
    # in each cell, by the demonstrations' camera).
    own = (args.study_dir / "own_camera_demos").resolve()  # the cells' own working dirs differ
    if len(list(own.glob("*.mkv"))) != args.num_demos:
        record_scripted_demos(own, num_demos=args.num_demos, seed=args.seed, config=entry.config)
    theirs = record_scripted_demos(
        args.study_dir / "check_demo", num_demos=1, seed=args.seed, config=entry.demo_config()
    )
    check = check_homography(theirs[0], args.task, args.check_states, args.seed)
    (args.out / "homography.json").write_text(json.dumps(check, indent=1) + "\n")
    print(
        f"homography over {check['states']} settled states: mean {check['mean_px']} px, "
        f"worst {check['max_px']} px; as recorded {check['as_recorded_mean_px']} px"
    )

    name = "demonstrations from another camera"
    return report_study(args, name, [args.task], methods(args, own))


if __name__ == "__main__":
    main()
