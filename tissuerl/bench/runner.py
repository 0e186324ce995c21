"""Run a study's cells as Ray tasks, each result written to its own file as soon as it is done.

Layout of a results directory::

    DIR/study.json        the grid (Study.to_dict), rewritten by each run
    DIR/runs.jsonl        one line per run: its id, start time, versions, Ray address, cells to do
    DIR/cells/KEY.json    one finished cell (status "ok" or "failed"), written atomically

A killed study resumes where it stopped: a cell with a file is never recomputed (a failed one
only with ``retry_failed``); the cells that were in flight are redone. The driver streams
results to disk and keeps none in memory, so a study of any size runs in a small driver.

Why plain Ray tasks and not Ray Tune: a cell is one independent function call with no
intermediate results, schedules or early stopping, which is the case Ray's task API is for;
Tune would add its own trial directories and experiment-level restore, where we want one
readable JSON per cell that needs no Ray to read.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from tissuerl.bench.cells import MODES, run_cell
from tissuerl.bench.study import Cell, Study, StudyConfigError

__all__ = ["ResultsDirError", "StudyRun", "read_cells", "run_study", "write_json"]


class ResultsDirError(RuntimeError):
    """The results directory holds results that do not belong to this study."""


@dataclass
class StudyRun:
    """What one :func:`run_study` call did (cell keys).

    Attributes:
        computed: the cells this run computed.
        skipped: the cells kept from earlier runs.
        failed: every cell of the study whose record is a failure, this run's or kept.
    """

    run_id: str
    computed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` so that ``path`` holds either the old file or the whole new one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_cells(out: str | Path) -> dict[str, dict]:
    """The finished cells of a results directory, by key."""
    cells = Path(out) / "cells"
    return {p.stem: json.loads(p.read_text()) for p in sorted(cells.glob("*.json"))}


def versions() -> dict:
    """The versions a result depends on."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for name in ("tissuerl", "torch", "torchrl", "mujoco", "numpy", "ray"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def validate(study: Study) -> None:
    """Fail before any cell runs where a name is wrong (a task, mode or planner)."""
    import tissuerl
    from tissuerl.planners import list_planners, planner_entry

    tasks = tissuerl.list_tasks()
    for cell in study.cells():
        m = cell.method
        if cell.task not in tasks:
            raise StudyConfigError(f"unknown task {cell.task!r}; registered: {tasks}")
        if m.mode not in MODES:
            raise StudyConfigError(f"method {cell.label!r}: unknown mode {m.mode!r}; {list(MODES)}")
        if m.planner not in list_planners():
            raise StudyConfigError(
                f"method {cell.label!r}: unknown planner {m.planner!r}; {list_planners()}"
            )
        if m.mode == "none" and planner_entry(m.planner).uses_model:
            raise StudyConfigError(
                f"method {cell.label!r}: mode 'none' has no model; planner {m.planner!r} needs one"
            )


def _todo(study: Study, out: Path, retry_failed: bool) -> tuple[list[Cell], list[str], list[str]]:
    """The cells to run, the keys kept, and the kept keys that are failures."""
    done = read_cells(out)
    todo, skipped, failed = [], [], []
    for cell in study.cells():
        old = done.get(cell.key)
        if old is not None and old["cell"] != cell.spec():
            raise ResultsDirError(
                f"{out / 'cells' / (cell.key + '.json')} holds a cell with other settings than "
                "this study's; give another results directory (or delete that file)"
            )
        if old is None or (retry_failed and old["status"] == "failed"):
            todo.append(cell)
        else:
            skipped.append(cell.key)
            if old["status"] != "ok":
                failed.append(cell.key)
    return todo, skipped, failed


def _ray_init(address: str | None, workers: int | None) -> bool:
    """Start (or join) Ray unless the caller has; returns whether we did."""
    import ray

    if ray.is_initialized():
        return False
    env_vars = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "OMP_NUM_THREADS": "1"}
    if address is None:  # a local Ray, started and stopped with this process
        # address="local": a new Ray even where one runs on this machine already (another
        # study, `ray start`, a test's cluster), which a bare ray.init() would join, and then
        # refuse num_cpus ("When connecting to an existing cluster, num_cpus ... must not be
        # provided"): two test workers met it when one started a cluster beside the other.
        ray.init(
            address="local", num_cpus=workers or os.cpu_count(), include_dashboard=False,
            object_store_memory=256 * 2**20, log_to_driver=False,
            runtime_env={"env_vars": env_vars},
        )  # fmt: skip
    else:
        ray.init(address=address, log_to_driver=False, runtime_env={"env_vars": env_vars})
    return True


