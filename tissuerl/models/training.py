"""Supervised training of tissue-dynamics models from a replay buffer of transitions."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer

from tissuerl.frames import IMAGE, Frame
from tissuerl.models.dynamics import TissueDynamics
from tissuerl.models.ensemble import TissueDynamicsEnsemble

__all__ = ["DynamicsTrainer", "velocity_targets", "r2_score"]


def velocity_targets(batch: TensorDictBase, frame: Frame = IMAGE) -> torch.Tensor:
    """Observed tissue-point velocity ``next tissue_px - tissue_px`` (the frame's unit per
    period; the frame's keys)."""
    key = frame.tissue_key
    return batch.get(("next", key)) - batch.get(key)


def r2_score(predicted: torch.Tensor, observed: torch.Tensor) -> torch.Tensor:
    """Coefficient of determination over all entries, ``1 - SS_res / SS_tot`` (scalar)."""
    observed = observed.reshape(observed.shape[0], -1)
    predicted = predicted.reshape(observed.shape)
    ss_res = (observed - predicted).pow(2).sum()
    ss_tot = (observed - observed.mean(0)).pow(2).sum()
    return 1.0 - ss_res / ss_tot


class DynamicsTrainer:
    """Adam on minibatches of a replay buffer: the paper's training step.

    Transitions in the buffer carry ``tissue_px``, ``robot_px``, ``action`` (the commanded
    wrist displacement, pixels) and ``("next", "tissue_px")``; the target is the tissue
    velocity ``next tissue_px - tissue_px``. The loss is the mean squared error in normalised
    velocity units (plain pixels when ``normalize=False``). For an ensemble, each member draws
    its own minibatch. Seed the buffer's sampler for repeatable minibatches
    (``TensorDictReplayBuffer(..., generator=torch.Generator().manual_seed(0))``).

    Args:
        model: a :class:`~tissuerl.models.TissueDynamics` or an ensemble of them.
        replay_buffer: a torchrl replay buffer of transition tensordicts.
        lr: Adam learning rate (paper: 0.01).
        batch_size: minibatch size (paper: 200).
        normalize: fit input/output normalisation on the buffer's contents before the first
            step (call :meth:`fit_normalization` again to refit on more data).
        weight_decay: Adam weight decay.
        robot_input: what the model sees as the robot input: ``"action"`` (the commanded
            displacement, the paper's) or ``"measured"`` (``next robot_px - robot_px``, what
            the wrist actually did; planners feed the model the workspace-clamped move, which
            matches this where the env clipped a command).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from tissuerl.models import TissueDynamics
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
        >>> t = torch.rand(500, 4, 2) * 100
        >>> a = torch.randn(500, 2, 2)
        >>> nxt = TensorDict(tissue_px=t + a.mean(1, keepdim=True), batch_size=[500])
        >>> _ = rb.extend(TensorDict(tissue_px=t, robot_px=torch.rand(500, 2, 2), action=a,
        ...                          next=nxt, batch_size=[500]))
        >>> trainer = DynamicsTrainer(TissueDynamics(seed=0), rb)
        >>> losses = trainer.train(50)
    """

    def __init__(
        self,
        model: TissueDynamics | TissueDynamicsEnsemble,
        replay_buffer: ReplayBuffer,
        *,
        lr: float = 0.01,
        batch_size: int = 200,
        normalize: bool = True,
        weight_decay: float = 0.0,
        robot_input: str = "action",
    ) -> None:
        if robot_input not in ("action", "measured"):
            raise ValueError(f"robot_input must be 'action' or 'measured', got {robot_input!r}")
        self.robot_input = robot_input
        self.model = model
        self.replay_buffer = replay_buffer
        self.batch_size = int(batch_size)
        self.normalize = normalize
        self.optimizer = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
        self.num_steps = 0

    @property
    def members(self) -> list[TissueDynamics]:
        if isinstance(self.model, TissueDynamicsEnsemble):
            return list(self.model.members)
        return [self.model]

    def features(self, member: TissueDynamics, batch: TensorDictBase) -> torch.Tensor:
        """The member's raw input vector for a batch of transitions."""
        frame = member.frame
        robot = batch.get(frame.robot_key)
        if self.robot_input == "measured":
            move = batch.get(("next", frame.robot_key)) - robot
        else:
            move = batch.get("action")
        return member.features(batch.get(frame.tissue_key), robot, move)

    def fit_normalization(self, data: TensorDictBase | None = None) -> None:
        """Fits every member's normalisers on ``data`` (default: the whole buffer)."""
        if data is None:
            if len(self.replay_buffer) < 2:
                raise ValueError(
                    "the replay buffer needs at least 2 transitions to fit normalisation"
                )
            data = self.replay_buffer[: len(self.replay_buffer)]
        for member in self.members:
            data = data.to(member.device)
            feats = self.features(member, data)
            member.fit_normalization(feats, velocity_targets(data, member.frame))

    def loss(self, member: TissueDynamics, batch: TensorDictBase) -> torch.Tensor:
        """Mean squared error of one member on a batch, in normalised velocity units."""
        batch = batch.to(member.device)
        feats = self.features(member, batch)
        velocity = velocity_targets(batch, member.frame)
        target = member.output_norm(velocity.reshape(feats.shape[0], -1))
        return (member.forward_normalized(feats) - target).pow(2).mean()

    def step(self) -> float:
        """One Adam step on fresh minibatches; returns the loss (summed over members)."""
        if len(self.replay_buffer) == 0:
            raise ValueError("the replay buffer is empty: add transitions before training")
        if self.normalize and not bool(self.members[0].input_norm.fitted):
            self.fit_normalization()
        total = sum(
            self.loss(member, self.replay_buffer.sample(self.batch_size)) for member in self.members
        )
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self.optimizer.step()
        self.num_steps += 1
        return float(total.detach())

    def train(self, num_steps: int) -> list[float]:
        """Runs :meth:`step` ``num_steps`` times; returns the losses."""
        return [self.step() for _ in range(num_steps)]
