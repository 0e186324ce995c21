"""The paper's two learning loops over any env with the TissueEnv contract.

- :func:`run_mbrl`: model-based RL (Algorithm 1): epsilon-greedy exploration with online
  training for the exploration budget.
- :func:`run_lfd`: learning from demonstration (Algorithm 2): pretrain on demonstrations,
  then MPC with online updates until the error is below the threshold.
- :func:`control`: one MPC episode (optionally learning online), the inner loop of both and
  the evaluation of a trained controller.

An env here is any TorchRL env with ``tissue_px``, ``robot_px``, ``target_px``,
``error_px2`` observations and an ``action`` ``[*B, A, 2]`` in pixels, batch ``()`` or ``[B]``:
every backend of :class:`tissuerl.envs.TaskEnv` (``TissueEnv``, ``RavenEnv``, ...). The success
threshold is the env's own (``env.task_spec.success_px2``) unless a loop is given one. An env
in another frame (``env.frame``, e.g. :data:`tissuerl.frames.CAMERA`) has that frame's keys
(``tissue_mm``, ..., ``error_mm2``), and thresholds and steps are in its unit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from tensordict import TensorDict, TensorDictBase

from tissuerl.costs import SUCCESS_PX2
from tissuerl.data import to_transitions
from tissuerl.frames import IMAGE, Frame
from tissuerl.training.checkpoint import Checkpointer
from tissuerl.training.config import LfDConfig, MBRLConfig
from tissuerl.training.exploration import EpsilonGreedy
from tissuerl.training.learner import Learner
from tissuerl.training.logging import RunLog

__all__ = [
    "EpisodeResult",
    "control",
    "load_mbrl_state",
    "mbrl_state",
    "run_lfd",
    "run_mbrl",
    "episode_threshold",
    "frame_of",
    "success_threshold",
]


def success_threshold(env) -> float:
    """The env's success threshold on the total error, px² (the paper's 50 without one)."""
    spec = getattr(env, "task_spec", None) or getattr(env, "config", None)
    return float(getattr(spec, "success_px2", SUCCESS_PX2))


def episode_threshold(env) -> float | torch.Tensor:
    """This episode's success threshold, px²: per tissue ``[*B]`` where the env judges each
    target against its floor (:attr:`~tissuerl.envs.TaskEnv.episode_success_px2`), else the
    env's ``success_px2``."""
    per_target = getattr(env, "episode_success_px2", None)
    return success_threshold(env) if per_target is None else per_target


def frame_of(env) -> Frame:
    """The frame of an env's positions (``env.frame``; image pixels for an env without one)."""
    return getattr(env, "frame", IMAGE)


def _planner_info(planner, observation: TensorDictBase, frame: Frame) -> tuple[float, float]:
    """``(mean h*, mean step)`` of the planner's last decision (NaN where not offered)."""
    h = getattr(planner, "last_horizon", None)
    h_star = math.nan if h is None else float(torch.as_tensor(h, dtype=torch.float32).mean())
    schedule = getattr(planner, "step_schedule", None)
    step = math.nan
    if schedule is not None:
        step = float(schedule(observation.get(frame.error_key).squeeze(-1)).float().mean())
    return h_star, step


def _episode_seed(seed: int, episode: int, actions: int) -> int:
    # Each episode draws its start and target from its own seed, so a resumed run's episodes
    # do not depend on how many draws the env made before the kill.
    return (int(seed) * 1_000_003 + episode * 7_919 + actions) % (2**31)


def mbrl_state(learner: Learner, explorer: EpsilonGreedy, planner) -> dict:
    """Everything :func:`run_mbrl` needs to resume: learner, explorer and planner RNGs."""
    state = {"learner": learner.state_dict(), "explorer": explorer.state_dict()}
    gen = getattr(planner, "generator", None)
    if isinstance(gen, torch.Generator):
        state["planner_generator"] = gen.get_state()
    return state


def load_mbrl_state(state: dict, learner: Learner, explorer: EpsilonGreedy, planner) -> None:
    """Restores :func:`mbrl_state` into the same objects."""
    learner.load_state_dict(state["learner"])
    explorer.load_state_dict(state["explorer"])
    gen = getattr(planner, "generator", None)
    if "planner_generator" in state and isinstance(gen, torch.Generator):
        gen.set_state(state["planner_generator"])


