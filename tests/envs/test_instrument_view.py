"""The instruments' view (``TissueEnv.instrument_view``) against what the camera renders: the
occlusion cost calls a marker clear only where the tracker's segmentation finds it."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import tissuerl
from tissuerl.planners import OcclusionCost
from tissuerl.vision import MarkerTracker


@pytest.fixture(scope="module")
def occlusion_env():
    env = tissuerl.make("occlusion", obs_source="state")
    yield env
    env.close()


def test_the_view_matches_the_scene(occlusion_env):
    view = occlusion_env.instrument_view()
    # the paper's camera: 3,480 px/m at the sheet; an 8 mm shaft, a 4.4 mm wrist disc, a
    # 3.6 mm marker, a little larger where they stand above the sheet
    assert view.shaft_half_width_px.tolist() == pytest.approx([14.06, 14.06], abs=0.05)
    assert view.wrist_radius_px == pytest.approx(7.9, abs=0.05)
    assert view.marker_radius_px == pytest.approx(6.3, abs=0.05)
    # shafts leave sideways: left arm to the left (V far right), right arm to the right
    (v0, row0), (v1, row1) = view.vanishing_px.tolist()
    assert v0 > 1500 and v1 < -800 and row0 == pytest.approx(240.5) == row1


def test_a_scene_without_shafts_has_none_in_its_view():
    env = tissuerl.make("paper")
    view = env.instrument_view()
    env.close()
    assert view.shaft_half_width_px.tolist() == [0.0, 0.0]


def test_no_marker_the_cost_calls_clear_is_hidden_and_markers_deep_inside_are(occlusion_env):
    """100 random wrist placements over the full workspace, settled, rendered, segmented."""
    task = occlusion_env.tasks[0]
    cost = OcclusionCost(occlusion_env.instrument_view(), clearance_px=0.0)
    detect = MarkerTracker(occlusion_env.tracker_config).detect
    rng = np.random.default_rng(7)
    depth, seen = [], []
    for _ in range(100):
        ws = task.workspace_px
        task.settle_at(rng.uniform(ws[:, 0], ws[:, 1]))
        blobs = detect(task.sim.render())["tissue"].centroids
        true = task.sim.tissue_px()
        for t in true:  # found where it is: not hidden, its centroid not pulled by a cover
            seen.append(len(blobs) > 0 and bool((np.linalg.norm(blobs - t, axis=1) < 1.5).any()))
        d = cost.depth_px(torch.tensor(true, dtype=torch.float32),
                          torch.tensor(task.sim.wrist_px(), dtype=torch.float32))  # fmt: skip
        depth += d.tolist()
    depth, seen = np.array(depth), np.array(seen)
    assert (~seen).sum() >= 20  # the full workspace does hide markers
    assert not (~seen & (depth == 0)).any()  # every hidden one was predicted
    # a marker more than its own radius inside a cover is gone (the sheet's sag and the
    # marker's height put the model's edge up to 0.2 px off)
    assert seen[depth > cost.view.marker_radius_px + 1.0].sum() == 0
