"""Batched ``TissueEnv``: a reset with a ``_reset`` mask resets only the masked tissues.

Only TorchRL's public API is used (``reset``, ``step``, ``set_seed``), so the tests hold
whatever the env keeps internally. The reset is given ``_reset`` alone (as TorchRL's own
``maybe_reset`` passes only the reset keys; a ``target_px`` in it would set the new targets).
TorchRL fills the entries of the tissues that are not reset from the reset's input, so its
output cannot show whether the env left them alone: the steps after it do, since every step
reports the env's real state.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

pytest.importorskip("mujoco")

from tissuerl.envs import TissueConfig, TissueEnv  # noqa: E402

MAX_STEPS = 5
OBS = ("tissue_px", "robot_px", "target_px", "error_px2")
DONE = ("done", "terminated", "truncated")


def _env(seed: int) -> TissueEnv:
    return TissueEnv(TissueConfig(max_steps=MAX_STEPS), batch_size=[3], seed=seed)


def _actions(n: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    return (torch.rand(n, 3, 2, 2, generator=g) * 2 - 1) * 6.0


def _step(env: TissueEnv, obs: TensorDict, action: torch.Tensor) -> TensorDict:
    out = env.step(obs.exclude(*DONE).set("action", action))
    return out["next"].exclude("reward")


def _reset(env: TissueEnv, mask: list[bool]) -> TensorDict:
    """``env.reset`` with a ``_reset`` mask; entries of unmasked tissues are TorchRL's padding."""
    return env.reset(TensorDict({"_reset": torch.tensor(mask).reshape(3, 1)}, batch_size=[3]))


def test_partial_reset_keeps_the_other_tissues_state_step_count_and_target():
    """Reset tissue 1 mid-episode: tissues 0 and 2 go on as if nothing happened.

    A reset that ignored the mask would restart every tissue: a batched collector resetting
    the one episode that ended would throw away the others' progress (state, target and
    time limit), so no episode ever ran its full length.
    """
    env, twin = _env(0), _env(0)  # the twin is never partially reset
    actions = _actions(MAX_STEPS + 3)
    obs, ref = env.reset(), twin.reset()
    for k in range(3):
        obs, ref = _step(env, obs, actions[k]), _step(twin, ref, actions[k])
    before = obs.clone()
    obs = _reset(env, [False, True, False])
    # tissue 1 starts over, at rest (no randomisation: where any fresh tissue starts) ...
    fresh = _env(1).reset()
    torch.testing.assert_close(obs["tissue_px"][1], fresh["tissue_px"][0], atol=1e-3, rtol=0)
    assert not torch.allclose(obs["tissue_px"][1], before["tissue_px"][1], atol=1e-2)
    assert not torch.allclose(obs["target_px"][1], before["target_px"][1], atol=1.0)  # new
    assert not obs["done"].any()
    new_target = obs["target_px"][1].clone()
    # ... and the others go on: bit for bit like the twin, same targets, and they hit the
    # time limit at step 5 of their episode while tissue 1 is at step 2 of its new one.
    kept = [0, 2]
    for k in range(3, MAX_STEPS):
        obs, ref = _step(env, obs, actions[k]), _step(twin, ref, actions[k])
        for key in OBS:
            assert torch.equal(obs[key][kept], ref[key][kept]), (key, k)
    assert obs["truncated"].squeeze(-1).tolist() == [True, False, True]
    assert ref["truncated"].all()
    target_1 = obs["target_px"][1].clone()
    assert torch.equal(target_1, new_target)  # the env works toward the target it reported
    # Tissue 1 truncates three steps later, at its own fifth step, keeping its new target.
    obs = _reset(env, [True, False, True])
    for k in range(MAX_STEPS, MAX_STEPS + 3):
        obs = _step(env, obs, actions[k])
        assert bool(obs["truncated"][1]) == (k == MAX_STEPS + 2), k
        assert torch.equal(obs["target_px"][1], target_1)
        assert not obs["truncated"][kept].any()


def test_all_false_mask_changes_nothing_and_all_true_is_a_full_reset():
    """An all-false mask leaves every tissue mid-episode; an all-true one is a plain reset."""
    env, twin = _env(3), _env(3)
    actions = _actions(4)
    obs, ref = env.reset(), twin.reset()
    for k in range(2):
        obs, ref = _step(env, obs, actions[k]), _step(twin, ref, actions[k])
    _reset(env, [False, False, False])
    obs, ref = _step(env, obs, actions[2]), _step(twin, ref, actions[2])
    for key in OBS:
        assert torch.equal(obs[key], ref[key]), key
    env.set_seed(7)
    everything = _reset(env, [True, True, True])
    twin.set_seed(7)
    full = twin.reset()
    for key in OBS:
        assert torch.equal(everything[key], full[key]), key
    nxt, ref = _step(env, everything, actions[3]), _step(twin, full, actions[3])
    for key in OBS:
        assert torch.equal(nxt[key], ref[key]), key
