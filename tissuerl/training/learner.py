"""The learning state shared by both algorithms: world model, optimiser, buffers, counters."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from tissuerl.data import MixedReplayBuffer
from tissuerl.models import DynamicsTrainer
from tissuerl.training.config import LfDConfig, MBRLConfig

__all__ = ["Learner"]


class Learner:
    """Keeps a world model trained on a :class:`~tissuerl.data.MixedReplayBuffer`.

    :meth:`observe` stores the robot's experience and takes ``train_steps_per_action`` Adam
    steps per transition (the paper's "choose mini batch and train dynamics model" after every
    action) once ``warmup`` transitions are held, or straight away once the model has been
    trained (pretrained on demonstrations, however few). Counters and the optimiser are part
    of :meth:`state_dict`, so a checkpoint resumes the same run.

    Args:
        model: the world model (:class:`~tissuerl.models.TissueDynamics` or an ensemble).
        buffers: demonstration + exploration buffers.
        lr: Adam learning rate.
        batch_size: minibatch size.
        train_steps_per_action: gradient steps per new transition.
        warmup: transitions held (both buffers) before an untrained model starts training.
        refit_every: refit the model's normalisation every this many actions (0: only once).
        normalize: fit input/output normalisation (our addition); ``False`` trains on raw
            pixels as the paper does.

    Examples:
        >>> from tissuerl.data import MixedReplayBuffer
        >>> from tissuerl.models import TissueDynamics
        >>> learner = Learner(TissueDynamics(seed=0), MixedReplayBuffer(seed=0))
        >>> learner.actions, learner.train_steps
        (0, 0)
    """

    def __init__(
        self,
        model: torch.nn.Module,
        buffers: MixedReplayBuffer,
        *,
        lr: float = 0.01,
        batch_size: int = 200,
        train_steps_per_action: int = 1,
        warmup: int = 200,
        refit_every: int = 0,
        normalize: bool = True,
    ) -> None:
        self.model = model
        self.buffers = buffers
        self.trainer = DynamicsTrainer(
            model, buffers, lr=lr, batch_size=batch_size, normalize=normalize
        )
        self.normalize = normalize
        self.train_steps_per_action = int(train_steps_per_action)
        self.warmup = int(warmup)
        self.refit_every = int(refit_every)
        self.actions = 0
        self.last_loss = math.nan
        self._last_refit = 0

    @classmethod
    def from_config(
        cls, model: torch.nn.Module, buffers: MixedReplayBuffer, config: MBRLConfig | LfDConfig
    ) -> Learner:
        """A learner with a loop configuration's settings (lr, batch, steps per action, ...).

        ``MBRLConfig`` also sets ``warmup`` and ``refit_every``; LfD keeps the defaults (its
        model is pretrained, so it learns online from the first action).
        """
        extra = {}
        if isinstance(config, MBRLConfig):
            extra = dict(warmup=config.warmup, refit_every=config.refit_every)
        return cls(
            model,
            buffers,
            lr=config.lr,
            batch_size=config.batch_size,
            train_steps_per_action=config.train_steps_per_action,
            normalize=config.normalize,
            **extra,
        )

    @property
    def train_steps(self) -> int:
        return self.trainer.num_steps

    def fit_normalization(self) -> None:
        """Refits the model's input/output normalisation on everything held."""
        if self.normalize:
            self.trainer.fit_normalization()
        self._last_refit = self.actions

    def pretrain(self, steps: int, *, progress: bool = False) -> list[float]:
        """``steps`` Adam steps on what the buffers hold (normalisation fitted first)."""
        if len(self.buffers) < 2:
            raise ValueError("pretraining needs transitions in the buffers (load demonstrations)")
        self.fit_normalization()
        losses = []
        iterator = range(steps)
        if progress:
            from tqdm.auto import tqdm

            iterator = tqdm(iterator, desc="pretrain", leave=False)
        for _ in iterator:
            losses.append(self.trainer.step())
        if losses:
            self.last_loss = losses[-1]
        return losses

    def observe(self, transitions: TensorDictBase, *, train: bool = True) -> float:
        """Stores transitions ``[N]`` (own experience) and trains; returns the last loss."""
        n = transitions.batch_size.numel()
        self.buffers.extend(transitions)
        self.actions += n
        if not train or (len(self.buffers) < self.warmup and self.train_steps == 0):
            return self.last_loss
        fitted = bool(self.trainer.members[0].input_norm.fitted) or not self.normalize
        if not fitted or (self.refit_every and self.actions - self._last_refit >= self.refit_every):
            self.fit_normalization()
        for _ in range(self.train_steps_per_action * n):
            self.last_loss = self.trainer.step()
        return self.last_loss

    def state_dict(self) -> dict:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.trainer.optimizer.state_dict(),
            "train_steps": self.trainer.num_steps,
            "buffers": self.buffers.state_dict(),
            "actions": self.actions,
            "last_loss": self.last_loss,
            "last_refit": self._last_refit,
        }

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.trainer.optimizer.load_state_dict(state["optimizer"])
        self.trainer.num_steps = int(state["train_steps"])
        self.buffers.load_state_dict(state["buffers"])
        self.actions = int(state["actions"])
        self.last_loss = float(state["last_loss"])
        self._last_refit = int(state["last_refit"])
