"""Shared test settings and fixtures: headless rendering, small thread pools on this 2-core
machine, and scripted demonstrations recorded once per test session."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def scripted_demos(tmp_path_factory) -> list[Path]:
    """Three scripted demonstrations (seed 0), shared by the training and example tests."""
    from tissuerl.demos import record_scripted_demos

    folder = tmp_path_factory.getbasetemp() / "scripted_demos"
    paths = sorted(folder.glob("demo_*.mkv")) if folder.exists() else []
    if len(paths) == 3 and all(Path(f"{p}.json").exists() for p in paths):
        return paths
    return record_scripted_demos(folder, num_demos=3, seed=0)
