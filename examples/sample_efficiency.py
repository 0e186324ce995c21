"""Sample efficiency: held-out success against actions of experience, for MBRL, LfD and SAC.

The paper's claim is that model-based RL is sample-efficient. A study (``tissuerl.bench``) on
``--tasks`` (default ``paper`` and ``viscoelastic``, where the model-free Jacobian servo
fails: ``docs/tasks.md``) measures it against a model-free learner on the same env:

- ``MBRL``: Algorithm 1 (epsilon-greedy exploration with online training, ``--explore-envs``
  tissues side by side) for ``--rl-budget`` actions; its model, fixed, plans (the paper's
  simulation MPC: N = ``--candidates``, H = ``--horizon``, variable step) at each of
  ``--rl-snapshots`` (fractions of the budget). Experience: the exploration actions.
- ``LfD, K demos``: Algorithm 2 from K (each of ``--demos``) scripted demonstrations,
  pretrained ``--pretrain-steps`` steps, then learning online on each held-out episode,
  starting afresh from the pretrained model. Experience: the demonstrations' actions (their
  transitions) plus the episode's own online actions, so its curve is the share of episodes
  solved within ``b`` online actions, at ``demo transitions + b``.
- ``SAC``: TorchRL's Soft Actor-Critic (``tissuerl.training.train_sac``, ``SACConfig``'s
  defaults) for ``--sac-budget`` actions, its deterministic policy evaluated at each of
  ``--sac-snapshots``. Experience: the training actions.

MBRL's and SAC's evaluations do not learn, so their actions are not experience. Every
evaluation is ``--targets`` held-out episodes from ``--target-seed`` on (the bench's rule:
episodes that start solved are skipped), at most ``--actions`` actions, success at the
task's threshold. Seeds are fixed (``--seed``).

Writes into ``--out``: ``success_vs_actions.png`` (one panel per task, log x, the 80 % line),
``sample_efficiency.md`` (the table of actions to reach 80 % success, printed too),
``sample_efficiency.csv`` (every point: task, method, experience actions, success) and
``sample_efficiency.json``, beside the study's own report (``report.md``, ``report.csv``,
``error_curves.png``, ``success_vs_budget.png``). The cells go to ``--study-dir`` (a rerun
reads them back; a killed run resumes).

    python examples/sample_efficiency.py --out docs/images/sample_efficiency
    python examples/sample_efficiency.py --tasks paper --targets 2 --rl-budget 60 \\
        --sac-budget 200 --demos 1 --pretrain-steps 20 --candidates 100 --horizon 2  # smoke
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

#: The success rate the comparison asks about (the issue: actions needed to reach 80 %).
GOAL = 0.8


def fractions(text: str) -> tuple[float, ...]:
    """``"0.1,0.5,1"`` -> ``(0.1, 0.5, 1.0)``."""
    return tuple(float(x) for x in text.split(",") if x.strip())


def methods(args: argparse.Namespace) -> dict:
    """The study's methods by label."""
    from tissuerl.bench import Method

    mpc = {"candidates": args.candidates, "horizon": args.horizon}
    # SAC first: the longest cells start first, so the others fill the cores beside them
    out = {
        "SAC": Method(mode="sac", budget=args.sac_budget, snapshots=args.sac_snapshots,
                      explore_envs=args.explore_envs),
        "MBRL": Method(mode="rl", budget=args.rl_budget, snapshots=args.rl_snapshots,
                       explore_envs=args.explore_envs, **mpc),
    }  # fmt: skip
    for k in args.demos:
        out[f"LfD, {k} demos"] = Method(
            mode="lfd", demos=k, pretrain_steps=args.pretrain_steps, **mpc
        )
    return out


#: The order of the table's and the plot's rows within a task.
ORDER = {"rl": 0, "lfd": 1, "sac": 2}


def curves(study, cells: dict[str, dict]) -> list[dict]:
    """Per task and method (MBRL, LfD, SAC): ``points``, (experience actions, success rate)."""
    out = []
    for cell in study.cells():
        record, m = cells[cell.key], cell.method
        evals, learning = record["evaluations"], record["learning"]
        if m.mode == "lfd":
            ep = evals[cell.label]
            actions = np.asarray(ep["success_action"])
            budget = np.arange(cell.actions + 1)
            demo = int(learning["demo_transitions"])
            rate = [float(((actions >= 0) & (actions <= b)).mean()) for b in budget]
            points = [(demo + int(b), r) for b, r in zip(budget, rate, strict=True)]
        else:
            points = []
            for suffix, frac, _ in m.evaluations():
                if m.mode == "sac":
                    taken = int(learning["snapshot_actions"][f"{frac:g}"])
                else:
                    taken = max(1, round(frac * m.budget))
                actions = np.asarray(evals[cell.label + suffix]["success_action"])
                points.append((taken, float((actions >= 0).mean())))
        out.append({"task": cell.task, "method": cell.label, "mode": m.mode,
                    "budget": m.budget if m.mode != "lfd" else None,
                    "episodes": len(actions), "points": points})  # fmt: skip
    tasks = {t: i for i, t in enumerate(study.tasks)}
    return sorted(out, key=lambda r: (tasks[r["task"]], ORDER.get(r["mode"], 9)))


