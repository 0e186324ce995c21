"""Replay buffers of tissue transitions: a demonstration buffer and an exploration buffer.

Both are torchrl ``TensorDictReplayBuffer`` objects (uniform sampling, the paper's), kept apart
so a user can weigh expert data against the robot's own experience, and sampled together by
:class:`MixedReplayBuffer` with a configurable mix.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.frames import IMAGE, Frame, frame_named

__all__ = [
    "TRANSITION_KEYS",
    "MixedReplayBuffer",
    "make_buffer",
    "to_transitions",
    "transition_keys",
]


def transition_keys(frame: Frame = IMAGE) -> tuple:
    """The transition schema of a frame: positions, ``action`` and the next positions."""
    t, r = frame.tissue_key, frame.robot_key
    return (t, r, "action", ("next", t), ("next", r))


#: The transition schema every image-frame buffer holds (float32 pixels).
TRANSITION_KEYS: tuple = transition_keys(IMAGE)


def make_buffer(
    capacity: int = 100_000,
    *,
    seed: int | None = None,
    memmap_dir: str | Path | None = None,
) -> TensorDictReplayBuffer:
    """A uniform-sampling torchrl buffer over ``LazyTensorStorage`` (or ``LazyMemmapStorage``).

    Args:
        capacity: most transitions kept (oldest overwritten first).
        seed: seed of the sampler's private generator (same seed, same minibatches).
        memmap_dir: keep the storage in memory-mapped files under this folder instead of RAM.
    """
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    if memmap_dir is None:
        storage = LazyTensorStorage(capacity)
    else:
        storage = LazyMemmapStorage(capacity, scratch_dir=str(memmap_dir))
    generator = torch.Generator()
    if seed is None:
        generator.seed()
    else:
        generator.manual_seed(int(seed))
    return TensorDictReplayBuffer(storage=storage, generator=generator)


def to_transitions(tensordict: TensorDictBase, frame: Frame = IMAGE) -> TensorDictBase:
    """The transition schema out of an env step's output, as float32, flattened to ``[N]``.

    Args:
        tensordict: the output of ``env.step`` (root observation, ``action``, ``next``), with
            any batch shape.
        frame: the positions' frame, whose keys are kept.
    """
    keys = transition_keys(frame)
    missing = [k for k in keys if k not in tensordict.keys(include_nested=True)]
    if missing:
        raise KeyError(f"a transition needs {list(keys)}; missing {missing}")
    out = tensordict.select(*keys).to(torch.float32)
    return out.reshape(-1) if out.batch_dims != 1 else out


class MixedReplayBuffer:
    """Samples a demonstration buffer and an exploration buffer together.

    With ``demo_fraction=None`` a minibatch is uniform over the union of the two (as if they
    were one replay memory, the paper's Algorithm 2); with a number in ``[0, 1]`` that share of
    every minibatch comes from the demonstrations while both hold data. The object offers what
    :class:`~tissuerl.models.DynamicsTrainer` uses of a replay buffer (``sample``, ``len``,
    slicing), so it can be passed as one.

    Args:
        demos: the demonstration buffer (filled once, never overwritten by exploration).
        explore: the exploration buffer (the robot's own experience).
        demo_fraction: share of each minibatch drawn from ``demos``, or ``None``.
        seed: seed of the generator that splits minibatches between the buffers.
        frame: the positions' frame (the transitions' keys).

    Examples:
        >>> from tissuerl.data import MixedReplayBuffer, make_buffer
        >>> rb = MixedReplayBuffer(make_buffer(1000, seed=0), make_buffer(1000, seed=1), seed=2)
        >>> len(rb)
        0
    """

    def __init__(
        self,
        demos: TensorDictReplayBuffer | None = None,
        explore: TensorDictReplayBuffer | None = None,
        *,
        demo_fraction: float | None = None,
        seed: int | None = None,
        frame: Frame = IMAGE,
    ) -> None:
        if demo_fraction is not None and not 0.0 <= demo_fraction <= 1.0:
            raise ValueError(f"demo_fraction must be in [0, 1] or None, got {demo_fraction}")
        self.demos = demos if demos is not None else make_buffer(seed=seed)
        self.explore = explore if explore is not None else make_buffer(seed=seed)
        self.demo_fraction = demo_fraction
        self.frame = frame
        self.keys = transition_keys(frame)
        self.generator = torch.Generator()
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(int(seed) + 7919)

    def __len__(self) -> int:
        return len(self.demos) + len(self.explore)

    def extend(self, transitions: TensorDictBase) -> None:
        """Adds the robot's own experience (to the exploration buffer)."""
        self.explore.extend(to_transitions(transitions, self.frame))

    def extend_demos(self, transitions: TensorDictBase) -> None:
        """Adds demonstration transitions."""
        self.demos.extend(to_transitions(transitions, self.frame))

    def _split(self, batch_size: int) -> int:
        """How many of ``batch_size`` come from the demonstrations."""
        nd, ne = len(self.demos), len(self.explore)
        if nd == 0 or ne == 0:
            return batch_size if ne == 0 else 0
        if self.demo_fraction is not None:
            return round(self.demo_fraction * batch_size)
        # Uniform over the union: a binomial draw with p = share of demos.
        p = torch.full((batch_size,), nd / (nd + ne))
        return int(torch.bernoulli(p, generator=self.generator).sum())

    def sample(self, batch_size: int) -> TensorDictBase:
        """A minibatch ``[batch_size]`` of transitions (with replacement, uniform per buffer)."""
        if len(self) == 0:
            raise ValueError("both replay buffers are empty: add transitions before sampling")
        k = self._split(int(batch_size))
        parts = []
        if k > 0:
            parts.append(self.demos.sample(k).select(*self.keys))
        if batch_size - k > 0:
            parts.append(self.explore.sample(batch_size - k).select(*self.keys))
        return torch.cat(parts, 0) if len(parts) > 1 else parts[0]

    def __getitem__(self, index) -> TensorDictBase:
        """Indexes the concatenation ``[demos, explore]`` (e.g. ``rb[:len(rb)]``)."""
        return self.contents()[index]

    def contents(self) -> TensorDictBase:
        """Every transition held, demonstrations first."""
        parts = [b[: len(b)].select(*self.keys) for b in (self.demos, self.explore) if len(b)]
        if not parts:
            raise ValueError("both replay buffers are empty")
        return torch.cat(parts, 0) if len(parts) > 1 else parts[0]

    # -- persistence ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Both buffers' torchrl state (contents, writer, sampler RNG) and the split RNG."""
        return {
            "demos": self.demos.state_dict(),
            "explore": self.explore.state_dict(),
            "demo_fraction": self.demo_fraction,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.demos.load_state_dict(state["demos"])
        self.explore.load_state_dict(state["explore"])
        self.demo_fraction = state["demo_fraction"]
        self.generator.set_state(state["generator"])

    def save(self, path: str | Path) -> Path:
        """Writes both buffers under ``path`` in torchrl's on-disk format (``dumps``)."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        for name, buffer in (("demos", self.demos), ("explore", self.explore)):
            if len(buffer):
                buffer.dumps(path / name)
        torch.save({"demo_fraction": self.demo_fraction, "frame": self.frame.name}, path / "mix.pt")
        return path

    @classmethod
    def load(cls, path: str | Path, *, capacity: int = 100_000, seed: int | None = None):
        """Reads buffers written by :meth:`save` (an absent part loads empty)."""
        path = Path(path)
        if not (path / "mix.pt").exists():
            raise FileNotFoundError(f"{path} holds no saved MixedReplayBuffer (no mix.pt)")
        meta = torch.load(path / "mix.pt")
        out = cls(
            make_buffer(capacity, seed=seed),
            make_buffer(capacity, seed=seed),
            demo_fraction=meta["demo_fraction"],
            seed=seed,
            frame=frame_named(meta.get("frame", "image")),
        )
        for name in ("demos", "explore"):
            if (path / name).exists():
                getattr(out, name).loads(path / name)
        return out
