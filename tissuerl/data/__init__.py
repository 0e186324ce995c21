"""Replay buffers of tissue transitions (torchrl ``TensorDictReplayBuffer``)."""

from __future__ import annotations

from tissuerl.data.buffers import (
    TRANSITION_KEYS,
    MixedReplayBuffer,
    make_buffer,
    to_transitions,
    transition_keys,
)

__all__ = [
    "TRANSITION_KEYS",
    "MixedReplayBuffer",
    "make_buffer",
    "to_transitions",
    "transition_keys",
]
