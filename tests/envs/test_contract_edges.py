"""The task contract's own promises, checked on small backends built from the kinematic toy.

:class:`tissuerl.envs.TaskEnv` owns the specs, the reward, the episode flags, target sampling and
the partial reset for every backend; a backend supplies five hooks. The backends here change one
hook each (a camera-less one, a servo that lags, one with a target floor, one that tracks its own
markers) so that each promise is checked where it matters, in milliseconds and without MuJoCo.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from tissuerl.envs import KinematicConfig, KinematicEnv, TaskEnv
from tissuerl.vision import TrackerConfig
from tissuerl.vision.synthetic import render_scene


class NoCamera(KinematicEnv):
    """A backend that cannot draw frames (a state-only simulator)."""

    renders = False


class Lagging(KinematicEnv):
    """A servo that covers 80 % of each commanded move; the rest is its residual."""

    def _move_wrists(self, desired_px: np.ndarray) -> np.ndarray:
        self._wrists = self._wrists + 0.8 * (np.asarray(desired_px) - self._wrists)
        return np.linalg.norm(desired_px - self._wrists, axis=-1)


class Floored(KinematicEnv):
    """A backend whose targets are not all reachable: it reports a floor of 7 px²."""

    def __init__(self, *args, **kwargs) -> None:
        self.asked: list[tuple[np.ndarray, int]] = []
        super().__init__(*args, **kwargs)

    def _target_floor(self, target_px: np.ndarray, index: int) -> float:
        self.asked.append((np.array(target_px), index))
        return 7.0


class Asking(KinematicEnv):
    """Records which tissue of the batch each settled-tissue query is about."""

    def __init__(self, *args, **kwargs) -> None:
        self.asked: list[int] = []
        super().__init__(*args, **kwargs)

    def _settled_tissue(self, wrist_px: np.ndarray, index: int) -> np.ndarray:
        self.asked.append(index)
        return super()._settled_tissue(wrist_px, index)


class Inset(KinematicEnv):
    """Targets are drawn with the wrists at most 5 px from home (40 px inside the squares)."""

    target_margin_px = 40.0


class SelfTracking(KinematicEnv):
    """A backend whose positions are already a tracker's (as a robot's camera node)."""

    tracks_itself = True

    def _read(self) -> dict[str, np.ndarray]:
        out = super()._read()
        n = self.batch_size.numel()
        out["tissue_px"] = out["tissue_px"] + 0.25  # the tracker's estimate, not the truth
        for c in self.tracker_config.classes:
            key = "tissue_px" if c.name == "tissue" else "robot_px"
            out[f"{c.name}_px"] = out[key].astype(np.float32)
            out[f"{c.name}_found"] = np.ones((n, c.num_points), bool)
        out["tracking_ok"] = np.ones((n, 1), bool)
        return out


class Jittered(KinematicEnv):
    """Each episode starts with the wrists up to 3 px from home, drawn from the episode's
    random state."""

    def _start_episode(self, index: int, rng: np.random.Generator) -> None:
        self._wrists[index] = self._home + rng.uniform(-3.0, 3.0, size=self._home.shape)


class NoTargets(KinematicEnv):
    """A backend that cannot tell where the tissue settles (a robot without a simulator)."""

    _settled_tissue = TaskEnv._settled_tissue


class Hiding(KinematicEnv):
    """Tissue 1's camera stops seeing tissue point 0 after the first frame (a shaft over it)."""

    def _read(self) -> dict[str, np.ndarray]:
        out = super()._read()
        if self.from_pixels and self._steps[1] > 0:
            tissue = out["tissue_px"][1].copy()
            tissue[0] = np.nan
            out["pixels"][1] = render_scene(tissue, self._wrists[1])
        return out


def _push(td: TensorDict, move: tuple[float, float]) -> TensorDict:
    td["action"] = torch.zeros(*td.batch_size, 2, 2)
    td["action"][..., 0, :] = torch.tensor(move)
    return td


