"""The paper's Fig. 7: a fully trained RL controller with step 2, step 5 and the variable step.

A study (``tissuerl.bench``) of one cell: task ``paper``, method ``RL`` (explore for
``--budget`` actions, epsilon-greedy, step 5, then plan with the fixed model: MPC N =
``--candidates``, H = ``--horizon``), evaluated with each step rule for ``--actions`` actions on
``--targets`` held-out targets, without stopping at success so the steady state shows. Targets
are the first ``--targets`` episodes from ``--target-seed`` on that do not start solved (the
bench's rule), each run alone with planner seed ``--seed`` + i (before the study, they were
every episode's target from those seeds, run as one batch).

The cell's result goes to ``--study-dir`` (default ``runs/fig7``, ``cells/KEY.json``): the
same command again reads it back instead of recomputing (a killed run resumes; a failed cell
is retried), other settings need another ``--study-dir``. From it the script writes
``fig7_step_size.png``, ``fig7_step_size.csv`` (mean and per-target errors per action) and
``fig7_step_size.json`` (speed and steadiness per step rule, exploration time) into ``--out``.
``--budget``, ``--candidates`` and ``--horizon`` default to the paper's settings
(``MBRLConfig``, ``SIM_MPC``); smaller values make a quick smoke run.

    python examples/fig7_step_size.py --out docs/images
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

import torch

os.environ.setdefault("MUJOCO_GL", "egl")

STEPS = {"step 5": 5.0, "step 2": 2.0, "variable": "variable"}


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


def add_held_out_options(p: argparse.ArgumentParser) -> None:
    """``--seed`` of the learning runs, and the held-out evaluation of a study beyond the
    paper: ``--targets`` episodes from ``--target-seed`` on (default: the bench's held-out
    seeds), at most ``--actions`` actions each."""
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--targets", type=int, default=20)
    p.add_argument("--target-seed", type=int, default=None, help="default: the bench's")
    p.add_argument("--actions", type=int, default=150)


def add_study_options(p: argparse.ArgumentParser, study_dir: str) -> None:
    """``--study-dir``, ``--workers`` and ``--no-progress`` of a figure's study."""
    p.add_argument(
        "--study-dir",
        type=Path,
        default=Path(study_dir),
        help="the study's results directory, resumed if it exists (default: %(default)s)",
    )
    p.add_argument("--workers", type=int, default=None, help="cells at once (default: cores)")
    p.add_argument("--no-progress", action="store_true")


def run_cells(study, args: argparse.Namespace) -> dict[str, dict]:
    """Run (or resume) ``study`` in ``args.study_dir``; its cell results by method label.

    Exits with the error of each failed cell, or where the directory holds other settings.
    """
    from tissuerl.bench import ResultsDirError, read_cells, run_study

    try:
        run = run_study(
            study, args.study_dir, workers=args.workers, retry_failed=True,
            progress=not args.no_progress,
        )  # fmt: skip
    except ResultsDirError as exc:
        sys.exit(str(exc))
    cells = read_cells(args.study_dir)
    if run.failed:
        sys.exit("\n".join(f"cell {k} failed: {cells[k].get('error')}" for k in run.failed))
    return {cell.label: cells[cell.key] for cell in study.cells()}


def report_study(args: argparse.Namespace, name: str, tasks, methods: dict) -> str:
    """Run (or resume, :func:`run_cells`) the study of ``tasks`` x ``methods`` on ``args``'s
    seed and held-out targets, stopping at success; write, print and return its report
    (``report.md``, ``report.csv`` and the plots in ``args.out``)."""
    from tissuerl.bench import Study, report

    held_out = {} if args.target_seed is None else {"target_seed": args.target_seed}
    study = Study(
        tasks=tuple(tasks), methods=methods, seeds=(args.seed,), targets=args.targets,
        actions=args.actions, stop_on_success=True, name=name, **held_out,
    )  # fmt: skip
    run_cells(study, args)
    markdown = report(args.study_dir, args.out)
    print(markdown)
    return markdown


def main(argv: list[str] | None = None) -> dict:
    from tissuerl.bench import Method, Study
    from tissuerl.training import MBRLConfig, plot_error_curves
    from tissuerl.training.experiments import step_metrics

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/paper"), help="figure outputs")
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
    add_study_options(p, "runs/fig7")
    args = p.parse_args(argv)

    method = Method(
        mode="rl", steps=tuple(STEPS.values()), budget=args.budget,
        explore_envs=args.explore_envs, candidates=args.candidates, horizon=args.horizon,
    )  # fmt: skip
    study = Study(
        tasks=("paper",), methods={"RL": method}, seeds=(args.seed,), targets=args.targets,
        target_seed=args.target_seed, actions=args.actions, stop_on_success=False, name="fig7",
    )  # fmt: skip
    cell = run_cells(study, args)["RL"]
    suffixes = [suffix for suffix, _, _ in method.evaluations()]  # in the order of STEPS
    curves = {  # [T + 1, K]
        label: torch.tensor(cell["evaluations"]["RL" + suffix]["errors"]).T
        for label, suffix in zip(STEPS, suffixes, strict=True)
    }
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
    out = {
        "metrics": {k: step_metrics(v) for k, v in curves.items()},
        "learn_s": cell["learn_s"],
        "targets": args.targets,
    }
    (args.out / "fig7_step_size.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
