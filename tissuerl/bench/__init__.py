"""Studies: tasks x methods x seeds on held-out targets, run as Ray tasks, and their reports.

Examples:
    >>> from tissuerl.bench import METHODS, Study, report, run_study
    >>> study = Study(tasks=("paper", "surface"), methods={"jacobian": METHODS.get("jacobian"),
    ...               "lfd": METHODS.get("lfd")}, seeds=(0, 1), targets=10)
    >>> run_study(study, "runs/study")  # doctest: +SKIP
    >>> print(report("runs/study"))  # doctest: +SKIP

The same from the command line: ``tissuerl-bench run --tasks paper surface --methods jacobian
lfd --seeds 0 1 --targets 10 --out runs/study``; ``--address`` runs it on a Ray cluster.
"""

from tissuerl.bench import sac as _sac  # noqa: F401 - registers the mode "sac"
from tissuerl.bench.cells import MODES, evaluate_controller, register_mode, run_cell
from tissuerl.bench.report import report, summarise
from tissuerl.bench.runner import ResultsDirError, StudyRun, read_cells, run_study
from tissuerl.bench.study import (
    HELD_OUT_SEED,
    METHODS,
    Cell,
    Method,
    Study,
    StudyConfigError,
    UnknownMethodError,
    list_methods,
    parse_method,
    register_method,
)

__all__ = [
    "HELD_OUT_SEED",
    "METHODS",
    "MODES",
    "Cell",
    "Method",
    "ResultsDirError",
    "Study",
    "StudyConfigError",
    "StudyRun",
    "UnknownMethodError",
    "evaluate_controller",
    "list_methods",
    "parse_method",
    "read_cells",
    "register_method",
    "register_mode",
    "report",
    "run_cell",
    "run_study",
    "summarise",
]
