"""One short scripted demonstration, recorded once per session and shared by the tests.

Rendering is software OpenGL here (~0.1-0.5 s a frame), so the tests reuse it (copying the
files before damaging them).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

pytest.importorskip("mujoco")

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

FRAMES_PER_PERIOD = 2
STEPS = 12


@pytest.fixture(scope="session")
def scripted(tmp_path_factory):
    """A 12-step scripted demonstration at 2 frames per period (4 fps) with its ground truth."""
    from tissuerl.demos import ScriptedConfig, ScriptedDemonstrator

    out = tmp_path_factory.mktemp("scripted")
    demo = ScriptedDemonstrator(
        scripted=ScriptedConfig(min_steps=STEPS, max_steps=STEPS, hesitate_prob=0.2),
        frames_per_period=FRAMES_PER_PERIOD,
        seed=0,
    )
    try:
        ws = demo.driver.task.workspace_px
        centre = ws.mean(axis=1)
        rec = demo.record(
            out / "demo.mkv", start_wrist_px=centre - 25.0, goal_wrist_px=centre + 25.0
        )
    finally:
        demo.close()
    return rec


@pytest.fixture
def demo_copy(scripted, tmp_path):
    """A copy of the shared demonstration (video and sidecar) in the test's own folder."""
    from tissuerl.demos import sidecar_path

    src = scripted.demonstration.path
    dst = tmp_path / src.name
    shutil.copy(src, dst)
    shutil.copy(sidecar_path(src), sidecar_path(dst))
    return Path(dst)


def record_synthetic(path, tissue_frames, robot_frames, *, fps=2.0, control_period=0.5):
    """A demonstration of the given marker positions drawn by the vision tests' renderer, one
    frame per entry; a NaN row is a marker not drawn in that frame (occluded)."""
    from tissuerl.demos import DemoRecorder
    from tissuerl.vision import TrackerConfig
    from tissuerl.vision.synthetic import render_scene

    with DemoRecorder(
        path,
        fps=fps,
        control_period=control_period,
        classes=TrackerConfig.for_counts(len(tissue_frames[0]), len(robot_frames[0])).classes,
        layout={"tissue": tissue_frames[0], "robot": robot_frames[0]},
        source="synthetic",
    ) as rec:
        for tissue, robot in zip(tissue_frames, robot_frames, strict=True):
            rec.write(render_scene(tissue, robot))
    return path


def edit_sidecar(path, edit):
    """Rewrites a demonstration's sidecar after ``edit(parsed_json)``."""
    import json

    from tissuerl.demos import sidecar_path

    side = sidecar_path(path)
    d = json.loads(side.read_text())
    edit(d)
    side.write_text(json.dumps(d))


def load_stereo(path, **kw):
    """``load_stereo_demonstrations`` without a progress bar or summary."""
    from tissuerl.demos import load_stereo_demonstrations

    return load_stereo_demonstrations(path, progress=False, verbose=False, **kw)
