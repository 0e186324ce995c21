"""tissuerl-bench: run a study of tasks x methods x seeds on Ray, and report it.

    tissuerl-bench run --tasks paper surface --methods jacobian lfd rl --seeds 0 1 2 \\
        --targets 20 --out runs/study             # a local Ray, every core
    tissuerl-bench run study.toml --out runs/study --address 10.0.0.5:6379   # a cluster
    tissuerl-bench report runs/study              # report.md, report.csv, two plots
    tissuerl-bench list                           # tasks, method presets, modes, planners

Run the same command again to resume a killed study: finished cells are kept.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import os
import sys
from pathlib import Path

__all__ = ["main"]


def _study(args: argparse.Namespace):
    """The study of the config file (if any) with the flags given replacing its settings."""
    from tissuerl.bench.study import METHODS, Study, parse_method

    data = {}
    if args.config is not None:
        config = Study.from_toml(args.config)
        data = {f.name: getattr(config, f.name) for f in dataclasses.fields(Study)}
    given = {
        "tasks": args.tasks, "seeds": args.seeds, "targets": args.targets,
        "target_seed": args.target_seed, "actions": args.actions, "name": args.name,
    }  # fmt: skip
    data.update({k: v for k, v in given.items() if v is not None})
    if args.run_on:
        data["stop_on_success"] = False
    if args.methods:
        data["methods"] = dict(parse_method(spec) for spec in args.methods)
    data.setdefault("methods", {name: METHODS.get(name) for name in ("jacobian", "lfd", "rl")})
    data.setdefault("tasks", ("paper",))
    data.setdefault("name", args.out.name)
    return Study(**data)


def _run(args: argparse.Namespace) -> int:
    from tissuerl.bench.report import report
    from tissuerl.bench.runner import run_study

    study = _study(args)
    try:
        run = run_study(
            study, args.out, address=args.address, workers=args.workers,
            retry_failed=args.retry_failed, progress=not args.no_progress,
        )  # fmt: skip
    except KeyboardInterrupt:
        done = len(list((args.out / "cells").glob("*.json")))
        print(f"\ninterrupted: {done} of {len(study.cells())} cells are in {args.out}; "
              "run the same command again to go on", file=sys.stderr)  # fmt: skip
        return 130
    print(
        f"{len(run.computed)} cell(s) computed, {len(run.skipped)} kept from earlier runs, "
        f"{len(run.failed)} failed; results in {args.out}",
        file=sys.stderr,
    )
    print(report(args.out))
    return 1 if run.failed else 0


def _report(args: argparse.Namespace) -> int:
    from tissuerl.bench.report import report

    print(report(args.dir, args.dest, timing=not args.no_timing))
    return 0


def _list(args: argparse.Namespace) -> int:
    import tissuerl
    from tissuerl.bench.cells import MODES
    from tissuerl.bench.study import METHODS
    from tissuerl.planners import list_planners

    print("tasks:   ", " ".join(tissuerl.list_tasks()))
    print("planners:", " ".join(list_planners()))
    print("modes:   ", " ".join(MODES))
    print("methods (presets; change options with PRESET:KEY=VALUE,...):")
    for name in METHODS.names():
        m = METHODS.get(name)
        changed = {
            f.name: getattr(m, f.name)
            for f in dataclasses.fields(m)
            if f.name in ("mode", "planner") or getattr(m, f.name) != f.default
        }
        print(f"  {name:<10}", ", ".join(f"{k}={v}" for k, v in changed.items()))
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tissuerl-bench", description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n", 2)[2],
    )  # fmt: skip
    p.add_argument(
        "--import", dest="modules", action="append", default=[], metavar="MODULE",
        help="import MODULE first (it may register tasks, planners, methods or modes)",
    )  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run (or resume) a study")
    r.add_argument("config", nargs="?", type=Path, help="a TOML study file (flags override it)")
    r.add_argument("--tasks", nargs="+", help="task names (default: paper)")
    r.add_argument(
        "--methods", nargs="+", metavar="SPEC",
        help="[LABEL=]PRESET[:KEY=VALUE,...], e.g. jacobian rl:planner=cem,budget=2000 "
        "(default: jacobian lfd rl; `tissuerl-bench list` shows the presets)",
    )  # fmt: skip
    r.add_argument("--seeds", nargs="+", type=int, help="learning-run seeds (default: 0)")
    r.add_argument("--targets", type=int, help="held-out episodes per cell (default: 20)")
    r.add_argument("--target-seed", type=int, help="first held-out episode seed")
    r.add_argument("--actions", type=int, help="most actions per episode (default: 150)")
    r.add_argument(
        "--run-on", action="store_true",
        help="do not stop episodes at success (steady-state errors, the paper's Fig. 7)",
    )  # fmt: skip
    r.add_argument("--name", help="the study's name in its report (default: the out dir's)")
    r.add_argument("--out", type=Path, default=Path("runs/study"), help="results directory")
    r.add_argument("--address", help="join this Ray cluster (default: a local Ray)")
    r.add_argument("--workers", type=int, help="cells at once on a local Ray (default: cores)")
    r.add_argument("--retry-failed", action="store_true", help="run failed cells again")
    r.add_argument("--no-progress", action="store_true")
    r.set_defaults(fn=_run)
    rep = sub.add_parser("report", help="tables and plots of a results directory")
    rep.add_argument("dir", type=Path)
    rep.add_argument("--dest", type=Path, default=None, help="where to write (default: DIR)")
    rep.add_argument("--no-timing", action="store_true", help="leave out the wall-time columns")
    rep.set_defaults(fn=_report)
    sub.add_parser("list", help="what a study can name").set_defaults(fn=_list)
    return p


def main(argv: list[str] | None = None) -> int:
    from tissuerl.bench.runner import ResultsDirError
    from tissuerl.bench.study import StudyConfigError

    os.environ.setdefault("MUJOCO_GL", "egl")
    p = parser()
    args = p.parse_args(argv)
    for module in args.modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            p.error(f"--import {module}: {exc}")
    try:
        return args.fn(args)
    except (StudyConfigError, ResultsDirError, KeyError, FileNotFoundError) as exc:
        p.error(str(exc).strip("'\""))


if __name__ == "__main__":
    sys.exit(main())