def test_an_env_is_refused_for_what_its_backend_cannot_do() -> None:
    """Each refusal names the backend and the option to change; a state-only backend still
    works with the defaults, and the defaults draw no frames (rendering every step of a
    state-only run costs time and memory for nothing)."""
    with pytest.raises(ValueError, match=r"^KinematicEnv supports batch_size \(\) or \[B\], got"):
        KinematicEnv(batch_size=[2, 2])
    with pytest.raises(ValueError, match=r"^obs_source must be one of \('state', 'vision'\), got"):
        KinematicEnv(obs_source="camera")
    with pytest.raises(ValueError, match=r"^NoCamera draws no camera frames: use obs_source="):
        NoCamera(obs_source="vision")
    with pytest.raises(ValueError, match=r"^NoCamera draws no camera frames: from_pixels is not"):
        NoCamera(from_pixels=True)
    assert "pixels" not in NoCamera(seed=0).reset().keys()  # noqa: SIM118 - a TensorDict
    assert "pixels" not in KinematicEnv(seed=0).observation_spec
    drawn = KinematicEnv(from_pixels=True, seed=0).reset()
    assert drawn["pixels"].shape == (482, 644, 3)


def test_outputs_are_on_the_requested_device() -> None:
    """The env and every tensordict it returns carry the device it was made with."""
    env = KinematicEnv(seed=0, device="cpu")
    assert env.device == torch.device("cpu")
    td = env.reset()
    assert td.device == torch.device("cpu")
    assert env.rand_step(td)["next"].device == torch.device("cpu")


def test_vision_uses_the_given_tracker_and_the_envs_own_counts_and_labels() -> None:
    """``obs_source="vision"`` tracks the env's own number of markers, labelled from the
    state's first frame (so a marker keeps its index even when the layout is not in raster
    order), and a ``tracker_config`` given by the user is the one used."""
    cfg = KinematicConfig(
        num_points=3,
        tissue_rest_px=((372.0, 262.0), (272.0, 210.0), (372.0, 210.0)),  # not raster order
        coupling=((0.2, 0.45), (0.6, 0.1), (0.1, 0.6)),
    )
    seen, truth = KinematicEnv(cfg, obs_source="vision", seed=0), KinematicEnv(cfg, seed=0)
    a, b = seen.reset(), truth.reset()
    a, b = seen.step(_push(a, (6.0, -4.0)))["next"], truth.step(_push(b, (6.0, -4.0)))["next"]
    assert a["tissue_px"].shape == (3, 2) and a["tissue_found"].all()
    torch.testing.assert_close(a["tissue_px"], b["tissue_px"], atol=0.5, rtol=0)
    given = TrackerConfig.for_counts(4, 2)
    assert KinematicEnv(obs_source="vision", tracker_config=given).tracker_config is given


def test_sample_target_follows_its_seed_its_draw_and_its_margin() -> None:
    """A seed (or a generator) gives the same target every time, the env's own generator
    follows the env's seed, ``"per_point"`` draws one placement per point, and
    ``target_margin_px`` keeps the placements that far inside the squares."""
    env = KinematicEnv(seed=0)
    first = env.sample_target(5)
    assert first.dtype == torch.float32 and first.shape == (4, 2)
    assert torch.equal(first, env.sample_target(5))
    assert torch.equal(first, env.sample_target(np.random.default_rng(5)))
    assert not torch.equal(first, env.sample_target(6))
    own = [KinematicEnv(seed=s).sample_target() for s in (3, 3, 4)]
    assert torch.equal(own[0], own[1]) and not torch.equal(own[0], own[2])
    with pytest.raises(ValueError, match=r"^draw must be 'settled' or 'per_point', got 'uniform'"):
        env.sample_target(5, draw="uniform")

    cfg = env.config
    coupling, rest = np.asarray(cfg.coupling), np.asarray(cfg.tissue_rest_px)
    home, h = np.asarray(cfg.home_px), cfg.workspace_half_px
    per_point = env.sample_target(5, draw="per_point")
    assert per_point.dtype == torch.float32
    rng, expect = np.random.default_rng(5), np.empty((4, 2))
    for p in range(4):  # each point from a wrist placement of its own
        wrist = rng.uniform(home - h, home + h)
        expect[p] = rest[p] + coupling[p] @ (wrist - home)
    np.testing.assert_allclose(per_point.numpy(), expect, atol=1e-4)

    inset = Inset(seed=0)
    for seed in range(4):
        settled = inset.sample_target(seed).double().numpy()
        moves, *_ = np.linalg.lstsq(coupling, settled - rest, rcond=None)
        assert np.abs(moves).max() <= 5.0 + 1e-4
        spread = np.abs(inset.sample_target(seed, draw="per_point").double().numpy() - rest)
        assert (spread <= 5.0 * coupling.sum(1, keepdims=True) + 1e-4).all()


