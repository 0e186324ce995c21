"""Vision against TissueEnv's exact projection, on rendered frames of random deformed states.

Rendering is software OpenGL here (~1 s a frame), so the 200 frames are rendered once per
module and shared by the checks.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco")

from torchrl.envs import Compose, RenameTransform, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from tissuerl.envs import TissueEnv  # noqa: E402
from tissuerl.vision import MarkerTracker, VisionTransform  # noqa: E402
from tissuerl.vision.synthetic import corrupt  # noqa: E402

NUM_FRAMES = 200
EPISODE = 50  # reset every 50 random actions: four different starts

CORRUPTIONS = {
    "noise_sigma10": dict(noise_std=10.0),
    "brightness_0.7": dict(brightness=0.7),
    "brightness_1.3": dict(brightness=1.3),
    "blur_5x5": dict(blur=5),
}


def _vision_env(seed: int = 0) -> TransformedEnv:
    # The copy keeps the env's exact projection beside what vision makes of the frames.
    exact = RenameTransform(
        ["tissue_px", "robot_px"], ["exact_tissue_px", "exact_robot_px"], create_copy=True
    )
    return TransformedEnv(TissueEnv(from_pixels=True, seed=seed), Compose(exact, VisionTransform()))


@pytest.fixture(scope="module")
def rollout():
    env = _vision_env(seed=0)
    gen = torch.Generator().manual_seed(0)
    bound = env.base_env.config.max_step_px
    rows, td = [], None
    for k in range(NUM_FRAMES):
        if k % EPISODE == 0 or bool(td["done"].item()):
            td = env.reset()
            start = True
        else:
            action = (torch.rand(env.base_env.num_arms, 2, generator=gen) * 2 - 1) * bound
            td = env.step(td.set("action", action))["next"]
            start = False
        rows.append(
            {
                key: td[key].clone()
                for key in (
                    "pixels",
                    "tissue_px",
                    "robot_px",
                    "exact_tissue_px",
                    "exact_robot_px",
                    "tissue_found",
                    "robot_found",
                    "tracking_ok",
                )
            }
            | {"start": start}
        )
    env.close()
    return rows


@pytest.mark.slow
def test_vision_matches_the_exact_projection_on_200_rendered_frames(rollout):
    err = []
    for row in rollout:
        assert row["tracking_ok"].item() and row["tissue_found"].all() and row["robot_found"].all()
        for key in ("tissue", "robot"):
            d = (row[f"{key}_px"] - row[f"exact_{key}_px"]).norm(dim=-1)
            err.append(d)
    err = torch.cat(err)
    print(f"vision vs exact projection: mean {err.mean():.3f} px, max {err.max():.3f} px")
    assert err.mean() <= 0.3
    assert err.max() <= 1.0


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_rendered_frames_under_corruption_track_without_swaps(rollout, name):
    rng = np.random.default_rng(sorted(CORRUPTIONS).index(name))
    tracker = MarkerTracker()
    err = []
    for row in rollout:
        exact = {k: row[f"exact_{k}_px"].numpy() for k in ("tissue", "robot")}
        if row["start"]:
            tracker.reset(expected=exact)
        res = tracker.track(corrupt(row["pixels"].numpy(), rng=rng, **CORRUPTIONS[name]))
        assert res.tracking_ok
        for key, gt in exact.items():
            d = np.linalg.norm(res.positions[key][:, None] - gt[None], axis=-1)
            assert (d.argmin(axis=1) == np.arange(len(gt))).all(), "labels swapped"
            err.extend(np.diag(d))
    assert np.mean(err) <= 1.0, np.mean(err)


@pytest.mark.slow
def test_vision_env_passes_check_env_specs():
    env = TransformedEnv(TissueEnv(from_pixels=True, seed=1), VisionTransform())
    check_env_specs(env, seed=1)
    spec = env.observation_spec
    assert spec["tissue_px"].shape == (env.base_env.num_points, 2)
    assert spec["robot_found"].shape == (env.base_env.num_arms,)
    assert spec["tracking_ok"].shape == (1,)
    env.close()