def _shippable(mode):
    """``mode``, its module marked to travel by value unless it is tissuerl's own: a mode
    defined in a user's script or test module then runs on workers that cannot import it."""
    from ray import cloudpickle

    module = sys.modules.get(getattr(mode, "__module__", "") or "")
    # (__main__ travels by value anyway)
    if module is not None and module.__name__.split(".")[0] not in ("tissuerl", "__main__"):
        cloudpickle.register_pickle_by_value(module)
    return mode


def run_study(
    study: Study,
    out: str | Path,
    *,
    address: str | None = None,
    workers: int | None = None,
    retry_failed: bool = False,
    progress: bool = True,
) -> StudyRun:
    """Run every cell of ``study`` that ``out`` does not hold yet, as Ray tasks.

    Args:
        study: the grid.
        out: the results directory (made if missing; an earlier run's is resumed).
        address: an existing Ray cluster's address (``ray start --head`` prints it);
            ``None`` starts Ray locally in this process, or uses the Ray this process has
            already started with ``ray.init``.
        workers: cells run at once on a local Ray (default: every core).
        retry_failed: run failed cells again (else their record stands).
        progress: one bar for the study (cells done, running, failed).

    An exception here (Ctrl-C included) ends the Ray this call started, with its cells in
    flight; in a Ray you started yourself those cells finish on their own and are dropped.
    Either way they are redone on resume.

    Raises:
        StudyConfigError: a task, mode or planner name is wrong (before any cell runs).
        ResultsDirError: ``out`` holds a cell of the same key with other settings.
    """
    import ray

    validate(study)
    out = Path(out)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    todo, skipped, failed = _todo(study, out, retry_failed)
    run = StudyRun(uuid.uuid4().hex[:12], skipped=skipped, failed=failed)
    write_json(out / "study.json", study.to_dict())
    entry = {
        "run": run.run_id, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "versions": versions(), "address": address, "argv": sys.argv, "todo": [c.key for c in todo],
    }  # fmt: skip
    with open(out / "runs.jsonl", "a") as f:
        f.write(json.dumps(entry) + "\n")
    if not todo:  # nothing to do: do not start Ray
        return run
    started = _ray_init(address, workers)

    try:
        _drive(todo, len(skipped), out, run, study.name, progress)
    finally:
        if started:
            ray.shutdown()
    return run


def _drive(todo: list[Cell], kept: int, out: Path, run: StudyRun, name: str, progress: bool):
    """Submit ``todo`` as Ray tasks, as many at once as there are CPUs, and write each result
    as it arrives."""
    import ray
    from tqdm import tqdm

    # Ray retries a task whose worker died (a node lost); a cell's own exceptions are caught
    # inside run_cell and recorded instead.
    remote = ray.remote(num_cpus=1, max_retries=2)(run_cell)
    modes = {m: ray.put(_shippable(MODES[m])) for m in {c.method.mode for c in todo}}
    pending, flight = list(reversed(todo)), {}
    bar = tqdm(total=len(todo) + kept, initial=kept, disable=not progress, unit="cell", desc=name)
    try:
        while pending or flight:
            # Only as many in flight as there are CPUs: then "running" means running, and the
            # queue stays on the driver, not in Ray.
            slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
            while pending and len(flight) < slots:
                cell = pending.pop()
                flight[remote.remote(cell, modes[cell.method.mode])] = cell
            bar.set_postfix(running=len(flight), failed=len(run.failed))
            ready, _ = ray.wait(list(flight), num_returns=1, timeout=5.0)
            for ref in ready:
                cell = flight.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker or its node died for good
                    result = {"key": cell.key, "cell": cell.spec(), "status": "failed",
                              "error": f"{type(exc).__name__}: {exc}"}  # fmt: skip
                result["run"] = run.run_id
                write_json(out / "cells" / f"{cell.key}.json", result)
                run.computed.append(cell.key)
                if result["status"] != "ok":
                    run.failed.append(cell.key)
                bar.update(1)
                bar.set_postfix(running=len(flight), failed=len(run.failed))
    finally:
        # A cell still in flight is redone on resume. Nothing is cancelled: the driver's exit
        # ends its Ray job, whose workers Ray then stops (cancelling a task that is just
        # finishing can abort Ray 2.60's driver on a failed internal check).
        bar.close()