def run_mbrl(
    env,
    learner: Learner,
    explorer: EpsilonGreedy,
    planner,
    config: MBRLConfig,
    *,
    checkpointer: Checkpointer | None = None,
    log: RunLog | None = None,
    callback: Callable[[Learner], None] | None = None,
    stop_after: int | None = None,
) -> Learner:
    """Model-based RL exploration (Algorithm 1) until ``config.exploration_actions``.

    Each control step: epsilon-greedy action (random joint move at ``explore_step_px`` or
    the planner's), env step, one experience per env into the exploration buffer, training
    once ``config.warmup`` transitions are held. The tissue is reset every
    ``config.episode_length`` actions of each env. With a batched env (``[B]``) the B tissues
    explore side by side and every step counts B actions.

    Resuming: restore a checkpoint into ``learner``/``explorer``/``planner`` with
    :func:`load_mbrl_state` first; the loop continues from ``learner.actions`` (the episode in
    progress at the kill restarts from a reset).

    Args:
        env: the environment (``TissueEnv`` contract).
        learner: model + buffers + counters.
        explorer: the epsilon-greedy rule.
        planner: the MPC planner used for greedy actions.
        config: loop settings.
        checkpointer: saves :func:`mbrl_state` at its interval.
        log: per-action logging.
        callback: called with the learner after every step (e.g. to keep model snapshots).
        stop_after: stop once this many actions are taken (tests of kill-and-resume).

    Returns:
        The learner.
    """
    batch = env.batch_size.numel()
    frame = frame_of(env)
    budget = config.exploration_actions if stop_after is None else stop_after
    per_episode = config.episode_length * batch
    obs = None
    while learner.actions < budget:
        if obs is None or learner.actions % per_episode == 0:
            episode = learner.actions // per_episode
            env.set_seed(_episode_seed(config.seed, episode, learner.actions % per_episode))
            if hasattr(planner, "reset"):
                planner.reset()
            obs = env.reset()
        eps = explorer.epsilon(learner.actions)
        action, explored = explorer.act(obs, planner, learner.actions)
        obs = obs.clone(False)
        obs.set("action", action)
        out = env.step(obs)
        loss = learner.observe(to_transitions(out, frame))
        nxt = out.get("next")
        if log is not None:
            h_star, step = (math.nan, config.explore_step_px)
            if not bool(explored.all()):
                h_star, _ = _planner_info(planner, nxt, frame)
            log.log(
                learner.actions,
                error_px2=float(nxt.get(frame.error_key).float().mean()),
                h_star=h_star,
                epsilon=eps,
                step_px=step,
                loss=loss,
                explored=float(explored.float().mean()),
            )
        obs = nxt.exclude("reward", "done", "terminated", "truncated")
        if callback is not None:
            callback(learner)
        if checkpointer is not None and checkpointer.due(learner.actions):
            checkpointer.save(mbrl_state(learner, explorer, planner), learner.actions)
    return learner


@dataclass
class EpisodeResult:
    """What :func:`control` did.

    Attributes:
        errors: total error before the first action and after each one, px², ``[T + 1, *B]``.
        success_action: first action number after which the error was below the threshold,
            ``[*B]`` (-1: never).
        h_star: the planner's h* per action ``[T, *B]`` (NaN where not offered).
        frames: annotated RGB frames when recorded.
    """

    errors: torch.Tensor
    success_action: torch.Tensor
    h_star: torch.Tensor
    frames: list = field(default_factory=list)

    @property
    def success(self) -> torch.Tensor:
        return self.success_action >= 0

    @property
    def final_error(self) -> torch.Tensor:
        return self.errors[-1]


