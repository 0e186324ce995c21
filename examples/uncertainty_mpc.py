"""Uncertainty-aware MPC: an ensemble's mean against trajectory sampling over its members.

A study (``tissuerl.bench``) on ``--tasks`` (default ``paper`` and ``heterogeneous``)
comparing, for LfD from ``--num-demos`` scripted demonstrations and for RL after ``--budget``
exploration actions:

- ``1 model``: the paper's single MLP and random shooting (the baseline);
- ``mean of K``: an ensemble of ``--members`` K, planned over by its mean as one model;
- ``members``: the same ensemble, every candidate propagated by every member (PETS's
  trajectory sampling, planner ``pets``), scored by the expected cost (risk 0);
- ``members, risk R``: the same with ``--risk`` R times the members' disagreement added;
- RL only, ``seek, risk R``: exploring with ``pets`` at ``--explore-risk`` (seeking the
  members' disagreement), then planning as ``members, risk R``.

Every controller uses the paper's simulation MPC (N = ``--candidates``, H = ``--horizon``,
variable step; ``pets`` spends the same N per member) for at most ``--actions`` actions,
stopping at the task's success threshold, on ``--targets`` held-out episodes from
``--target-seed`` on (the bench's rule: episodes that start solved are skipped). The study's
cells go to ``--study-dir`` (a rerun reads them back; a killed run resumes), and its report
(``report.md``, ``report.csv``, ``error_curves.png``, ``success_vs_budget.png``) to ``--out``.

    python examples/uncertainty_mpc.py --out docs/images/uncertainty
    python examples/uncertainty_mpc.py --tasks paper --targets 2 --budget 100  # a smoke run
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))


def methods(args: argparse.Namespace) -> dict:
    """The study's methods by label (LfD's, then RL's)."""
    from tissuerl.bench import Method

    mpc = {"candidates": args.candidates, "horizon": args.horizon}
    k, risk = args.members, args.risk
    lfd = dict(mode="lfd", demos=args.num_demos, pretrain_steps=args.pretrain_steps, **mpc)
    rl = dict(mode="rl", budget=args.budget, explore_envs=args.explore_envs, **mpc)
    out = {}
    for name, base in (("LfD", lfd), (f"RL {args.budget}", rl)):
        out[f"{name}, 1 model"] = Method(**base, members=1)
        out[f"{name}, mean of {k}"] = Method(**base, members=k)
        out[f"{name}, members"] = Method(**base, planner="pets", members=k)
        out[f"{name}, members, risk {risk:g}"] = Method(
            **base, planner="pets", members=k, risk=risk
        )
    out[f"RL {args.budget}, seek, risk {risk:g}"] = Method(
        **rl, planner="pets", members=k, risk=risk, explore_risk=args.explore_risk
    )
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
    p.add_argument("--out", type=Path, default=Path("runs/uncertainty"), help="report outputs")
    p.add_argument("--tasks", nargs="+", default=["paper", "heterogeneous"])
    p.add_argument("--members", type=int, default=5, help="ensemble size K")
    p.add_argument("--risk", type=float, default=1.0, help="weight of the disagreement")
    p.add_argument("--explore-risk", type=float, default=-1.0, help="risk while exploring (RL)")
    p.add_argument("--num-demos", type=int, default=3)
    p.add_argument("--pretrain-steps", type=int, default=LfDConfig.pretrain_steps)
    p.add_argument("--budget", type=int, default=1000, help="RL exploration actions")
    p.add_argument("--explore-envs", type=int, default=5)
    add_held_out_options(p)
    add_mpc_options(p)
    add_study_options(p, "runs/uncertainty_study")
    args = p.parse_args(argv)
    if args.members < 2:
        p.error("--members: an ensemble needs at least 2")

    return report_study(args, "uncertainty-aware MPC", args.tasks, methods(args))


if __name__ == "__main__":
    main()
