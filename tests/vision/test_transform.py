"""VisionTransform on a small rendering env (TissueEnv itself: test_env_accuracy.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

from tissuerl.vision import TrackerConfig, VisionTransform
from tissuerl.vision.synthetic import render_scene

TISSUE = np.array([[260.0, 200.0], [380.0, 200.0], [260.0, 300.0], [380.0, 300.0]])
ROBOT = np.array([[200.0, 120.0], [440.0, 120.0]])


class MarkerEnv(EnvBase):
    """Wrists move by the action; the tissue follows at half the mean wrist motion.

    Renders synthetic frames; ``tissue_px``/``robot_px`` are the exact centres drawn.
    """

    def __init__(self, num_points: int = 4, pixels: bool = True, seed: int = 0):
        super().__init__(batch_size=())
        self.num_points = num_points
        self.pixels = pixels
        obs = {
            "tissue_px": Unbounded(shape=(num_points, 2), dtype=torch.float32),
            "robot_px": Unbounded(shape=(2, 2), dtype=torch.float32),
        }
        if pixels:
            obs["pixels"] = Bounded(0, 255, shape=(482, 644, 3), dtype=torch.uint8)
        self.observation_spec = Composite(obs)
        self.action_spec = Bounded(-10.0, 10.0, shape=(2, 2), dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,))
        self._set_seed(seed)

    def _obs(self):
        td = TensorDict(
            tissue_px=torch.tensor(self.t, dtype=torch.float32),
            robot_px=torch.tensor(self.r, dtype=torch.float32),
        )
        if self.pixels:
            td["pixels"] = torch.from_numpy(render_scene(self.t, self.r))
        return td

    def _reset(self, tensordict=None, **kwargs):
        self.t = TISSUE[: self.num_points] + self.rng.uniform(-5, 5, (self.num_points, 2))
        self.r = ROBOT + self.rng.uniform(-5, 5, (2, 2))
        return self._obs()

    def _step(self, tensordict):
        a = tensordict["action"].numpy().astype(np.float64)
        self.r = np.clip(self.r + a, ROBOT - 60, ROBOT + 60)
        self.t = self.t + 0.5 * a.mean(axis=0)
        td = self._obs()
        td["reward"] = torch.zeros(1)
        td["done"] = torch.zeros(1, dtype=torch.bool)
        return td

    def _set_seed(self, seed):
        self.rng = np.random.default_rng(seed)


def test_vision_transform_passes_check_env_specs_and_matches_the_state():
    env = TransformedEnv(MarkerEnv(), VisionTransform())
    check_env_specs(env, seed=0)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(15):
        assert td["tissue_found"].all() and td["robot_found"].all()
        assert td["tracking_ok"].shape == (1,) and td["tracking_ok"].item()
        np.testing.assert_allclose(td["tissue_px"], env.base_env.t, atol=0.3)
        np.testing.assert_allclose(td["robot_px"], env.base_env.r, atol=0.3)
        action = torch.rand(2, 2, generator=gen) * 20 - 10
        td = env.step(td.set("action", action))["next"]
    rollout = env.rollout(5, break_when_any_done=False)
    assert rollout["next", "tissue_px"].shape == (5, 4, 2)
    assert rollout["next", "tissue_found"].dtype == torch.bool


def test_vision_output_follows_the_frames_not_the_state():
    env = TransformedEnv(MarkerEnv(), VisionTransform())
    td = env.reset()
    action = torch.tensor([[6.0, 0.0], [6.0, 0.0]])
    for _ in range(6):
        td = env.step(td.set("action", action))["next"]
    base = env.base_env
    np.testing.assert_allclose(td["robot_px"], base.r, atol=0.3)
    np.testing.assert_allclose(td["tissue_px"], base.t, atol=0.3)


def test_counts_come_from_the_parent_env():
    env = TransformedEnv(MarkerEnv(num_points=3), VisionTransform())
    assert env.observation_spec["tissue_px"].shape == (3, 2)
    assert env.observation_spec["tissue_found"].shape == (3,)
    assert env.transform.config.class_named("tissue").num_points == 3
    td = env.reset()
    assert td["tissue_found"].all()


def test_fixed_layout_and_no_layout():
    # expected_from as a mapping: the first frame is labelled against it, in its order.
    layout = {"tissue": TISSUE[::-1], "robot": ROBOT}
    env = TransformedEnv(MarkerEnv(), VisionTransform(expected_from=layout))
    td = env.reset()
    np.testing.assert_allclose(td["tissue_px"], TISSUE[::-1], atol=6.0)
    # expected_from=None: raster order of the first frame.
    env = TransformedEnv(MarkerEnv(), VisionTransform(TrackerConfig(), expected_from=None))
    td = env.reset()
    v = td["tissue_px"][:, 1]
    assert (v[:2] < 250).all() and (v[2:] > 250).all()


def test_reset_restarts_tracking():
    env = TransformedEnv(MarkerEnv(), VisionTransform())
    td = env.reset()
    for _ in range(3):
        td = env.step(td.set("action", torch.full((2, 2), 9.0)))["next"]
    td = env.reset()  # markers jump back: a fresh track, not a lost one
    assert td["tracking_ok"].item() and td["tissue_found"].all()
    np.testing.assert_allclose(td["tissue_px"], env.base_env.t, atol=0.3)


def test_env_without_pixels_is_refused_with_a_hint():
    with pytest.raises(KeyError, match="from_pixels=True"):
        TransformedEnv(MarkerEnv(pixels=False), VisionTransform()).observation_spec  # noqa: B018


def test_expected_from_is_checked():
    with pytest.raises(ValueError, match="expected_from"):
        VisionTransform(expected_from="config")


def test_batched_env_and_partial_reset():
    from torchrl.envs import SerialEnv

    env = TransformedEnv(SerialEnv(2, lambda: MarkerEnv()), VisionTransform())
    assert env.observation_spec["tissue_px"].shape == (2, 4, 2)
    assert env.observation_spec["tracking_ok"].shape == (2, 1)
    td = env.reset()
    assert td["tracking_ok"].all() and td["tissue_found"].all()
    td = env.step(td.set("action", torch.full((2, 2, 2), 4.0)))["next"]
    before = td["tissue_px"].clone()
    # As collectors do: the current data plus the mask of the envs to reset.
    reset = env.reset(td.clone().set("_reset", torch.tensor([[True], [False]])))
    # The env that was not reset keeps its last vision result, flags included.
    assert reset["tracking_ok"].all() and reset["tissue_found"].all()
    torch.testing.assert_close(reset["tissue_px"][1], before[1])
    assert (reset["tissue_px"][0] - before[0]).abs().max() > 0.5  # env 0 started over
    env.close()
