"""RavenEnv against the fake Raven: the TorchRL contract of TissueEnv, on the robot."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.ros


@pytest.fixture
def raven_env(fake_raven_env):
    offset = np.array([[3.0, 2.0], [-2.0, 3.0], [2.0, -1.0], [-1.0, -2.0]])
    with fake_raven_env(offset, from_pixels=True) as parts:
        yield parts


def test_check_env_specs_against_the_fake_raven(raven_env) -> None:
    from torchrl.envs.utils import check_env_specs

    env, _, _ = raven_env
    check_env_specs(env)


def test_specs_equal_the_simulated_env_seen_through_its_camera(raven_env) -> None:
    """One contract: the robot's specs are the simulator's with vision (both from TaskEnv),
    so a model, planner or buffer built against one runs on the other."""
    envs = pytest.importorskip("tissuerl.envs")
    env, _, _ = raven_env
    sim = envs.TissueEnv(obs_source="vision", seed=0)
    try:
        assert env.observation_spec == sim.observation_spec
        assert env.action_spec == sim.action_spec
        assert env.reward_spec == sim.reward_spec
        assert env.full_done_spec == sim.full_done_spec
    finally:
        sim.close()


def test_rollout_moves_the_tissue_and_observes_it_correctly(raven_env) -> None:
    env, fake, truth = raven_env
    policy_gen = torch.Generator().manual_seed(0)

    def policy(td):
        td["action"] = (torch.rand(2, 2, generator=policy_gen) * 2 - 1) * 10.0
        return td

    td = env.rollout(4, policy)
    assert td["next", "reward"].shape == (4, 1)
    robot = td["next", "robot_px"]
    assert (robot[-1] - td["robot_px"][0]).abs().max() > 1.0  # the wrists moved
    residual = td["next", "servo_residual_px"]
    # within one period on a loaded 2-core box (about 15 camera frames per second get tracked)
    assert residual.median() < 1.5 and residual.max() < 5.0, (residual, env.link.events)
    time.sleep(0.1)
    seen = truth.markers(time.monotonic(), 2.0)
    env.camera.update(time.monotonic(), 2.0)
    last = env.camera.result.measured  # raw centroids of a frame of the wrists at rest
    # the fake draws sub-pixel discs: centroids within 0.09 px of the truth (test_camera)
    np.testing.assert_allclose(last["tissue"], seen[2:], atol=0.25)
    np.testing.assert_allclose(last["robot"], seen[:2], atol=0.25)
    error = td["next", "error_px2"][-1]
    expected = ((td["next", "tissue_px"][-1] - td["target_px"][0]) ** 2).sum()
    assert float(error) == pytest.approx(float(expected), rel=1e-5)
    assert torch.equal(td["next", "reward"], -td["next", "error_px2"])
    assert fake.commands(("applied",))
