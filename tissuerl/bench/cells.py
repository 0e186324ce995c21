"""The work of one cell: learn a controller as the method says, then run it on held-out targets.

A *mode* turns a cell into controllers: ``mode(cell, work_dir) -> (controllers, info)`` where
``controllers`` maps an evaluation's label suffix to ``make(env, episode) -> (planner,
learner or None)``, called afresh for every episode, and ``info`` is plain data on the learning
run. :data:`MODES` holds the built-in ones (``"none"``, ``"lfd"``, ``"rl"``, ``"idle"``, and
``"sac"``, registered by :mod:`tissuerl.bench.sac`);
:func:`register_mode` adds a user's. :func:`run_cell` runs a cell in the calling process;
the runner calls it inside a Ray task.

Every piece works in the task's frame (``env.frame``): a 3-D task seen by a stereo camera plans,
learns and reports in millimetres (errors in mm², keys ``final_error_mm2`` and so on, and
``"unit": "mm"`` in its records), the paper's tasks in pixels as before.
"""

from __future__ import annotations

import copy
import os
import socket
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from tissuerl.bench.study import Cell, Method, StudyConfigError

__all__ = [
    "MODES",
    "demo_transitions",
    "episode_seeds",
    "evaluate_controller",
    "make_method_planner",
    "register_mode",
    "run_cell",
]

Controller = Callable[[object, int], tuple[object, object]]
Mode = Callable[[Cell, Path], tuple[dict[str, Controller], dict]]


def episode_seeds(task: str, first: int, count: int) -> list[int]:
    """The first ``count`` episode seeds from ``first`` on whose episode does not start solved
    (already below the success threshold, which would count as a success of every method)."""
    import tissuerl

    seeds, env = [], tissuerl.make(task, obs_source="state")
    error_key = env.frame.error_key  # error_px2, or error_mm2 in a camera frame
    for seed in range(first, first + 10 * count + 50):
        env.set_seed(seed)
        if float(env.reset()[error_key]) >= float(env.episode_success_px2):
            seeds.append(seed)
        if len(seeds) == count:
            break
    env.close()
    if len(seeds) < count:
        raise RuntimeError(f"task {task!r}: only {len(seeds)} of {count} episodes start unsolved")
    return seeds


def make_method_planner(method: Method, model, env, seed: int, step="variable"):
    """``method``'s planner with its MPC settings, the env's bound, workspace and frame, and its
    occlusion cost from the env's view of the instruments.

    ``step="variable"`` is the task's own schedule where its spec has one (a 3-D task's 1.5 /
    0.6 / 0.3 mm), else the paper's 5 / 2 / 1 px (:func:`tissuerl.training.builders.task_step`).
    """
    from tissuerl.planners import OcclusionCost
    from tissuerl.training.builders import make_planner, task_step
    from tissuerl.training.loops import frame_of

    occlusion = None
    if method.occlusion > 0:
        occlusion = OcclusionCost(env.instrument_view(), weight=method.occlusion)
    return make_planner(
        method.planner, model, workspace_px=env.workspace_px, seed=seed,
        num_candidates=method.candidates, horizon=method.horizon,
        step_px=task_step(env, step), max_step_px=env.task_spec.max_step_px, risk=method.risk,
        state_cost=occlusion, frame=frame_of(env),
    )  # fmt: skip


def one_thread(task: str) -> dict:
    """The env option that keeps a batched env on one thread, where the task's backend has
    one (a cell has one CPU; the runner parallelises over cells): ``{"num_threads": 1}`` on
    the 2-D MuJoCo backend, nothing on the stereo one, which steps its tissues in turn."""
    from tissuerl.envs import task_entry

    return {"num_threads": 1} if task_entry(task).takes("num_threads") else {}


def method_members(method: Method) -> int:
    """World-model members of ``method`` (its own, or its planner's default)."""
    from tissuerl.training.builders import model_members

    return model_members(method.planner, method.members or None)


