"""The paper's Fig. 7: a fully trained RL controller with step 2, step 5 and the variable step.

Explores for the paper's budget (5,000 actions, epsilon-greedy, step 5), then runs the
trained model's MPC (N = 5,000, H = 5) for ``--actions`` actions on ``--targets`` reachable
targets with each step rule, without stopping at 50 px² so the steady state shows. Writes
``fig7_step_size.png`` and ``fig7_step_size.csv`` (mean and per-target errors per action) into
``--out``, and keeps the trained snapshots in ``--cache`` for ``fig8_lfd_vs_rl.py``.
``--budget``, ``--candidates`` and ``--horizon`` default to the paper's settings
(``MBRLConfig``, ``SIM_MPC``); smaller values make a quick smoke run.

    python examples/fig7_step_size.py --out docs/images
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

import torch

os.environ.setdefault("MUJOCO_GL", "egl")

STEPS = {"step 5": 5.0, "step 2": 2.0, "variable": "variable"}


def trained_snapshots(
    cache: Path,
    *,
    seed: int,
    explore_envs: int,
    budget: int,
    progress: bool,
    mpc: dict | None = None,
):
    """RL snapshots at fractions of the budget: from ``cache`` or by exploring now.

    Args:
        mpc: the exploring planner's ``num_candidates`` and ``horizon`` (default: ``SIM_MPC``).
    """
    from tissuerl.training.experiments import FRACTIONS, SIM_MPC

    mpc = dict(SIM_MPC if mpc is None else mpc)
    if cache.exists():
        blob = torch.load(cache)
        key = (blob["seed"], blob["budget"], tuple(blob["snapshots"]), blob.get("mpc", SIM_MPC))
        if key == (seed, budget, FRACTIONS, mpc):  # caches made before "mpc" was kept: SIM_MPC
            return blob
    from tissuerl.envs import TissueEnv
    from tissuerl.training import MBRLConfig
    from tissuerl.training.experiments import explore_with_snapshots

    t0 = time.perf_counter()
    env = TissueEnv(batch_size=[explore_envs] if explore_envs > 1 else [], seed=seed)
    config = MBRLConfig(exploration_actions=budget, seed=seed)
    learner, snaps = explore_with_snapshots(env, config, mpc=mpc, progress=progress)
    env.close()
    blob = {
        "seed": seed,
        "budget": budget,
        "mpc": mpc,
        "snapshots": snaps,
        "explore_s": time.perf_counter() - t0,
        "explore_envs": explore_envs,
        "train_steps": learner.train_steps,
    }
    cache.parent.mkdir(parents=True, exist_ok=True)
    torch.save(blob, cache)
    return blob


def add_mpc_options(p: argparse.ArgumentParser) -> None:
    """``--candidates`` and ``--horizon`` of the simulation MPC (default: ``SIM_MPC``)."""
    from tissuerl.training.experiments import SIM_MPC

    p.add_argument(
        "--candidates",
        type=int,
        default=SIM_MPC["num_candidates"],
        help="MPC candidates N, exploring and evaluating (default: %(default)s)",
    )
    p.add_argument(
        "--horizon",
        type=int,
        default=SIM_MPC["horizon"],
        help="MPC horizon H, exploring and evaluating (default: %(default)s)",
    )


def main(argv: list[str] | None = None) -> dict:
    from tissuerl.training import MBRLConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/paper"))
    p.add_argument("--cache", type=Path, default=None, help="RL snapshots (default --out)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--budget",
        type=int,
        default=MBRLConfig.exploration_actions,
        help="exploration actions (default: %(default)s)",
    )
    p.add_argument("--explore-envs", type=int, default=5)
    p.add_argument("--targets", type=int, default=5)
    p.add_argument("--target-seed", type=int, default=2000)
    p.add_argument("--actions", type=int, default=150)
    add_mpc_options(p)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from tissuerl.envs import TissueEnv
    from tissuerl.training import plot_error_curves
    from tissuerl.training.builders import parse_step
    from tissuerl.training.experiments import evaluate, reachable_targets, step_metrics

    mpc = {"num_candidates": args.candidates, "horizon": args.horizon}
    cache = args.cache or args.out / "rl_snapshots.pt"
    blob = trained_snapshots(
        cache, seed=args.seed, explore_envs=args.explore_envs, budget=args.budget,
        progress=not args.no_progress, mpc=mpc,
    )  # fmt: skip
    env = TissueEnv(batch_size=[args.targets], seed=args.seed)
    targets = reachable_targets(env, range(args.target_seed, args.target_seed + args.targets))
    curves, metrics = {}, {}
    for label, step in STEPS.items():
        res = evaluate(
            env, blob["snapshots"][1.0], targets, step_px=parse_step(step),
            max_actions=args.actions, stop_on_success=False, mpc=mpc, seed=args.seed,
        )  # fmt: skip
        curves[label] = res.errors  # [T + 1, K]
        metrics[label] = step_metrics(res.errors)
    env.close()
    args.out.mkdir(parents=True, exist_ok=True)
    plot_error_curves(
        {k: v.mean(1).numpy() for k, v in curves.items()},
        args.out / "fig7_step_size.png",
        title=f"Fully trained RL, mean of {args.targets} targets (cf. paper Fig. 7)",
    )
    with open(args.out / "fig7_step_size.csv", "w", newline="") as f:
        w = csv.writer(f)
        cols = [f"{k} t{j}" for k in curves for j in range(args.targets)]
        w.writerow(["action", *[f"{k} mean" for k in curves], *cols])
        for t in range(args.actions + 1):
            row = [t, *[f"{float(v[t].mean()):.3f}" for v in curves.values()]]
            row += [f"{float(x):.3f}" for v in curves.values() for x in v[t]]
            w.writerow(row)
    out = {"metrics": metrics, "explore_s": blob["explore_s"], "targets": args.targets}
    (args.out / "fig7_step_size.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
