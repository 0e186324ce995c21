"""Fixtures of the planner tests: a linear toy model and a small scene."""

from __future__ import annotations

import pytest
import torch
from planner_toys import LinearToy


@pytest.fixture
def toy() -> LinearToy:
    g = torch.Generator().manual_seed(3)
    return LinearToy(torch.randn(8, 4, generator=g) * 0.6)


@pytest.fixture
def scene() -> dict[str, torch.Tensor]:
    return {
        "tissue": torch.tensor([[200.0, 200.0], [260.0, 200.0], [200.0, 260.0], [260.0, 260.0]]),
        "robot": torch.tensor([[180.0, 230.0], [280.0, 230.0]]),
        "workspace": torch.tensor(
            [[[150.0, 200.0], [210.0, 260.0]], [[250.0, 200.0], [310.0, 260.0]]]
        ),
    }
