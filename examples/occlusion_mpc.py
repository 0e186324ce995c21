"""Occlusion-aware MPC: plans that keep the instruments off the markers, on the full workspace.

The paper kept its arms in small workspaces so that they never covered a marker. On the
``occlusion`` task the wrists roam 26 mm and their 8 mm instrument shafts cross the image, so
a wrist or a shaft can hide a marker from the camera, and the tracker must then guess where it
is (its Kalman filter bridges a few frames). A study (``tissuerl.bench``) compares, on
``--targets`` held-out episodes from ``--target-seed`` on, LfD (three scripted demonstrations,
``--pretrain-steps`` steps, learning online, the paper's simulation MPC for at most
``--actions`` actions) with the same planner:

- ``without the term``: the paper's cost, the tissue's total error;
- ``occlusion term W``: plus the :class:`~tissuerl.planners.OcclusionCost` at each weight of
  ``--weights``: the squared depth of every marker inside a predicted cover (a wrist disc, or
  a shaft's wedge in the image), summed over each plan's steps.

Beside success and actions, the report counts what vision lost against the simulator's ground
truth (:class:`tissuerl.vision.TrackingAudit`): marker-frames where a marker was not detected
(and the episodes with any), frames where a label sat on the wrong marker, and the worst
distance of a tracked position from the true one. The report (``report.md``, ``report.csv``,
``error_curves.png``, ``success_vs_budget.png``) goes to ``--out``.

    python examples/occlusion_mpc.py --out docs/images/occlusion
    python examples/occlusion_mpc.py --targets 2 --pretrain-steps 50  # a smoke run
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

#: The term's weights compared by default: the one tuned on episodes from seed 5000
#: (``tissuerl.planners.occlusion.DEFAULT_WEIGHT``, px² per squared pixel of depth, summed over
#: a plan's steps) and a strict one, 33x heavier.
WEIGHTS = (0.03, 1.0)


def methods(args: argparse.Namespace) -> dict:
    """The study's methods by label."""
    from tissuerl.bench import Method

    lfd = dict(
        mode="lfd",
        planner=args.planner,
        demos=args.num_demos,
        pretrain_steps=args.pretrain_steps,
        candidates=args.candidates,
        horizon=args.horizon,
    )
    out = {"LfD, without the term": Method(**lfd)}
    for w in args.weights:
        out[f"LfD, occlusion term {w:g}"] = Method(**lfd, occlusion=w)
    return out


def main(argv: list[str] | None = None) -> str:
    from fig7_step_size import (
        add_held_out_options,
        add_mpc_options,
        add_study_options,
        report_study,
    )

    from tissuerl.training import LfDConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/occlusion"), help="report outputs")
    p.add_argument("--task", default="occlusion", help="a task observed through vision")
    p.add_argument("--planner", default="random", help="a planner over a model")
    p.add_argument("--weights", type=float, nargs="+", default=list(WEIGHTS), metavar="W")
    p.add_argument("--num-demos", type=int, default=3)
    p.add_argument("--pretrain-steps", type=int, default=LfDConfig.pretrain_steps)
    add_held_out_options(p)
    add_mpc_options(p)
    add_study_options(p, "runs/occlusion_study")
    args = p.parse_args(argv)
    if any(w <= 0 for w in args.weights):
        p.error(f"--weights must be > 0, got {args.weights}")
    args.out.mkdir(parents=True, exist_ok=True)
    return report_study(args, "occlusion-aware MPC", [args.task], methods(args))


if __name__ == "__main__":
    main()
