"""The paper's Fig. 8: LfD from three demonstrations against RL at 20-100 % of exploration.

RL snapshots come from ``fig7_step_size.py``'s cache (or are made now). Each controller acts
optimally (no exploration; RL's model stays fixed, as the paper's "applied its learned
dynamics at each stage"; LfD learns online, its Algorithm 2) with the paper's simulation MPC
(N = 5,000, H = 5, variable step) on ``--targets`` reachable targets that differ from the
demonstrations', for at most ``--actions`` actions, stopping below 50 px². Writes
``fig8_lfd_vs_rl.png``, ``fig8_lfd_vs_rl.csv`` (median error per action) and
``fig8_lfd_vs_rl.json`` (successes and actions per controller) into ``--out``.
``--budget``, ``--pretrain-steps``, ``--candidates`` and ``--horizon`` default to the paper's
settings (``MBRLConfig``, ``LfDConfig``, ``SIM_MPC``); smaller values make a quick smoke run.

    python examples/fig8_lfd_vs_rl.py --out docs/images
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import torch

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))


def padded(errors: list[torch.Tensor], length: int) -> torch.Tensor:
    """Error curves ``[T_i + 1]`` padded with their last value to ``[length + 1, K]``."""
    out = torch.empty(length + 1, len(errors))
    for k, e in enumerate(errors):
        e = e.reshape(-1)
        out[: len(e), k] = e[: length + 1]
        out[len(e) :, k] = e[-1]
    return out


def outcome(success_action: torch.Tensor, max_actions: int) -> dict:
    s = success_action.reshape(-1)
    ok = s >= 0
    return {
        "successes": int(ok.sum()),
        "of": int(s.numel()),
        "mean_actions": float(torch.where(ok, s, max_actions).float().mean()),
        "actions": s.tolist(),
    }


def demo_transitions(out: Path, demos: Path | None, seed: int, num_demos: int):
    from tissuerl.data import make_buffer
    from tissuerl.demos import load_demonstrations, record_scripted_demos
    from tissuerl.training.builders import demo_files

    if demos is None:
        demos = out / "demos"
        paths = sorted(demos.glob("*.mkv")) if demos.exists() else []
        if len(paths) != num_demos:
            paths = record_scripted_demos(demos, num_demos=num_demos, seed=seed)
    else:
        paths = demo_files(demos)
    buffer = make_buffer(100_000, seed=seed)
    summary = load_demonstrations(paths, buffer=buffer, progress=False, verbose=False)
    return buffer[: len(buffer)], summary, paths


def main(argv: list[str] | None = None) -> dict:
    from fig7_step_size import add_mpc_options, trained_snapshots

    from tissuerl.training import LfDConfig, MBRLConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/paper"))
    p.add_argument("--cache", type=Path, default=None)
    p.add_argument("--demos", type=Path, default=None, help="demonstrations (default: scripted)")
    p.add_argument("--num-demos", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--budget",
        type=int,
        default=MBRLConfig.exploration_actions,
        help="RL exploration actions (default: %(default)s)",
    )
    p.add_argument("--explore-envs", type=int, default=5)
    p.add_argument("--targets", type=int, default=10)
    p.add_argument("--target-seed", type=int, default=100)
    p.add_argument("--actions", type=int, default=150)
    p.add_argument(
        "--pretrain-steps",
        type=int,
        default=LfDConfig.pretrain_steps,
        help="LfD pretraining steps on the demonstrations (default: %(default)s)",
    )
    add_mpc_options(p)
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from tissuerl.envs import TissueEnv
    from tissuerl.training import plot_error_curves
    from tissuerl.training.experiments import (
        evaluate,
        evaluate_lfd,
        pretrained_lfd,
        reachable_targets,
    )

    t0 = time.perf_counter()
    mpc = {"num_candidates": args.candidates, "horizon": args.horizon}
    blob = trained_snapshots(
        args.cache or args.out / "rl_snapshots.pt", seed=args.seed,
        explore_envs=args.explore_envs, budget=args.budget, progress=not args.no_progress,
        mpc=mpc,
    )  # fmt: skip
    demos, demo_summary, paths = demo_transitions(args.out, args.demos, args.seed, args.num_demos)
    env = TissueEnv(seed=args.seed)
    seeds = range(args.target_seed, args.target_seed + args.targets)
    targets = reachable_targets(env, seeds)
    config = LfDConfig(seed=args.seed, pretrain_steps=args.pretrain_steps)
    t_lfd = time.perf_counter()
    learner = pretrained_lfd(demos, env.num_points, env.num_arms, config)
    lfd = evaluate_lfd(env, learner, targets, config, max_actions=args.actions, mpc=mpc)
    lfd_s = time.perf_counter() - t_lfd
    env.close()
    lfd_label = f"LfD ({len(paths)} demos)"
    curves = {lfd_label: padded([r.errors for r in lfd], args.actions)}
    results = {
        lfd_label: outcome(torch.cat([r.success_action.reshape(1) for r in lfd]), args.actions)
        | {"wall_s": lfd_s}  # fmt: skip
    }
    benv = TissueEnv(batch_size=[args.targets], seed=args.seed)
    for frac in sorted(blob["snapshots"]):
        label = f"RL {round(frac * 100)} %"
        res = evaluate(benv, blob["snapshots"][frac], targets, max_actions=args.actions, mpc=mpc)
        curves[label] = padded(list(res.errors.T), args.actions)
        results[label] = outcome(res.success_action, args.actions)
    benv.close()
    args.out.mkdir(parents=True, exist_ok=True)
    plot_error_curves(
        {k: v.median(1).values.numpy() for k, v in curves.items()},
        args.out / "fig8_lfd_vs_rl.png",
        title=f"Median over {args.targets} targets (cf. paper Fig. 8)",
    )
    with open(args.out / "fig8_lfd_vs_rl.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["action", *[f"{k} median" for k in curves]])
        for t in range(args.actions + 1):
            w.writerow([t, *[f"{float(v[t].median()):.3f}" for v in curves.values()]])
    out = {
        "results": results,
        "demo_transitions": int(demos.batch_size[0]),
        "demo_summary": str(demo_summary),
        "target_seeds": list(seeds),
        "wall_s": time.perf_counter() - t0,
    }
    (args.out / "fig8_lfd_vs_rl.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
