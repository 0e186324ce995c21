"""Online adaptation: a model pretrained on other tissues, with and without learning online.

On the ``heterogeneous`` task every episode is a new tissue: a stiff inclusion at a random
place, random stiffness and damping, grasp points shifted by up to a cell. RL explores
``--budget`` actions over such tissues (``--explore-envs`` at a time, the paper's
Algorithm 1), so its model is pretrained on other tissues than the ``--targets`` held-out
episodes it is then judged on (from ``--target-seed`` on). A study (``tissuerl.bench``)
compares, with the paper's simulation MPC for at most ``--actions`` actions:

- ``RL, fixed model``: plans with the explored model as it is (the paper's Algorithm 1);
- ``RL, learning online``: the same model keeps learning from every action of the episode,
  one update per action on the explored data and the new (``Method(online=True)``; each
  episode starts again from the explored model);
- ``Jacobian servo``: the model-free baseline, which adapts by its Broyden updates.

The report (``report.md``, ``report.csv``, ``error_curves.png``, the median error against
the action, and ``success_vs_budget.png``) goes to ``--out``.

    python examples/online_adaptation.py --out docs/images/online
    python examples/online_adaptation.py --budget 60 --targets 2  # a smoke run
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))


def methods(args: argparse.Namespace) -> dict:
    """The study's methods by label."""
    from tissuerl.bench import Method

    rl = dict(mode="rl", budget=args.budget, explore_envs=args.explore_envs,
              candidates=args.candidates, horizon=args.horizon)  # fmt: skip
    return {
        "RL, fixed model": Method(**rl),
        "RL, learning online": Method(**rl, online=True),
        "Jacobian servo": Method(mode="none", planner="jacobian"),
    }


def main(argv: list[str] | None = None) -> str:
    from fig7_step_size import (
        add_held_out_options,
        add_mpc_options,
        add_study_options,
        report_study,
    )

    from tissuerl.training import MBRLConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/online"), help="report outputs")
    p.add_argument("--task", default="heterogeneous", help="a task with a new tissue per episode")
    p.add_argument("--budget", type=int, default=MBRLConfig.exploration_actions)
    p.add_argument("--explore-envs", type=int, default=5)
    add_held_out_options(p)
    add_mpc_options(p)
    add_study_options(p, "runs/online_study")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    return report_study(args, "online adaptation", [args.task], methods(args))


if __name__ == "__main__":
    main()
