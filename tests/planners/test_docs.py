"""The Examples blocks of the models and planners run as written."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "tissuerl.models.dynamics",
    "tissuerl.models.ensemble",
    "tissuerl.models.training",
    "tissuerl.planners.base",
    "tissuerl.planners.cem",
    "tissuerl.planners.jacobian",
    "tissuerl.planners.random_shooting",
    "tissuerl.planners.schedule",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    result = doctest.testmod(importlib.import_module(name))
    assert result.attempted > 0 and result.failed == 0