def test_targets_are_asked_of_the_tissue_they_are_for() -> None:
    """In a batch, a target for tissue ``i`` comes from tissue ``i``'s own response (each may
    have its own grasp points), both when sampled and when drawn at reset."""
    env = Asking(batch_size=[3], seed=0)
    env.asked.clear()
    env.sample_target(1, index=2, draw="per_point")
    assert env.asked == [2, 2, 2, 2]
    env.asked.clear()
    env.reset()
    assert env.asked == [0, 1, 2]


def test_specs_bound_actions_both_ways_and_declare_every_flag() -> None:
    """The action spec is the symmetric bound (a random-action collector must push both ways),
    and the done spec has the three flags every step returns; a batched vision env passes
    torchrl's spec check with its frames and tracking keys batched."""
    env = KinematicEnv(seed=0)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    assert torch.equal(low, torch.full((2, 2), -10.0)) and torch.equal(high, -low)
    assert set(env.full_done_spec.keys()) == {"done", "terminated", "truncated"}
    batched = KinematicEnv(batch_size=[2], obs_source="vision", seed=0)
    check_env_specs(batched)
    assert batched.reset()["pixels"].shape == (2, 482, 644, 3)


def test_episode_starts_draw_from_the_envs_seeded_generator() -> None:
    """A backend's randomised start gets the env's generator: the same seed starts the same
    way, another seed differently."""
    starts = [Jittered(seed=s).reset()["robot_px"] for s in (1, 1, 2)]
    assert torch.equal(starts[0], starts[1]) and not torch.equal(starts[0], starts[2])


def test_a_backend_that_cannot_settle_says_so_when_asked_for_a_target() -> None:
    """Without ``_settled_tissue`` there are no reachable targets to sample: the error names
    the backend (the user must then give ``target_px`` at reset)."""
    env = NoTargets(seed=0)
    with pytest.raises(NotImplementedError, match=r"^NoTargets cannot sample reachable targets$"):
        env.sample_target(0)


def test_set_seed_restarts_the_envs_draws() -> None:
    """``set_seed`` reseeds the episode draws: the same seed gives the same targets again."""
    env = KinematicEnv(seed=0)
    env.set_seed(3)
    first = env.reset()["target_px"]
    env.set_seed(3)
    assert torch.equal(env.reset()["target_px"], first)
    env.set_seed(4)
    assert not torch.equal(env.reset()["target_px"], first)


def test_partial_reset_starts_only_the_masked_tissues() -> None:
    """A ``_reset`` mask ``[B, 1]`` (torchrl's shape) restarts the masked tissues only: their
    wrists go home and their servo residual is cleared, while the other tissues keep their
    wrists and targets (seen at the next step; a partial reset pads their entries). The
    residuals are per arm: a reset of tissue 1 must clear tissue 1's row, not an element of
    tissue 0's."""
    env = Lagging(batch_size=[3], seed=0)
    td = env.reset()
    targets = td["target_px"].clone()
    for _ in range(2):
        td = env.step(_push(td, (8.0, 5.0)))["next"]
    before = td.clone()
    assert (before["servo_residual_px"][:, 0] > 1.0).all()
    mask = torch.tensor([[False], [True], [False]])
    out = env.reset(TensorDict({"_reset": mask}, batch_size=[3]))
    home = torch.tensor(env.config.home_px, dtype=torch.float32)
    torch.testing.assert_close(out["robot_px"][1], home)
    assert torch.equal(out["servo_residual_px"][1], torch.zeros(2))
    assert not torch.equal(out["target_px"][1], targets[1])  # a new episode, a new target
    after = env.step(_push(out.clone(), (0.0, 0.0)))["next"]  # hold still
    for i in (0, 2):
        assert torch.equal(after["robot_px"][i], before["robot_px"][i])
        assert torch.equal(after["target_px"][i], targets[i])
    torch.testing.assert_close(after["robot_px"][1], home)


def test_a_new_episode_reports_no_clipping_and_no_residual() -> None:
    """The first observation of an episode is not clipped and has no servo residual, whatever
    the last step of the previous episode did."""
    env = Lagging(seed=0)
    td = env.reset()
    for _ in range(6):  # 8 px a step; the sixth move is cut at the 45 px border
        td = env.step(_push(td, (10.0, 0.0)))["next"]
    assert td["clipped"][0] and td["servo_residual_px"][0] > 0.5
    fresh = env.reset()
    assert not fresh["clipped"].any()
    assert torch.equal(fresh["servo_residual_px"], torch.zeros(2))


