"""TissueEnv: the shared env battery, physics plausibility and the task's difficulty."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from tissuerl.envs import SceneConfig, TissueConfig, TissueEnv, TissueSimulationError


@pytest.fixture(scope="module")
def env() -> TissueEnv:
    return TissueEnv(seed=0)


def _actions(n: int, seed: int, shape=(2, 2), bound: float = 10.0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, *shape, generator=g) * 2 - 1) * bound


def _rollout(env: TissueEnv, actions: torch.Tensor) -> list[np.ndarray]:
    td = env.reset()
    out = [td["tissue_px"].numpy().copy()]
    for a in actions:
        td["action"] = a
        td = env.step(td)["next"]
        out.append(td["tissue_px"].numpy().copy())
    return out


@pytest.mark.parametrize(
    "kwargs", [{}, {"from_pixels": True}, {"batch_size": [3]}], ids=["state", "pixels", "batch"]
)
def test_check_env_specs(kwargs):
    env = TissueEnv(seed=0, **kwargs)
    check_env_specs(env, seed=0)
    env.close()


def test_same_seed_same_rollout():
    actions = _actions(8, seed=3)
    a = _rollout(TissueEnv(seed=7), actions)
    b = _rollout(TissueEnv(seed=7), actions)
    np.testing.assert_allclose(np.stack(a), np.stack(b), atol=1e-5, rtol=0)
    env7, env8 = TissueEnv(seed=7), TissueEnv(seed=8)
    assert not np.allclose(env7.reset()["target_px"], env8.reset()["target_px"])


def test_observations_change_and_start_is_randomised(env):
    targets = [env.reset()["target_px"].numpy() for _ in range(3)]
    assert not np.allclose(targets[0], targets[1])
    assert not np.allclose(targets[1], targets[2])
    td = env.rollout(4, auto_reset=True)
    assert not torch.allclose(td["next", "tissue_px"][0], td["next", "tissue_px"][-1])


def test_batched_env_matches_single_envs():
    """B tissues on native threads step exactly like B separate tissues."""
    actions = _actions(4, seed=5, shape=(3, 2, 2))
    batch = TissueEnv(seed=0, batch_size=[3])
    td = batch.reset(batch.reset().select("target_px"))
    singles = [TissueEnv(seed=0) for _ in range(3)]
    single_tds = [s.reset() for s in singles]
    for a in actions:
        td["action"] = a
        td = batch.step(td)["next"]
        for i, s in enumerate(singles):
            single_tds[i]["action"] = a[i]
            single_tds[i] = s.step(single_tds[i])["next"]
    for i in range(3):
        np.testing.assert_allclose(
            td["tissue_px"][i].numpy(), single_tds[i]["tissue_px"].numpy(), atol=1e-6
        )


def test_boundary_is_fixed_and_near_points_move_more(env):
    env.reset()
    task = env.tasks[0]
    sim = task.sim
    rest_nodes = sim.node_xy()
    rest = sim.tissue_px()
    # Gripper 0 moves left by 40 px; gripper 1 stays.
    task.settle_at(task.rest_wrist_px + np.array([[-40.0, 0.0], [0.0, 0.0]]))
    moved = np.linalg.norm(sim.tissue_px() - rest, axis=1)
    boundary = sim.boundary_mask()
    np.testing.assert_allclose(sim.node_xy()[boundary], rest_nodes[boundary], atol=1e-12)
    assert np.abs(sim.node_xy()[~boundary] - rest_nodes[~boundary]).max() > 1e-3
    grip = task.rest_wrist_px[0]
    dist = np.linalg.norm(rest - grip, axis=1)
    nearest, farthest = np.argmin(dist), np.argmax(dist)
    assert moved[nearest] > 1.5 * moved[farthest], (moved, dist)


def test_folded_element_raises_clear_error():
    # A grip far stiffer than the tissue crushes the tissue between the two grippers.
    scene = SceneConfig(
        nodes=(13, 13),
        grasp_uv=((4 / 12, 7 / 12), (8 / 12, 7 / 12)),
        tissue_uv=((3 / 12, 4 / 12), (9 / 12, 4 / 12), (6 / 12, 5 / 12), (6 / 12, 10 / 12)),
        stiffness=10.0,
        grip_stiffness=400.0,
    )
    env = TissueEnv(TissueConfig(scene=scene, workspace_half_px=60), seed=0)
    with pytest.raises(TissueSimulationError, match="settling a target: .*folded over"):
        env.reset()  # a sampled target's placement folds it too: no target from a folded sheet
    td = env.reset(TensorDict({"target_px": torch.zeros(4, 2)}, []))
    with pytest.raises(TissueSimulationError, match="folded over"):
        for _ in range(20):
            td["action"] = torch.tensor([[10.0, 0.0], [-10.0, 0.0]])
            td = env.step(td)["next"]


def _colour_centroids(image: np.ndarray, hue: int) -> np.ndarray:
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, (hue - 10, 100, 100), (hue + 10, 255, 255))
    n, labels = cv2.connectedComponents(mask)
    out = []
    for k in range(1, n):
        # Weight the anti-aliased edge by colour saturation so partial pixels count partially.
        ys, xs = np.nonzero(labels == k)
        w = hsv[ys, xs, 1].astype(np.float64)
        out.append([np.sum(xs * w) / w.sum(), np.sum(ys * w) / w.sum()])
    return np.array(out)


def test_projection_matches_rendered_markers():
    env = TissueEnv(seed=2, from_pixels=True)
    td = env.reset()
    worst = 0.0
    for a in _actions(6, seed=2, bound=10):
        td["action"] = a * 3
        td = env.step(td)["next"]
        image = td["pixels"].numpy()
        for hue, key in ((60, "tissue_px"), (120, "robot_px")):
            found = _colour_centroids(image, hue)
            expected = td[key].numpy()
            assert len(found) == len(expected)
            d = np.linalg.norm(found[:, None] - expected[None], axis=-1).min(axis=0)
            worst = max(worst, d.max())
    assert worst <= 0.25, worst


def test_targets_are_nontrivial_and_tissue_moves_enough(env):
    errors = [env.reset()["error_px2"].item() for _ in range(100)]
    assert np.median(errors) >= 400, np.median(errors)
    task = env.tasks[0]
    best = 0.0
    h = env.config.workspace_half_px
    for corner in itertools.product((-h, h), (-h, h)):
        task.sim.reset()
        task.settle_at(task.rest_wrist_px + np.array([corner, corner]))
        best = max(best, np.linalg.norm(task.sim.tissue_px() - task.rest_tissue_px, axis=1).max())
    assert best >= 25, best


def test_user_targets_and_reward(env):
    target = torch.as_tensor(env.tasks[0].rest_tissue_px, dtype=torch.float32) + 3.0
    td = env.reset(env.reset().empty().set("target_px", target))
    torch.testing.assert_close(td["target_px"], target)
    assert td["error_px2"].item() == pytest.approx(4 * 2 * 9.0, rel=1e-4)
    td["action"] = torch.zeros(2, 2)
    nxt = env.step(td)["next"]
    assert nxt["reward"].item() == pytest.approx(-nxt["error_px2"].item())
    # Already at the targets: terminated.
    td = env.reset(env.reset().empty().set("target_px", td["tissue_px"]))
    td["action"] = torch.zeros(2, 2)
    assert env.step(td)["next", "terminated"].item()


def test_workspace_clipping_is_reported(env):
    td = env.reset()
    ws = env.workspace_px
    clipped_seen = False
    for _ in range(8):
        td["action"] = torch.tensor([[10.0, 0.0], [0.0, 0.0]])
        td = env.step(td)["next"]
        clipped_seen |= bool(td["clipped"][0])
        assert not td["clipped"][1]
        assert (td["robot_px"] >= ws[:, 0] - 1e-3).all() and (
            td["robot_px"] <= ws[:, 1] + 1e-3
        ).all()
    assert clipped_seen
    assert td["robot_px"][0, 0].item() == pytest.approx(ws[0, 1, 0].item(), abs=1e-3)
    assert td["servo_residual_px"].max() < 1e-3
    # An action beyond the bound is clipped to it and reported too.
    td["action"] = torch.tensor([[0.0, -25.0], [0.0, 0.0]])
    before = td["robot_px"].clone()
    td = env.step(td)["next"]
    assert td["clipped"][0]
    assert (before - td["robot_px"])[0, 1].item() == pytest.approx(10.0, abs=1e-3)


def test_randomisation_is_seeded_and_changes_the_tissue():
    cfg = TissueConfig(stiffness_range=(5.0, 20.0), damping_range=(0.05, 0.2), grasp_jitter_nodes=1)

    def episode_params(seed):
        env = TissueEnv(cfg, seed=seed)
        out = []
        for _ in range(3):
            env.reset()
            sim = env.tasks[0].sim
            out.append(
                (sim.model.tendon_stiffness[0], sim.model.dof_damping[0], sim.wrist_px().sum())
            )
        return np.array(out)

    a, b = episode_params(4), episode_params(4)
    np.testing.assert_array_equal(a, b)
    assert len(np.unique(a[:, 0])) == 3 and len(np.unique(a[:, 1])) == 3
    assert ((a[:, 0] >= 5) & (a[:, 0] <= 20)).all()


def test_bad_configuration_and_actions_fail_clearly(env):
    with pytest.raises(ValueError, match="max_step_px"):
        TissueConfig(max_step_px=0)
    with pytest.raises(ValueError, match="inside the sheet"):
        SceneConfig(tissue_uv=((0.0, 0.5),))
    with pytest.raises(ValueError, match="batch_size"):
        TissueEnv(batch_size=[2, 2])
    td = env.reset()
    td["action"] = torch.tensor([[float("nan"), 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match="non-finite"):
        env.step(td)


def test_vision_observation_source_tracks_the_rendered_markers():
    env = TissueEnv(seed=5, obs_source="vision")
    check_env_specs(env, seed=5)
    td = env.reset()
    assert env.from_pixels and "pixels" in td
    worst = 0.0
    for a in _actions(5, seed=5):
        td["action"] = a
        td = env.step(td)["next"]
        assert td["tracking_ok"].item() and td["tissue_found"].all() and td["robot_found"].all()
        exact = env.tasks[0].sim
        worst = max(worst, np.abs(td["tissue_px"].numpy() - exact.tissue_px()).max())
        worst = max(worst, np.abs(td["robot_px"].numpy() - exact.wrist_px()).max())
    assert worst < 0.5, worst
    with pytest.raises(ValueError, match="obs_source"):
        TissueEnv(obs_source="camera")


@pytest.mark.parametrize("batch", [(), (2,)], ids=["serial", "threads"])
def test_diverged_physics_raises_even_after_mujocos_silent_reset(batch):
    """An unstable scene makes MuJoCo reset the state to its rest pose (finite positions, no
    folded element) and carry on: the env must still raise, naming the divergence."""
    cfg = TissueConfig(scene=SceneConfig(stiffness=400.0))  # explicit springs, 5 ms: unstable
    env = TissueEnv(cfg, seed=0, batch_size=batch)
    td = env.reset(TensorDict({"target_px": torch.zeros(*batch, 4, 2)}, batch))
    with pytest.raises(TissueSimulationError, match="diverged"):
        for _ in range(5):
            td["action"] = torch.full((*batch, 2, 2), 10.0)
            td = env.step(td)["next"]
    env.close()