def to_goal(curve: dict) -> dict:
    """The first point at or above :data:`GOAL` success (``None``: never) and the best one."""
    hit = next(((x, r) for x, r in curve["points"] if r >= GOAL), None)
    best = max(curve["points"], key=lambda p: (p[1], -p[0]))
    return {"actions": None if hit is None else hit[0], "best_success": best[1],
            "best_at": best[0]}  # fmt: skip


def table(rows: list[dict], actions_per_episode: int) -> str:
    """The Markdown table of actions to reach the goal, a row per task and method."""
    lines = [
        f"| task | method | actions to {GOAL:.0%} success | best success (at actions) "
        "| success at each point (actions: rate) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        g = r["goal"]
        if g["actions"] is not None:
            reach = f"**{g['actions']:,}**"
        elif r["mode"] == "lfd":
            reach = f"> {r['points'][-1][0]:,} (demos + {actions_per_episode} online)"
        else:
            reach = f"> {r['budget']:,} (budget)"
        pts = r["points"]
        if r["mode"] == "lfd":  # the online curve is long: every 10th action, and the ends
            pts = [p for i, p in enumerate(pts) if i % 10 == 0 or i == len(pts) - 1]
        shown = ", ".join(f"{x:,}: {s:.0%}" for x, s in pts)
        lines.append(
            f"| `{r['task']}` | {r['method']} | {reach} "
            f"| {g['best_success']:.0%} ({g['best_at']:,}) | {shown} |"
        )
    return "\n".join(lines) + "\n"


def plot(rows: list[dict], tasks: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 3.8), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for r in (r for r in rows if r["task"] == task):
            x, y = zip(*r["points"], strict=True)
            style = "-" if r["mode"] == "lfd" else "-o"
            ax.plot(x, y, style, label=r["method"], markersize=4)
        ax.axhline(GOAL, color="grey", linestyle=":", linewidth=1)
        ax.set_xscale("log")
        ax.set_ylim(-0.02, 1.02)
        ax.set(title=task, xlabel="actions of experience", ylabel="held-out success")
        ax.grid(alpha=0.3, which="both")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=8)
    fig.tight_layout(rect=(0, 0.08 * ((len(labels) + 3) // 4), 1, 1))
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    from fig7_step_size import (
        add_held_out_options,
        add_mpc_options,
        add_study_options,
        report_study,
    )

    from tissuerl.bench import Study, read_cells
    from tissuerl.training import LfDConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/sample_efficiency"), help="outputs")
    p.add_argument("--tasks", nargs="+", default=["paper", "viscoelastic"])
    p.add_argument("--rl-budget", type=int, default=2000, help="MBRL exploration actions")
    p.add_argument("--rl-snapshots", type=fractions, default=(0.05, 0.1, 0.15, 0.25, 0.5, 1.0),
                   help="fractions of the MBRL budget evaluated (comma-separated)")  # fmt: skip
    p.add_argument("--sac-budget", type=int, default=20_000, help="SAC training actions")
    p.add_argument("--sac-snapshots", type=fractions,
                   default=(0.05, 0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0),
                   help="fractions of the SAC budget evaluated (comma-separated)")  # fmt: skip
    p.add_argument("--explore-envs", type=int, default=5, help="tissues side by side (MBRL, SAC)")
    p.add_argument("--demos", type=int, nargs="+", default=[1, 3], help="LfD demonstrations")
    p.add_argument("--pretrain-steps", type=int, default=LfDConfig.pretrain_steps)
    add_held_out_options(p)
    add_mpc_options(p)
    add_study_options(p, "runs/sample_efficiency_study")
    args = p.parse_args(argv)

    named = methods(args)
    report_study(args, "sample efficiency", args.tasks, named)
    held_out = {} if args.target_seed is None else {"target_seed": args.target_seed}
    study = Study(tasks=tuple(args.tasks), methods=named, seeds=(args.seed,),
                  targets=args.targets, actions=args.actions, **held_out)  # fmt: skip
    rows = curves(study, read_cells(args.study_dir))
    for r in rows:
        r["goal"] = to_goal(r)
    args.out.mkdir(parents=True, exist_ok=True)
    plot(rows, list(args.tasks), args.out / "success_vs_actions.png")
    markdown = table(rows, args.actions)
    (args.out / "sample_efficiency.md").write_text(markdown)
    with open(args.out / "sample_efficiency.csv", "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["task", "method", "experience_actions", "success_rate", "episodes"])
        for r in rows:
            for x, s in r["points"]:
                w.writerow([r["task"], r["method"], x, f"{s:.4g}", r["episodes"]])
    summary = {"goal": GOAL, "results": rows}
    (args.out / "sample_efficiency.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(markdown)
    return summary


if __name__ == "__main__":
    main()