def evaluate_controller(
    task: str, make: Controller, seeds: list[int], *, actions: int, stop_on_success: bool = True
) -> dict:
    """Each held-out episode with a fresh controller from ``make(env, i)``.

    Returns:
        Per episode: ``success_action`` (-1: never), ``final_error_px2``, ``threshold_px2``
        (the episode's success threshold), ``floor_px2`` and ``errors`` (the error before
        the first action and after each, px²); on a task in another frame, the same in its
        unit, named after it (``final_error_mm2``, ``threshold_mm2``, ``floor_mm2``, errors
        in mm²), and ``unit`` (``"mm"``; absent: pixels). On a task observed through vision,
        also ``tracking``: what vision hid and swapped against the ground truth
        (:meth:`tissuerl.vision.TrackingAudit.summary`).
    """
    import tissuerl
    from tissuerl.training import control
    from tissuerl.training.loops import episode_threshold, frame_of
    from tissuerl.vision import TrackingAudit

    env = tissuerl.make(task)
    unit = frame_of(env).unit
    audited = env.obs_source == "vision" and hasattr(env, "true_tissue_px")
    final, threshold, floor = (f"{name}_{unit}2" for name in ("final_error", "threshold", "floor"))
    out = {k: [] for k in ("success_action", final, threshold, floor)}
    out["errors"] = []
    if audited:
        out["tracking"] = []
    for i, seed in enumerate(seeds):
        planner, learner = make(env, i)
        env.set_seed(seed)
        audit = TrackingAudit(env.true_tissue_px) if audited else None
        r = control(
            env, planner, max_actions=actions, learner=learner, stop_on_success=stop_on_success,
            watch=audit,
        )  # fmt: skip
        if audit is not None:
            out["tracking"].append(audit.summary())
        out["success_action"].append(int(r.success_action))
        out[final].append(float(r.final_error))
        out[threshold].append(float(episode_threshold(env)))
        out[floor].append(float(env.target_floor_px2))
        out["errors"].append([round(float(e), 3) for e in r.errors.reshape(-1)])
    env.close()
    out["target_seeds"] = list(seeds)
    if unit != "px":  # the paper's tasks' records stay as they were
        out["unit"] = unit
    return out


def demo_transitions(task: str, buffer, work: Path, *, num_demos: int, seed: int) -> dict:
    """Demonstrations of a task seen by a stereo camera, as transitions in the task's frame
    into ``buffer``: the Jacobian servo's on the simulator, recorded as stereo videos (both
    views in one lossless file, the sidecar naming the calibration) under ``work`` and tracked
    back (:func:`tissuerl.demos.record_stereo_demos`, then
    :func:`~tissuerl.demos.load_stereo_demonstrations`); episode seeds ``6000 + 100 * seed`` on.

    Returns:
        Plain data on the demonstrations (their source, seeds and the load's summary).
    """
    from tissuerl.demos import load_stereo_demonstrations, record_stereo_demos

    seeds = range(6000 + 100 * seed, 6000 + 100 * seed + num_demos)
    recorded = record_stereo_demos(task, seeds, work / "demos")
    paths = [r.demonstration.path for r in recorded]
    loaded = load_stereo_demonstrations(paths, buffer=buffer, progress=False, verbose=False)
    return {"demo_source": "stereo videos", "demo_seeds": list(seeds), "demo_count": loaded.kept}


# -- the modes ----------------------------------------------------------------------------------
def _none(cell: Cell, work: Path) -> tuple[dict[str, Controller], dict]:
    """No model: the planner is model-free (the Jacobian servo)."""
    controllers = {}
    for suffix, _, step in cell.method.evaluations():
        controllers[suffix] = lambda env, i, step=step: (
            make_method_planner(cell.method, None, env, cell.seed + i, step),
            None,
        )
    return controllers, {}


def _lfd(cell: Cell, work: Path) -> tuple[dict[str, Controller], dict]:
    """The paper's Algorithm 2: pretrain on scripted demonstrations, learn online per target."""
    import tissuerl
    from tissuerl.data import make_buffer
    from tissuerl.demos import demo_homography, load_demonstrations, record_scripted_demos
    from tissuerl.envs import TaskSpec, task_entry
    from tissuerl.training import LfDConfig
    from tissuerl.training.builders import demo_files
    from tissuerl.training.experiments import pretrained_lfd

    m, seed = cell.method, cell.seed
    frame = TaskSpec.of(task_entry(cell.task).config).frame
    info = {}
    if frame.dim != 2:  # no video demonstrations of a 3-D task yet: the servo's
        if m.demo_path is not None or m.demo_map != "none":
            raise StudyConfigError(
                f"method {cell.label!r}: task {cell.task!r} is in the {frame.name} frame, whose "
                "demonstrations are recorded in the cell for now; leave demo_path and demo_map "
                "unset"
            )
        buffer = make_buffer(100_000, seed=seed)
        info = demo_transitions(cell.task, buffer, work, num_demos=m.demos, seed=seed)
        summary = f"{len(buffer)} transitions of {m.demos} stereo demonstration video(s)"
        env = tissuerl.make(cell.task, obs_source="state")
    else:  # the same calls in the same order as ever: the same numbers for the same seeds
        if m.demo_path is not None:
            paths = demo_files(m.demo_path)
        else:
            config = task_entry(cell.task).demo_config()
            paths = record_scripted_demos(
                work / "demos", num_demos=m.demos, seed=seed, config=config
            )
        env = tissuerl.make(cell.task, obs_source="state")
        homography = None
        if m.demo_map == "homography":  # the tissue at rest, as both cameras see it
            first = env.reset()
            homography = demo_homography(paths[0], first["tissue_px"], first["robot_px"])
            info["demo_homography"] = homography.round(9).tolist()
        buffer = make_buffer(100_000, seed=seed)
        summary = load_demonstrations(
            paths, buffer=buffer, homography=homography, progress=False, verbose=False
        )
    config = LfDConfig(pretrain_steps=m.pretrain_steps, members=method_members(m), seed=seed)
    pretrained = pretrained_lfd(
        buffer[: len(buffer)], env.num_points, env.num_arms, config, frame=env.frame
    )
    env.close()

    def controller(step):
        def make(env, i):
            learner = copy.deepcopy(pretrained)
            planner = make_method_planner(m, learner.model, env, seed + i, step)
            return planner, learner if m.online is not False else None

        return make

    controllers = {suffix: controller(step) for suffix, _, step in m.evaluations()}
    return controllers, {"demo_transitions": len(buffer), "demo_summary": str(summary), **info}


