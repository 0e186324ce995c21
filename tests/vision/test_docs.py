"""The Examples blocks of the vision modules run as written."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "tissuerl.vision.calibration",
    "tissuerl.vision.filtering",
    "tissuerl.vision.segmentation",
    "tissuerl.vision.stereo",
    "tissuerl.vision.tracker",
    "tissuerl.vision.transform",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples(name):
    result = doctest.testmod(importlib.import_module(name))
    assert result.attempted > 0 and result.failed == 0
