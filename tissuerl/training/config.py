"""Settings of the learning loops, with the paper's defaults (Methods, "Hyperparameters")."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["MBRLConfig", "LfDConfig"]


@dataclass(frozen=True)
class MBRLConfig:
    """Model-based RL (the paper's Algorithm 1).

    Args:
        exploration_actions: the exploration budget: actions taken with epsilon-greedy before
            pure MPC (paper: 5,000).
        eps_start: epsilon at the first action (paper: 1).
        eps_end: epsilon at the end of the budget (paper: 0.1), reached linearly.
        explore_step_px: step of the random moves and of the planner while learning, pixels
            (paper: 5).
        warmup: transitions collected before training starts (the paper's "predefined
            number"; one minibatch).
        batch_size: minibatch size (paper: 200).
        lr: Adam learning rate (paper: 0.01).
        train_steps_per_action: gradient steps per experience collected (paper: 1).
        episode_length: actions per episode before the tissue is reset (paper: 1,000).
        refit_every: refit the model's input/output normalisation on the buffer every this
            many actions (0: fit once at warm-up).
        normalize: normalise the model's inputs and outputs (our addition; ``False`` trains
            on raw pixels as the paper does, and learns far more slowly: ``docs/results.md``).
        members: world-model members: 1 is the paper's single MLP; more make a
            :class:`~tissuerl.models.TissueDynamicsEnsemble` (each member trained on its own
            minibatches), which the planners over members (``"pets"``) need.
        seed: seed of every random component of the loop.
    """

    exploration_actions: int = 5000
    eps_start: float = 1.0
    eps_end: float = 0.1
    explore_step_px: float = 5.0
    warmup: int = 200
    batch_size: int = 200
    lr: float = 0.01
    train_steps_per_action: int = 1
    episode_length: int = 1000
    refit_every: int = 1000
    normalize: bool = True
    members: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.exploration_actions < 1 or self.episode_length < 1 or self.batch_size < 1:
            raise ValueError("exploration_actions, episode_length and batch_size must be >= 1")
        if not 0.0 <= self.eps_end <= self.eps_start <= 1.0:
            raise ValueError(f"need 0 <= eps_end <= eps_start <= 1, got {self}")
        if self.explore_step_px <= 0 or self.lr <= 0:
            raise ValueError("explore_step_px and lr must be positive")
        if self.warmup < 2 or self.train_steps_per_action < 0 or self.refit_every < 0:
            raise ValueError("need warmup >= 2, train_steps_per_action >= 0, refit_every >= 0")
        if self.members < 1:
            raise ValueError(f"members must be >= 1, got {self.members}")


@dataclass(frozen=True)
class LfDConfig:
    """Learning from demonstration (the paper's Algorithm 2).

    Args:
        pretrain_steps: Adam steps on the demonstration buffer before control (the paper
            trains "with replay memory" without a count).
        batch_size: minibatch size (paper: 200).
        lr: Adam learning rate (paper: 0.01).
        train_steps_per_action: online gradient steps per action during control.
        demo_fraction: share of online minibatches drawn from the demonstrations (``None``:
            uniform over demonstrations and own experience, one replay memory as in the paper).
        threshold_px2: control stops below this total error, px² (``None``: the task's
            ``success_px2``, the paper's 50).
        max_actions: give up after this many actions.
        normalize: normalise the model's inputs and outputs (fitted on the demonstrations).
        members: world-model members: 1 is the paper's single MLP; more make a
            :class:`~tissuerl.models.TissueDynamicsEnsemble` (each member trained on its own
            minibatches), which the planners over members (``"pets"``) need.
        seed: seed of every random component of the loop.
    """

    pretrain_steps: int = 3000
    batch_size: int = 200
    lr: float = 0.01
    train_steps_per_action: int = 1
    demo_fraction: float | None = None
    threshold_px2: float | None = None
    max_actions: int = 1000
    normalize: bool = True
    members: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.pretrain_steps < 0 or self.train_steps_per_action < 0:
            raise ValueError("pretrain_steps and train_steps_per_action must be >= 0")
        if self.batch_size < 1 or self.max_actions < 1 or self.members < 1:
            raise ValueError("batch_size, max_actions and members must be positive")
        if self.threshold_px2 is not None and not self.threshold_px2 > 0:
            raise ValueError(f"threshold_px2 must be positive or None, got {self.threshold_px2}")
        if self.demo_fraction is not None and not 0.0 <= self.demo_fraction <= 1.0:
            raise ValueError(f"demo_fraction must be in [0, 1] or None, got {self.demo_fraction}")