def _rl(cell: Cell, work: Path) -> tuple[dict[str, Controller], dict]:
    """The paper's Algorithm 1: explore for the budget, then plan with the fixed model (or,
    with ``online=True``, keep learning from every action of every evaluation episode)."""
    import tissuerl
    from tissuerl.training import MBRLConfig
    from tissuerl.training.builders import make_learner_parts
    from tissuerl.training.experiments import explore_with_snapshots

    m, seed = cell.method, cell.seed
    env = tissuerl.make(cell.task, batch_size=[m.explore_envs], seed=seed, **one_thread(cell.task))
    members = method_members(m)
    config = MBRLConfig(
        exploration_actions=m.budget, warmup=min(200, m.budget), members=members, seed=seed
    )
    mpc = {"num_candidates": m.candidates, "horizon": m.horizon}
    explore = {"planner": m.planner, "risk": m.explore_risk} if m.explore_risk else {}
    learner, snapshots = explore_with_snapshots(
        env, config, fractions=m.snapshots, mpc=mpc, **explore
    )
    env.close()

    def controller(state, step):
        def make(env, i):
            if m.online:  # adapt: a copy of the explored learner per episode, its buffers too
                adapting = copy.deepcopy(learner)
                adapting.model.load_state_dict(state)
                return make_method_planner(m, adapting.model, env, seed + i, step), adapting
            model, _ = make_learner_parts(
                env.num_points, env.num_arms, seed=seed, members=members, frame=env.frame
            )
            model.load_state_dict(state)
            return make_method_planner(m, model, env, seed + i, step), None

        return make

    controllers = {
        suffix: controller(snapshots[frac], step) for suffix, frac, step in m.evaluations()
    }
    return controllers, {"exploration_actions": learner.actions, "train_steps": learner.train_steps}


def _idle(cell: Cell, work: Path) -> tuple[dict[str, Controller], dict]:
    """Does nothing: a study of idle cells measures the runner's own overhead."""
    return {}, {}


MODES: dict[str, Mode] = {"none": _none, "lfd": _lfd, "rl": _rl, "idle": _idle}


def register_mode(name: str, mode: Mode, *, overwrite: bool = False) -> Mode:
    """Add a way of making controllers, for ``Method(mode=name)``.

    The runner ships ``mode`` to its Ray workers with the cell; on a cluster, a mode from a
    module of your own needs that module importable on every node (or defined in the script).
    """
    if name in MODES and not overwrite:
        raise ValueError(f"a mode named {name!r} is registered already; pass overwrite=True")
    MODES[name] = mode
    return mode


def run_cell(cell: Cell, mode: Mode | None = None) -> dict:
    """Learn and evaluate ``cell`` here; never raises: a failure is returned as its record.

    Returns:
        ``{"key", "cell", "status": "ok" | "failed", "evaluations": {label: episodes},
        "learning": info, "wall_s", "learn_s", "host", "pid"}``, plus ``"error"`` and
        ``"traceback"`` where it failed.
    """
    import torch

    torch.set_num_threads(1)  # one core per cell: the runner parallelises over cells
    os.environ.setdefault("MUJOCO_GL", "egl")
    t0 = time.perf_counter()
    out = {"key": cell.key, "cell": cell.spec(), "host": socket.gethostname(), "pid": os.getpid()}
    try:
        mode = mode or MODES[cell.method.mode]
        with tempfile.TemporaryDirectory(prefix="tissuerl-cell-") as work:
            controllers, info = mode(cell, Path(work))
            out["learning"], out["learn_s"] = info, time.perf_counter() - t0
            seeds = episode_seeds(cell.task, cell.target_seed, cell.targets) if controllers else []
            out["evaluations"] = {
                cell.label + suffix: evaluate_controller(
                    cell.task,
                    make,
                    seeds,
                    actions=cell.actions,
                    stop_on_success=cell.stop_on_success,
                )  # fmt: skip
                for suffix, make in controllers.items()
            }
        out["status"] = "ok"
    except Exception as exc:  # recorded, so that one bad cell does not stop the study
        out.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        out["traceback"] = traceback.format_exc()
    out["wall_s"] = time.perf_counter() - t0
    return out
