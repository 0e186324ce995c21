"""The paper's simulation experiments as functions (Fig. 7 step sizes, Fig. 8 LfD vs RL).

The scripts in ``examples/`` and the learning checks in ``tests/training`` both call these,
so the figures on the results page and the checks CI runs are the same code. Each works in the
env's frame (``env.frame``: image pixels, or a stereo task's camera millimetres): models,
buffers and exploration moves in its unit, and the task's own step schedule where its spec has
one (:func:`~tissuerl.training.builders.task_step`).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence

import torch

from tissuerl.frames import IMAGE, Frame
from tissuerl.training.builders import (
    explore_step,
    make_learner_parts,
    make_planner,
    task_step,
)
from tissuerl.training.config import LfDConfig, MBRLConfig
from tissuerl.training.exploration import EpsilonGreedy
from tissuerl.training.learner import Learner
from tissuerl.training.logging import RunLog
from tissuerl.training.loops import EpisodeResult, control, frame_of, run_mbrl

__all__ = [
    "FRACTIONS",
    "SIM_MPC",
    "evaluate",
    "evaluate_lfd",
    "explore_with_snapshots",
    "pretrained_lfd",
    "reachable_targets",
    "step_metrics",
]

#: Stages of the exploration budget kept for Fig. 8: the paper's 20-100 %, and 4 % / 6 %
#: (200 / 300 actions: the end of the warm-up and 100 training steps after it), where this
#: simulated tissue's RL still differs from LfD (see ``docs/results.md``).
FRACTIONS = (0.04, 0.06, 0.2, 0.4, 0.6, 0.8, 1.0)

#: The paper's simulation MPC: N = 5,000 candidates, H = 5.
SIM_MPC = {"num_candidates": 5000, "horizon": 5}


def step_metrics(errors: torch.Tensor, *, fast_px2: float = 150.0, tail: int = 50) -> dict:
    """How fast and how steady an error curve ``[T + 1, K]`` is (the paper's Fig. 7 reading).

    Returns:
        ``actions_to_150``: mean over targets of the first action below ``fast_px2`` (T + 1
        when never); ``steady_mean_px2``: mean error over the last ``tail`` actions;
        ``steady_std_px2``: mean over targets of the error's spread over them (oscillation).
    """
    below = errors < fast_px2
    never = torch.full((errors.shape[1],), float(errors.shape[0]))
    first = torch.where(below.any(0), below.float().argmax(0), never)
    return {
        "actions_to_150": float(first.mean()),
        "steady_mean_px2": float(errors[-tail:].mean()),
        "steady_std_px2": float(errors[-tail:].std(0).mean()),
    }


def reachable_targets(env, seeds: Sequence[int]) -> torch.Tensor:
    """Targets ``[K, P, D]`` from the env's own reachable sampling, one per seed (in the env's
    frame: ``D = 2`` pixels, or 3 mm)."""
    frame, out = frame_of(env), []
    for seed in seeds:
        env.set_seed(int(seed))
        target = env.reset()[frame.target_key]
        out.append(target.reshape(-1, env.num_points, frame.dim)[0].clone())
    return torch.stack(out)


def explore_with_snapshots(
    env,
    config: MBRLConfig,
    *,
    fractions: Sequence[float] = FRACTIONS,
    mpc: dict | None = None,
    progress: bool = False,
    planner: str = "random",
    risk: float = 0.0,
) -> tuple[Learner, dict[float, dict]]:
    """Runs Algorithm 1 on ``env`` and keeps the model's state at fractions of the budget.

    ``planner`` and ``risk`` are the exploiting actions' planner while exploring (e.g.
    ``"pets"`` with ``risk < 0``: seek the members' disagreement; needs ``config.members``).
    On a task with its own step schedule (a camera-frame task's) the random moves and the
    exploiting planner's step are its largest step (:func:`~tissuerl.training.builders.
    explore_step`), in place of ``config.explore_step_px``.

    Returns:
        The learner and ``{fraction: model state_dict}``.
    """
    mpc = dict(SIM_MPC if mpc is None else mpc)
    frame = frame_of(env)
    step = explore_step(env, config.explore_step_px)
    if step != config.explore_step_px:  # what run_mbrl logs, too
        config = dataclasses.replace(config, explore_step_px=step)
    model, buffers = make_learner_parts(
        env.num_points, env.num_arms, seed=config.seed, members=config.members, frame=frame
    )
    learner = Learner.from_config(model, buffers, config)
    explorer = EpsilonGreedy(
        env.num_arms,
        eps_start=config.eps_start,
        eps_end=config.eps_end,
        budget=config.exploration_actions,
        step_px=config.explore_step_px,
        seed=config.seed,
        frame=frame,
    )
    planner = make_planner(
        planner, model, workspace_px=env.workspace_px, step_px=config.explore_step_px,
        seed=config.seed, risk=risk, frame=frame_of(env), **mpc,
    )  # fmt: skip
    marks = {round(f * config.exploration_actions): f for f in fractions}
    snapshots: dict[float, dict] = {}

    def keep(lr: Learner) -> None:
        for mark, frac in marks.items():
            if frac not in snapshots and lr.actions >= mark:
                snapshots[frac] = copy.deepcopy(lr.model.state_dict())

    log = RunLog(None, "explore", total=config.exploration_actions, progress=progress)
    run_mbrl(env, learner, explorer, planner, config, log=log, callback=keep)
    log.close()
    return learner, snapshots


def evaluate(
    env,
    model_state: dict,
    targets: torch.Tensor,
    *,
    step_px=None,
    max_actions: int = 150,
    stop_on_success: bool = True,
    mpc: dict | None = None,
    seed: int = 0,
    planner: str = "random",
    risk: float = 0.0,
    members: int = 1,
) -> EpisodeResult:
    """A fixed (fully exploiting) model's MPC on every target at once (``env`` batch ``[K]``);
    ``members`` must be the size of the model ``model_state`` comes from; ``step_px=None``:
    the task's own schedule (the paper's 5 / 2 / 1 px on an image task)."""
    mpc = dict(SIM_MPC if mpc is None else mpc)
    frame = frame_of(env)
    model, _ = make_learner_parts(
        env.num_points, env.num_arms, seed=seed, members=members, frame=frame
    )
    model.load_state_dict(model_state)
    step_px = task_step(env) if step_px is None else step_px
    planner = make_planner(
        planner, model, workspace_px=env.workspace_px, step_px=step_px, seed=seed, risk=risk,
        frame=frame_of(env), **mpc,
    )  # fmt: skip
    return control(
        env,
        planner,
        max_actions=max_actions,
        threshold_px2=None,
        target_px=targets,
        stop_on_success=stop_on_success,
    )


def pretrained_lfd(
    demos, num_points: int, num_arms: int, config: LfDConfig, *, frame: Frame = IMAGE
) -> Learner:
    """A learner whose demonstration buffer holds ``demos`` ``[N]`` (transitions in ``frame``,
    the task's ``env.frame``), pretrained."""
    model, buffers = make_learner_parts(
        num_points, num_arms, seed=config.seed, members=config.members, frame=frame
    )
    if config.demo_fraction is not None:
        buffers.demo_fraction = config.demo_fraction
    buffers.extend_demos(demos)
    learner = Learner.from_config(model, buffers, config)
    learner.pretrain(config.pretrain_steps)
    return learner


def evaluate_lfd(
    env,
    pretrained: Learner,
    targets: torch.Tensor,
    config: LfDConfig,
    *,
    max_actions: int = 150,
    mpc: dict | None = None,
    online: bool = True,
    planner: str = "random",
    risk: float = 0.0,
) -> list[EpisodeResult]:
    """Algorithm 2 on each target in turn (``env`` batch ``()``), each from the pretrained
    state (online updates do not carry over from one target to the next), with ``planner``
    and the task's own step schedule."""
    mpc = dict(SIM_MPC if mpc is None else mpc)
    results = []
    for i, target in enumerate(targets):
        learner = copy.deepcopy(pretrained)
        mpc_i = make_planner(
            planner, learner.model, workspace_px=env.workspace_px, seed=config.seed + i,
            risk=risk, step_px=task_step(env), frame=frame_of(env), **mpc,
        )  # fmt: skip
        results.append(
            control(
                env,
                mpc_i,
                max_actions=max_actions,
                threshold_px2=config.threshold_px2,
                target_px=target,
                learner=learner if online else None,
            )
        )
    return results
