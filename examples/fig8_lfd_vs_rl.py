"""The paper's Fig. 8: LfD from three demonstrations against RL at 4-100 % of exploration.

A study (``tissuerl.bench``) of two cells on task ``paper``, run side by side: ``LfD (N
demos)`` (pretrain on ``--num-demos`` scripted demonstrations, or on ``--demos``, then learn
online on each target: the paper's Algorithm 2) and ``RL`` (explore for ``--budget`` actions,
keeping the model at ``FRACTIONS`` of the budget; each snapshot plans with its model fixed, as
the paper's "applied its learned dynamics at each stage"). Each controller acts optimally
with the paper's simulation MPC (N = 5,000, H = 5, variable step) for at most ``--actions``
actions, stopping below 50 px², on ``--targets`` held-out targets: the first episodes from
``--target-seed`` on that do not start solved (the bench's rule), each run alone with planner
seed ``--seed`` + i (before the study, RL ran them as one batch).

The cells' results go to ``--study-dir`` (default ``runs/fig8``, ``cells/KEY.json``): the
same command again reads them back instead of recomputing (a killed run resumes; a failed cell
is retried), other settings need another ``--study-dir``. This script explores its own RL (it
no longer reads ``fig7_step_size.py``'s) and records its demonstrations inside the LfD cell.
From the cells it writes ``fig8_lfd_vs_rl.png``, ``fig8_lfd_vs_rl.csv`` (median error per
action) and ``fig8_lfd_vs_rl.json`` (successes, actions and cell time per controller) into
``--out``. ``--budget``, ``--pretrain-steps``, ``--candidates`` and ``--horizon`` default to
the paper's settings (``MBRLConfig``, ``LfDConfig``, ``SIM_MPC``); smaller values make a quick
smoke run.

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


def padded(errors: list[list[float]], length: int) -> torch.Tensor:
    """Error curves ``[T_i + 1]`` padded with their last value to ``[length + 1, K]``."""
    out = torch.empty(length + 1, len(errors))
    for k, e in enumerate(errors):
        e = torch.as_tensor(e).reshape(-1)
        out[: len(e), k] = e[: length + 1]
        out[len(e) :, k] = e[-1]
    return out


def outcome(success_action: torch.Tensor, max_actions: int) -> dict:
    """Successes, episodes, mean actions (``max_actions`` for a failure) and each episode's."""
    s = success_action.reshape(-1)
    ok = s >= 0
    return {
        "successes": int(ok.sum()),
        "of": int(s.numel()),
        "mean_actions": float(torch.where(ok, s, max_actions).float().mean()),
        "actions": s.tolist(),
    }


def main(argv: list[str] | None = None) -> dict:
    from fig7_step_size import add_mpc_options, add_study_options, run_cells

    from tissuerl.bench import Method, Study
    from tissuerl.training import LfDConfig, MBRLConfig, plot_error_curves
    from tissuerl.training.builders import demo_files
    from tissuerl.training.experiments import FRACTIONS

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/paper"), help="figure outputs")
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
    add_study_options(p, "runs/fig8")
    args = p.parse_args(argv)

    t0 = time.perf_counter()
    mpc = {"candidates": args.candidates, "horizon": args.horizon}
    # absolute: the cell runs in a Ray worker
    demo_path = None if args.demos is None else str(args.demos.resolve())
    try:
        num_demos = args.num_demos if demo_path is None else len(demo_files(demo_path))
    except OSError as exc:
        p.error(f"--demos: {exc}")
    lfd_label = f"LfD ({num_demos} demos)"
    methods = {
        lfd_label: Method(
            mode="lfd", demos=args.num_demos, pretrain_steps=args.pretrain_steps,
            demo_path=demo_path, **mpc,
        ),
        "RL": Method(
            mode="rl", snapshots=FRACTIONS, budget=args.budget, explore_envs=args.explore_envs,
            **mpc,
        ),
    }  # fmt: skip
    study = Study(
        tasks=("paper",), methods=methods, seeds=(args.seed,), targets=args.targets,
        target_seed=args.target_seed, actions=args.actions, stop_on_success=True, name="fig8",
    )  # fmt: skip
    cells = run_cells(study, args)
    curves, results = {}, {}
    for cell in cells.values():  # LfD, then RL 4 %, ..., RL 100 %
        for label, episodes in cell["evaluations"].items():
            curves[label] = padded(episodes["errors"], args.actions)
            success = torch.tensor(episodes["success_action"])
            results[label] = outcome(success, args.actions) | {"wall_s": cell["wall_s"]}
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
    lfd = cells[lfd_label]
    out = {
        "results": results,
        "demo_transitions": lfd["learning"]["demo_transitions"],
        "demo_summary": lfd["learning"]["demo_summary"],
        "target_seeds": lfd["evaluations"][lfd_label]["target_seeds"],
        "wall_s": time.perf_counter() - t0,
    }
    (args.out / "fig8_lfd_vs_rl.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
