"""A model-free baseline: Soft Actor-Critic from TorchRL on the tissue task.

The paper's claim is that model-based RL is sample-efficient; this measures it against a
standard model-free learner on the same env, the same observations and the same action bound.
The learner is TorchRL's own (``torchrl.objectives.SACLoss``, ``SoftUpdate``,
``ProbabilisticActor`` with a ``TanhNormal``, ``ValueOperator`` critics, a uniform
``TensorDictReplayBuffer``): what is written here is only the glue to the task contract.

- **Observation** (:func:`sac_observation`): the tissue points' error (``tissue_px -
  target_px``) over ``error_scale_px``, the wrists' offsets from the centre of their
  workspace squares and the tissue points' offsets from the centre of all squares, both over
  ``wrist_scale_px``: ``4 P + 2 A`` numbers of order one, and the same information the MBRL
  model plans with (tissue, wrists, target). Absolute pixels (hundreds) would saturate the
  first layer; the error is what the task is about, the wrist offset tells the policy where
  the workspace clip is, and the tissue offset where the tissue is against its grasp (which
  the error alone does not say: a creeping tissue is not where its wrists put it).
- **Action**: a tanh-squashed ``[2 A]`` vector in ``[-1, 1]``, times the env's bound
  (``env.task_spec.max_step_px``, 10 px): each wrist's displacement in pixels.
- **Reward**: the env's reward (minus the total error, px²) over ``reward_scale_px2``. The
  env's rewards are hundreds of px²; divided by 100 they are a few units, the scale SAC's
  default learning rates and automatic entropy temperature are tuned for. The error itself
  (not its decrease) is kept so that an episode that ends at success (the env terminates
  below the threshold) is worth more than one that lingers near it.
- **Episodes**: reset every ``episode_length`` actions (truncation: the critic bootstraps)
  or at success (termination: it does not).

Training is seeded: the networks, the random warm-up actions, the policy's samples and the
replay minibatches draw from a forked global RNG seeded with ``config.seed`` (the caller's
global RNG is left as it was), and the env is seeded with it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, TensorDictModule
from torch import nn
from torchrl.data import Bounded, LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import MLP, NormalParamExtractor, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from tissuerl.planners import Planner

__all__ = ["SACConfig", "SACPolicy", "SACRun", "sac_observation", "train_sac"]


@dataclass(frozen=True)
class SACConfig:
    """Settings of :func:`train_sac` (SAC v2's usual defaults, sized for this task).

    Args:
        lr: Adam learning rate of the actor, the critics and the entropy temperature.
        batch_size: minibatch size.
        gamma: discount per action.
        tau: soft-update rate of the target critics.
        hidden: hidden layer widths of the actor and of each critic (SAC's usual 256 x 2
            made each update 1.7x slower on this machine's two shared cores, for 20 inputs
            and 4 outputs).
        warmup: actions taken uniformly at random before the policy acts and updates start.
        updates_per_action: gradient steps per action of experience (with ``B`` envs side by
            side, ``B`` times this per env step).
        episode_length: actions per episode before the tissue is reset (the env also ends
            one at success).
        buffer_size: most transitions kept.
        alpha_init: initial entropy temperature (tuned automatically towards ``-2 A``).
        reward_scale_px2: the env's reward (minus the total error, px²) is divided by this.
        error_scale_px: the tissue error in the observation is divided by this, pixels.
        wrist_scale_px: the wrists' offsets from their workspace centres (and the tissue
            points' from the centre of all squares) are divided by this, pixels.
        seed: seed of everything random in training (networks, actions, minibatches, env).
    """

    lr: float = 3e-4
    batch_size: int = 256
    gamma: float = 0.98
    tau: float = 0.005
    hidden: tuple[int, ...] = (128, 128)
    warmup: int = 1000
    updates_per_action: int = 1
    episode_length: int = 150
    buffer_size: int = 100_000
    alpha_init: float = 1.0
    reward_scale_px2: float = 100.0
    error_scale_px: float = 10.0
    wrist_scale_px: float = 50.0
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        positive = ("lr", "batch_size", "tau", "episode_length", "buffer_size", "alpha_init",
                    "reward_scale_px2", "error_scale_px", "wrist_scale_px")  # fmt: skip
        bad = [n for n in positive if not getattr(self, n) > 0]
        if bad:
            raise ValueError(f"SACConfig: {', '.join(bad)} must be positive")
        if not 0.0 < self.gamma < 1.0 or self.tau > 1.0:
            raise ValueError(f"SACConfig: need 0 < gamma < 1 and tau <= 1, got {self}")
        if self.warmup < 0 or self.updates_per_action < 0 or not self.hidden:
            raise ValueError("SACConfig: need warmup, updates_per_action >= 0 and a hidden layer")
        if min(self.hidden) < 1:
            raise ValueError(f"SACConfig: hidden widths must be >= 1, got {self.hidden}")


def sac_observation(
    tissue_px: torch.Tensor,
    robot_px: torch.Tensor,
    target_px: torch.Tensor,
    centre_px: torch.Tensor,
    config: SACConfig,
) -> torch.Tensor:
    """The networks' input ``[..., 4 P + 2 A]``: the scaled tissue error, wrist offsets from
    their workspace centres and tissue offsets from the centre of all of them.

    Args:
        tissue_px, target_px: tissue points and their targets, pixels ``[..., P, 2]``.
        robot_px: wrist positions, pixels ``[..., A, 2]``.
        centre_px: each wrist's workspace centre, pixels ``[A, 2]``.
        config: the scales.
    """
    centre_px = centre_px.to(robot_px)
    error = (tissue_px - target_px) / config.error_scale_px
    wrist = (robot_px - centre_px) / config.wrist_scale_px
    tissue = (tissue_px - centre_px.mean(0)) / config.wrist_scale_px
    parts = [error.flatten(-2), wrist.flatten(-2), tissue.flatten(-2)]
    return torch.cat(parts, -1).to(torch.float32)


def workspace_centre(env) -> torch.Tensor:
    """Each wrist's workspace centre ``[A, 2]`` pixels (the first tissue's, in a batch)."""
    return env.workspace_px.mean(-2)


class SACPolicy(Planner):
    """SAC's actor as a deterministic controller: the squashed mean, times the action bound.

    A :class:`~tissuerl.planners.Planner`, so :func:`tissuerl.training.control` and the
    bench's evaluations run it like any MPC planner (it needs no model and no env).

    Args:
        actor: the actor network, observation ``[B, 4 P + 2 A]`` -> ``(loc, scale)`` each
            ``[B, 2 A]`` (the one :func:`train_sac` trains).
        centre_px: each wrist's workspace centre, pixels ``[A, 2]``.
        max_step_px: the action bound, pixels.
        config: the observation's scales.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> policy = SACPolicy.untrained(4, 2, torch.zeros(2, 2), 10.0)
        >>> td = TensorDict(tissue_px=torch.zeros(4, 2), robot_px=torch.zeros(2, 2),
        ...                 target_px=torch.ones(4, 2))
        >>> policy(td)["action"].abs().max() <= 10.0
        tensor(True)
    """

    def __init__(
        self, actor: nn.Module, centre_px: torch.Tensor, max_step_px: float, config: SACConfig
    ) -> None:
        super().__init__()
        if not max_step_px > 0:
            raise ValueError(f"max_step_px must be positive, got {max_step_px}")
        centre_px = torch.as_tensor(centre_px, dtype=torch.float32)
        if centre_px.ndim != 2 or centre_px.shape[-1] != 2:
            raise ValueError(f"centre_px must be [A, 2] pixels, got {tuple(centre_px.shape)}")
        self.actor = actor
        self.register_buffer("centre_px", centre_px.clone())
        self.max_step_px = float(max_step_px)
        self.config = config

    @classmethod
    def untrained(
        cls, num_points: int, num_arms: int, centre_px: torch.Tensor, max_step_px: float,
        config: SACConfig | None = None,
    ) -> SACPolicy:  # fmt: skip
        """A policy with freshly initialised weights (the shape :func:`train_sac` trains)."""
        config = config or SACConfig()
        return cls(actor_net(num_points, num_arms, config), centre_px, max_step_px, config)

    def plan(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, target_px: torch.Tensor
    ) -> torch.Tensor:
        if robot_px.shape[-2] != self.centre_px.shape[0]:
            raise ValueError(
                f"the policy was trained for {self.centre_px.shape[0]} arms, got "
                f"robot_px {tuple(robot_px.shape)}"
            )
        obs = sac_observation(tissue_px, robot_px, target_px, self.centre_px, self.config)
        with torch.no_grad():
            loc, _ = self.actor(obs)
        return (torch.tanh(loc) * self.max_step_px).reshape(robot_px.shape)


def actor_net(num_points: int, num_arms: int, config: SACConfig) -> nn.Module:
    """Observation -> ``(loc, scale)`` of the pre-tanh Gaussian over ``2 A`` action numbers."""
    return nn.Sequential(
        MLP(in_features=4 * num_points + 2 * num_arms, out_features=4 * num_arms,
            num_cells=list(config.hidden), activation_class=nn.ReLU),
        NormalParamExtractor(),
    )  # fmt: skip


def _critic(num_points: int, num_arms: int, config: SACConfig) -> ValueOperator:
    net = MLP(in_features=4 * num_points + 4 * num_arms, out_features=1,
              num_cells=list(config.hidden), activation_class=nn.ReLU)  # fmt: skip
    return ValueOperator(net, in_keys=["observation", "action"])


@dataclass
class SACRun:
    """What :func:`train_sac` did.

    Attributes:
        policy: the trained actor as a deterministic :class:`SACPolicy`.
        actions: actions of experience taken (over all envs of a batch).
        updates: gradient steps (each one of the critics, the actor and the temperature).
        episodes: episodes ended (by success or by ``episode_length``).
        successes: of them, the ones that ended at success.
        loss: the last update's losses (``loss_actor``, ``loss_qvalue``, ``loss_alpha``,
            ``alpha``, ``entropy``), NaN before the first.
    """

    policy: SACPolicy
    actions: int
    updates: int
    episodes: int
    successes: int
    loss: dict[str, float]


def train_sac(
    env,
    config: SACConfig | None = None,
    *,
    actions: int,
    snapshots: Sequence[int] = (),
    on_snapshot: Callable[[int, SACPolicy], None] | None = None,
    progress: bool = False,
) -> SACRun:
    """Train SAC on ``env`` for ``actions`` actions of experience.

    With a batched env (``[B]``, e.g. ``tissuerl.make(task, batch_size=[8])``) the B tissues
    act side by side: each env step is B actions and ``B * updates_per_action`` updates, and
    each tissue resets on its own (a partial reset) at success or after ``episode_length``.

    Args:
        env: an env with the task contract (``tissuerl.envs.TaskEnv``), batch ``()`` or
            ``[B]``, state observations.
        config: the settings (default: :class:`SACConfig`'s).
        actions: actions of experience to take (rounded up to whole env steps).
        snapshots: action counts at which ``on_snapshot`` is called, each once, as soon as
            that many actions have been taken.
        on_snapshot: ``on_snapshot(actions_taken, policy)``; ``policy`` is a copy, yours.
        progress: a ``tqdm`` bar over the actions.

    Returns:
        The policy and the run's counters.

    Raises:
        ValueError: ``actions`` < 1, a snapshot outside ``[1, actions]``, or an env batch
            of more than one dimension.
    """
    config = config or SACConfig()
    if actions < 1:
        raise ValueError(f"train_sac needs actions >= 1, got {actions}")
    marks = sorted({int(m) for m in snapshots})
    if marks and not 1 <= marks[0] <= marks[-1] <= actions:
        raise ValueError(f"snapshots must lie in [1, {actions}] actions, got {list(snapshots)}")
    if len(env.batch_size) > 1:
        raise ValueError(f"train_sac takes an env of batch () or [B], got {env.batch_size}")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        return _train(env, config, actions, marks, on_snapshot, progress)


def _train(env, config, actions, marks, on_snapshot, progress) -> SACRun:
    from tqdm.auto import tqdm

    p, a = env.num_points, env.num_arms
    bs = env.batch_size
    n = bs.numel()
    bound = float(env.task_spec.max_step_px)
    centre = workspace_centre(env)
    policy = SACPolicy.untrained(p, a, centre, bound, config)
    module = TensorDictModule(policy.actor, in_keys=["observation"], out_keys=["loc", "scale"])
    actor = ProbabilisticActor(
        module, in_keys=["loc", "scale"], spec=Bounded(-1.0, 1.0, (2 * a,)),
        distribution_class=TanhNormal, distribution_kwargs={"low": -1.0, "high": 1.0},
        default_interaction_type=InteractionType.RANDOM,
    )  # fmt: skip
    loss = SACLoss(
        actor, _critic(p, a, config), num_qvalue_nets=2, loss_function="l2",
        alpha_init=config.alpha_init, action_spec=Bounded(-1.0, 1.0, (2 * a,)),
    )  # fmt: skip
    loss.make_value_estimator(gamma=config.gamma)
    target = SoftUpdate(loss, tau=config.tau)
    groups = (loss.actor_network_params, loss.qvalue_network_params)
    optims = [torch.optim.Adam(list(g.flatten_keys().values()), lr=config.lr) for g in groups]
    optims.append(torch.optim.Adam([loss.log_alpha], lr=config.lr))
    generator = torch.Generator().manual_seed(config.seed)
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(config.buffer_size), batch_size=config.batch_size,
        generator=generator,
    )  # fmt: skip

    def observe(td):
        obs = sac_observation(td["tissue_px"], td["robot_px"], td["target_px"], centre, config)
        return obs.reshape(n, -1)

    env.set_seed(config.seed)
    obs_td = env.reset()
    steps = torch.zeros(n, dtype=torch.long)
    taken = updates = episodes = successes = 0
    last = {k: math.nan for k in ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")}
    bar = tqdm(total=actions, desc="sac", disable=not progress, dynamic_ncols=True)
    while taken < actions:
        obs = observe(obs_td)
        if taken < config.warmup:
            act = torch.rand(n, 2 * a) * 2 - 1
        else:
            with torch.no_grad():
                act = actor(TensorDict(observation=obs, batch_size=[n]))["action"]
        step_in = obs_td.clone(False)
        step_in.set("action", (act * bound).reshape(*bs, a, 2))
        nxt = env.step(step_in).get("next")
        steps += 1
        terminated = nxt["terminated"].reshape(n, 1)
        truncated = (steps >= config.episode_length).reshape(n, 1) | nxt["truncated"].reshape(n, 1)
        reward = nxt["reward"].reshape(n, 1) / config.reward_scale_px2
        buffer.extend(TensorDict(
            observation=obs, action=act,
            next=TensorDict(observation=observe(nxt), reward=reward, terminated=terminated,
                            truncated=truncated, done=terminated | truncated, batch_size=[n]),
            batch_size=[n],
        ))  # fmt: skip
        taken += n
        bar.update(n)
        if taken >= config.warmup and len(buffer) >= config.batch_size:
            for _ in range(n * config.updates_per_action):
                losses = loss(buffer.sample())
                # one backward: SACLoss detaches the critics in the actor's loss and the
                # log-probabilities in the temperature's, so the three do not mix
                total = losses["loss_qvalue"] + losses["loss_actor"] + losses["loss_alpha"]
                for optim in optims:
                    optim.zero_grad()
                total.backward()
                for optim in optims:
                    optim.step()
                target.step()
                updates += 1
            if n * config.updates_per_action:
                last = {k: float(losses[k].detach()) for k in last}
                bar.set_postfix(q=f"{last['loss_qvalue']:.3g}", alpha=f"{last['alpha']:.2g}")
        while marks and taken >= marks[0]:
            marks.pop(0)
            if on_snapshot is not None:
                on_snapshot(taken, copy.deepcopy(policy))
        done = (terminated | truncated).reshape(-1)
        obs_td = nxt.exclude("reward", "done", "terminated", "truncated")
        if bool(done.any()):
            episodes += int(done.sum())
            successes += int(terminated.reshape(-1)[done].sum())
            steps[done] = 0
            obs_td.set("_reset", done.reshape(*bs, 1))
            obs_td = env.reset(obs_td).exclude("_reset")
    bar.close()
    return SACRun(policy, taken, updates, episodes, successes, last)