def control(
    env,
    planner,
    *,
    max_actions: int,
    threshold_px2: float | None = None,
    target_px: torch.Tensor | None = None,
    learner: Learner | None = None,
    stop_on_success: bool = True,
    log: RunLog | None = None,
    render: Callable[[TensorDictBase, object], object] | None = None,
    watch: Callable[[TensorDictBase], None] | None = None,
) -> EpisodeResult:
    """One MPC episode: plan, act, (learn), until below ``threshold_px2`` or ``max_actions``.

    Envs of a batch that reach the threshold stop moving (zero action) and stop adding
    experience; the episode ends when all have (or at ``max_actions``).

    Args:
        env: the environment (``TissueEnv`` contract), batch ``()`` or ``[B]``.
        planner: the controller (a :class:`~tissuerl.planners.Planner`).
        max_actions: most actions per env.
        threshold_px2: success threshold on the total error, px² (default: this episode's,
            read after the reset: the env's ``success_px2``, the paper's 50, plus the
            target's floor where targets may be unreachable; :func:`episode_threshold`).
        target_px: targets ``[*B, P, 2]`` for the reset (default: the env samples them).
        learner: learn online from every action (Algorithm 2); ``None`` keeps the model fixed.
        stop_on_success: end when every env is below the threshold (else run on, as for the
            paper's error-against-action plots).
        log: per-action logging.
        render: ``render(observation_with_action, planner)`` -> frame, called before each
            action, and ``render(observation, None)`` after the last; frames are returned.
        watch: called with every observation, the reset's and each step's (e.g. to compare
            what vision tracked with the simulator's ground truth); it may read, not keep it.
    """
    bs, frame = env.batch_size, frame_of(env)
    td = TensorDict({}, batch_size=bs)
    if target_px is not None:
        target = torch.as_tensor(target_px, dtype=torch.float32)
        td.set(frame.target_key, target.reshape(*bs, -1, frame.dim))
    if hasattr(planner, "reset"):
        planner.reset()
    obs = env.reset(td)
    if watch is not None:
        watch(obs)
    if (
        threshold_px2 is None
    ):  # after the reset: a task with unreachable targets has per-target floors
        threshold_px2 = episode_threshold(env)
    errors = [obs.get(frame.error_key).squeeze(-1).clone()]
    success = torch.where(errors[0] < threshold_px2, 0, -1)
    h_stars, frames = [], []
    for k in range(1, max_actions + 1):
        done = success >= 0
        if stop_on_success and bool(done.all()):
            break
        obs = obs.clone(False)
        action = planner(obs.clone(False))["action"].detach()
        if stop_on_success and bool(done.any()):
            action = torch.where(done.reshape(*bs, 1, 1), torch.zeros_like(action), action)
        obs.set("action", action)
        if render is not None:
            frames.append(render(obs, planner))
        out = env.step(obs)
        if learner is not None:
            active = ~done.reshape(-1) if stop_on_success else torch.ones_like(done.reshape(-1))
            trans = to_transitions(out, frame)[active]
            if trans.batch_size.numel():
                learner.observe(trans)
        nxt = out.get("next")
        if watch is not None:
            watch(nxt)
        err = nxt.get(frame.error_key).squeeze(-1).clone()
        h_star, step = _planner_info(planner, obs, frame)
        errors.append(err)
        h_stars.append(torch.full_like(err, h_star))
        success = torch.where((success < 0) & (err < threshold_px2), k, success)
        if log is not None:
            loss = learner.last_loss if learner is not None else math.nan
            error = float(err.float().mean())
            log.log(k, error_px2=error, h_star=h_star, epsilon=0.0, step_px=step, loss=loss,
                    explored=0.0)  # fmt: skip
        obs = nxt.exclude("reward", "done", "terminated", "truncated")
    if render is not None:
        frames.append(render(obs, None))
    h = torch.stack(h_stars) if h_stars else torch.empty(0, *errors[0].shape)
    return EpisodeResult(torch.stack(errors), success, h, frames)


def run_lfd(
    env,
    learner: Learner,
    planner,
    config: LfDConfig,
    *,
    target_px: torch.Tensor | None = None,
    pretrain: bool = True,
    log: RunLog | None = None,
    render: Callable | None = None,
    progress: bool = False,
    watch: Callable[[TensorDictBase], None] | None = None,
    online: bool = True,
) -> EpisodeResult:
    """Learning from demonstration (Algorithm 2) on one task.

    The learner's demonstration buffer must already hold the demonstrations
    (:func:`tissuerl.demos.load_demonstrations` into ``learner.buffers.demos``). The model is
    pretrained for ``config.pretrain_steps`` (skip with ``pretrain=False`` to reuse one
    pretrained model across tasks), then MPC runs with one online update per action until the
    error is below ``config.threshold_px2`` (the env's ``success_px2`` by default) or
    ``config.max_actions`` (``online=False``: with the pretrained model as it is);
    ``progress`` shows a bar over the pretraining; ``log``, ``render`` and ``watch`` are
    :func:`control`'s.
    """
    if pretrain:
        if len(learner.buffers.demos) < 2:
            raise ValueError(
                "run_lfd needs demonstrations in learner.buffers.demos; load them with "
                "tissuerl.demos.load_demonstrations(paths, buffer=learner.buffers.demos)"
            )
        learner.pretrain(config.pretrain_steps, progress=progress)
    return control(
        env,
        planner,
        max_actions=config.max_actions,
        threshold_px2=config.threshold_px2,
        target_px=target_px,
        learner=learner if online else None,
        log=log,
        render=render,
        watch=watch,
    )
