"""Atomic checkpoints of a learning run: model, optimiser, buffers, counters, RNG states."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import torch

__all__ = ["Checkpointer", "CheckpointError"]


class CheckpointError(RuntimeError):
    """A checkpoint could not be read or does not belong to this run."""


class Checkpointer:
    """Saves a state dictionary every ``every`` actions into one file, atomically.

    The file is written next to its destination and renamed over it (``os.replace``), so a
    kill at any moment leaves either the previous checkpoint or the new one, never half of
    one; a run resumed from it loses at most the last interval.

    Args:
        path: the checkpoint file (``.pt``).
        every: interval in actions (0: only explicit :meth:`save` calls).

    Examples:
        >>> import tempfile, pathlib
        >>> ckpt = Checkpointer(pathlib.Path(tempfile.mkdtemp()) / "run.pt", every=100)
        >>> ckpt.due(99), ckpt.due(100)
        (False, True)
    """

    def __init__(self, path: str | Path, every: int = 500) -> None:
        if every < 0:
            raise ValueError(f"every must be >= 0, got {every}")
        self.path = Path(path)
        self.every = int(every)
        self.last_saved = 0

    def due(self, actions: int) -> bool:
        """Whether a checkpoint falls due at ``actions`` (a new multiple of ``every``)."""
        return self.every > 0 and actions // self.every > self.last_saved // self.every

    def save(self, state: dict, actions: int) -> Path:
        """Writes ``state`` (anything ``torch.save`` takes) atomically; returns the path."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=self.path.name + ".", suffix=".tmp", dir=self.path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                torch.save({"actions": int(actions), "state": state}, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        self.last_saved = int(actions)
        return self.path

    def exists(self) -> bool:
        return self.path.exists()

    def load(self) -> tuple[int, dict]:
        """``(actions, state)`` of the saved checkpoint."""
        if not self.path.exists():
            raise CheckpointError(f"no checkpoint at {self.path}: run without --resume first")
        try:
            # Our own file holds numpy/generator states beside tensors: full unpickling.
            blob = torch.load(self.path, weights_only=False)
        except Exception as exc:  # a truncated or foreign file
            raise CheckpointError(f"could not read checkpoint {self.path}: {exc}") from exc
        self.last_saved = int(blob["actions"])
        return self.last_saved, blob["state"]
