"""The recording driver steps the env's physics exactly; its fast camera keeps the markers."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tissuerl.demos import SimCamera, SimDriver
from tissuerl.envs import TissueEnv
from tissuerl.vision import MarkerTracker

ACTIONS = np.array(
    [
        [[6.0, -2.0], [-3.0, 4.0]],
        [[12.0, 0.0], [0.0, -7.5]],  # beyond the bound: clipped like the env does
        [[-4.0, 5.0], [2.0, 2.0]],
    ]
)


@pytest.fixture(scope="module")
def driver():
    d = SimDriver(frames_per_period=2)
    yield d
    d.close()


def test_driver_steps_exactly_like_the_env_with_frames_inside_periods(driver):
    env = TissueEnv(seed=0)
    td = env.reset()
    driver.reset()
    try:
        for action in ACTIONS:
            td = env.step(td.set("action", torch.as_tensor(action, dtype=torch.float32)))["next"]
            frames = driver.step(action.astype(np.float32))
            assert len(frames) == 2
            np.testing.assert_allclose(driver.tissue_px(), td["tissue_px"].numpy(), atol=1e-4)
            np.testing.assert_allclose(driver.wrist_px(), td["robot_px"].numpy(), atol=1e-4)
    finally:
        env.close()
    assert driver.steps == len(ACTIONS)
    assert driver.fps == 4.0


def test_fast_camera_keeps_marker_centroids_exact(driver):
    driver.reset(driver.task.rest_wrist_px + np.array([[20.0, -15.0], [-10.0, 25.0]]))
    tracker = MarkerTracker()
    tracker.reset({"tissue": driver.tissue_px(), "robot": driver.wrist_px()})
    result = tracker.track(driver.render())
    assert result.tracking_ok and result.found["tissue"].all() and result.found["robot"].all()
    assert np.abs(result.measured["tissue"] - driver.tissue_px()).max() < 0.15
    assert np.abs(result.measured["robot"] - driver.wrist_px()).max() < 0.15


def test_full_camera_is_the_envs_own_render():
    d = SimDriver()
    try:
        fast = d.render()  # the driver's own (fast) camera is made first
        full = SimCamera(d.sim, fast=False)
        reference = d.sim.render()
        assert np.array_equal(full.render(), reference)
        assert not np.array_equal(fast, reference)
        full.close()
    finally:
        d.close()


def test_frames_per_period_must_divide_the_substeps():
    with pytest.raises(ValueError, match="must divide"):
        SimDriver(frames_per_period=3)
