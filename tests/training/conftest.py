"""Shared fixtures: three scripted demonstrations, recorded once per test session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def scripted_demos(tmp_path_factory) -> list[Path]:
    """Three scripted demonstrations (seed 0), shared with ``tests/training`` via basetemp."""
    from tissuerl.demos import record_scripted_demos

    folder = tmp_path_factory.getbasetemp() / "scripted_demos"
    paths = sorted(folder.glob("demo_*.mkv")) if folder.exists() else []
    if len(paths) == 3 and all(Path(f"{p}.json").exists() for p in paths):
        return paths
    return record_scripted_demos(folder, num_demos=3, seed=0)