def test_success_threshold_is_the_spec_plus_each_targets_floor() -> None:
    """A reachable task succeeds below ``success_px2`` exactly; a backend that reports a floor
    for a target is asked about that target and that tissue, and its episodes succeed below
    floor + ``success_px2``."""
    plain = KinematicEnv(seed=0)
    plain.reset()
    assert float(plain.episode_success_px2) == plain.task_spec.success_px2
    assert float(plain.target_floor_px2) == 0.0
    env = Floored(batch_size=[2], seed=0)
    td = env.reset()
    assert [i for _, i in env.asked] == [0, 1]
    for (target, _), given in zip(env.asked, td["target_px"], strict=True):
        np.testing.assert_allclose(target, given.numpy(), atol=1e-5)
    torch.testing.assert_close(env.episode_success_px2, torch.full((2,), 50.0 + 7.0))
    torch.testing.assert_close(env.target_floor_px2, torch.full((2,), 7.0))


def test_a_non_finite_action_is_refused_naming_the_backend() -> None:
    env = KinematicEnv(seed=0)
    td = env.reset()
    td["action"] = torch.tensor([[float("inf"), 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match=r"^KinematicEnv received a non-finite action"):
        env.step(td)


def test_a_self_tracking_backends_tracking_keys_are_passed_on_batched() -> None:
    """A backend that tracks its own markers (a robot) hands the contract its tracking keys;
    they reach the observation with the batch shape and the values the backend gave."""
    env = SelfTracking(batch_size=[2], obs_source="vision", seed=0)
    check_env_specs(env)
    td = env.reset()
    assert td["tissue_found"].shape == (2, 4) and td["tracking_ok"].shape == (2, 1)
    torch.testing.assert_close(td["robot_px"], td["robot_px"])
    rest = torch.tensor(env.config.tissue_rest_px, dtype=torch.float32) + 0.25
    torch.testing.assert_close(td["tissue_px"], rest.expand(2, 4, 2))


def test_a_partial_reset_with_vision_leaves_the_other_trackers_alone() -> None:
    """In a batched vision env, a partial reset re-labels the reset tissue's tracker only: the
    other tissue's tracker goes on as if nothing happened, bit for bit like a twin env that
    was never reset (a tracker restarted mid-episode loses its motion estimate)."""
    env, twin = (KinematicEnv(batch_size=[2], obs_source="vision", seed=0) for _ in range(2))
    td, ref = env.reset(), twin.reset()
    for k in range(4):
        td = env.step(_push(td, (9.0, 6.0 - 3 * k)))["next"]
        ref = twin.step(_push(ref, (9.0, 6.0 - 3 * k)))["next"]
    out = env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]))
    for k in range(2):
        out = env.step(_push(out.clone(), (-9.0, 4.0)))["next"]
        ref = twin.step(_push(ref, (-9.0, 4.0)))["next"]
        assert torch.equal(out["tissue_px"][1], ref["tissue_px"][1]), k
        assert torch.equal(out["robot_px"][1], ref["robot_px"][1]), k


def test_a_lost_marker_stays_lost_through_another_tissues_reset() -> None:
    """A partial reset re-labels the reset tissue's tracker, and only that one: the reset
    tissue is tracked at its new start at once, and a tissue whose tracker has lost a marker
    still reports ``tracking_ok`` False afterwards (a tracker re-labelled from the
    simulator's state would hide that the camera lost it)."""
    env = Hiding(batch_size=[2], obs_source="vision", seed=0)
    td = env.reset()
    for _ in range(6):  # lost after TrackerConfig.max_misses frames unseen
        td = env.step(_push(td, (7.0, 0.0)))["next"]
    assert td["tracking_ok"].squeeze(-1).tolist() == [True, False]
    out = env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]))
    rest = torch.tensor(env.config.tissue_rest_px, dtype=torch.float32)
    torch.testing.assert_close(out["tissue_px"][0], rest, atol=0.5, rtol=0)
    out = env.step(_push(out.clone(), (0.0, 0.0)))["next"]
    assert out["tracking_ok"].squeeze(-1).tolist() == [True, False]
