"""The kinematic toy backend: its Jacobian, its checks and its camera, each in well under a second.

The toy is the backend ``docs/extending.md`` walks through and the one tests and tutorials use
to drive planners without a simulator, so what it promises (an exact Jacobian, a rendered frame
of the configured size) is checked against the env itself.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from tissuerl.envs import KinematicConfig, KinematicEnv


def test_true_jacobian_is_the_envs_own_response_to_wrist_moves() -> None:
    """``true_jacobian`` is what a planner or a servo is handed as the exact model of the toy:
    each column must be the tissue's response to a one-pixel move of one wrist coordinate (the
    coupling on the same image axis, nothing on the other). A Jacobian of NaNs, or one with the
    axes mixed up, would send a Jacobian servo the wrong way with nothing to say why."""
    env = KinematicEnv(seed=0)
    jac = env.true_jacobian()
    assert jac.shape == (4 * 2, 2 * 2) and jac.dtype == torch.float32
    start = env.reset()
    columns = []
    for arm in range(2):
        for axis in range(2):
            action = torch.zeros(2, 2)
            action[arm, axis] = 3.0
            start["action"] = action
            moved = env.step(start.clone())["next", "tissue_px"]
            columns.append(((moved - start["tissue_px"]) / 3.0).reshape(-1))
            env.reset()
    torch.testing.assert_close(jac, torch.stack(columns, dim=1), atol=1e-5, rtol=0)
    # float32, like every action a planner sends: the model's prediction is one matmul.
    assert (jac @ torch.ones(4, dtype=torch.float32)).dtype == torch.float32


def test_a_configuration_with_wrong_counts_says_which_fields_disagree() -> None:
    """A toy with three tissue points but four rest positions, or a coupling that is not
    ``[P][A]``, is refused when it is made, naming the fields to fix."""
    with pytest.raises(ValueError, match=r"^KinematicConfig: home_px and tissue_rest_px must"):
        KinematicConfig(num_points=3)
    with pytest.raises(ValueError, match=r"^KinematicConfig.coupling must be \[P\]\[A\], got"):
        KinematicConfig(coupling=((0.5, 0.5, 0.0),) * 4)


def test_frames_are_drawn_at_the_configured_camera_size() -> None:
    """``from_pixels`` draws frames of the spec's ``image_width`` x ``image_height``: a toy set
    up with a small camera (to keep vision tests fast) must not hand back full-size frames
    that contradict its own observation spec."""
    env = KinematicEnv(KinematicConfig(image_width=320, image_height=240), from_pixels=True, seed=0)
    frame = env.reset()["pixels"]
    assert frame.shape == (240, 320, 3) and frame.dtype == torch.uint8
    check_env_specs(env)
    # The markers are drawn where the state says (the green tissue discs inside the frame).
    green = (frame[..., 1] > 150) & (frame[..., 0] < 100) & (frame[..., 2] < 100)
    assert green.any()


def test_targets_are_tissue_shapes_the_wrists_can_reach() -> None:
    """A sampled target is the tissue at some wrist placement inside the workspace squares:
    solving the toy's linear response for that placement gives wrists within 45 px of home."""
    env = KinematicEnv(seed=0)
    cfg = env.config
    coupling = np.asarray(cfg.coupling)
    rest = np.asarray(cfg.tissue_rest_px)
    home = np.asarray(cfg.home_px)
    for seed in range(5):
        target = env.sample_target(seed).double().numpy()
        moves, *_ = np.linalg.lstsq(coupling, target - rest, rcond=None)
        np.testing.assert_allclose(rest + coupling @ moves, target, atol=1e-4)
        assert np.abs(moves).max() <= cfg.workspace_half_px + 1e-4
        assert np.abs(moves).max() > 1.0  # not the rest shape
    ws = env.workspace_px.double().numpy()
    np.testing.assert_allclose(ws[:, 0], home - 45.0)
    np.testing.assert_allclose(ws[:, 1], home + 45.0)
