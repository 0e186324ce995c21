"""The loops on the real simulated tissue, with tiny budgets."""

from __future__ import annotations

import pytest
import torch

from tissuerl.envs import TissueEnv
from tissuerl.planners import JacobianServo
from tissuerl.training import (
    Checkpointer,
    EpsilonGreedy,
    Learner,
    LfDConfig,
    MBRLConfig,
    RunLog,
    control,
    load_mbrl_state,
    run_lfd,
    run_mbrl,
)
from tissuerl.training.builders import make_learner_parts, make_planner

TINY = MBRLConfig(exploration_actions=60, warmup=20, episode_length=30, refit_every=30, seed=3)


def parts(env, config=TINY):
    model, buffers = make_learner_parts(env.num_points, env.num_arms, seed=config.seed)
    learner = Learner(
        model, buffers, warmup=config.warmup, refit_every=config.refit_every, batch_size=50
    )
    explorer = EpsilonGreedy(
        env.num_arms,
        budget=config.exploration_actions,
        step_px=config.explore_step_px,
        seed=config.seed,
    )
    planner = make_planner(
        "random",
        model,
        workspace_px=env.workspace_px,
        num_candidates=200,
        horizon=3,
        step_px=5.0,
        seed=config.seed,
    )
    return learner, explorer, planner


@pytest.fixture(scope="module")
def env():
    torch.set_num_threads(1)
    e = TissueEnv(seed=0)
    yield e
    e.close()


def test_mbrl_collects_one_experience_per_action_trains_and_resets(env, tmp_path):
    learner, explorer, planner = parts(env)
    log = RunLog(tmp_path, "explore", progress=False)
    run_mbrl(env, learner, explorer, planner, TINY, log=log)
    log.close()
    explore = learner.buffers.explore
    assert learner.actions == 60 and len(explore) == 60 and len(learner.buffers.demos) == 0
    assert learner.train_steps == 60 - TINY.warmup + 1
    data = explore[:60]
    # a reset every 30 actions: the tissue starts at rest each episode
    assert torch.allclose(data["tissue_px"][0], data["tissue_px"][30], atol=1e-3)
    assert not torch.allclose(data["tissue_px"][0], data["tissue_px"][29], atol=1e-3)
    # actions are moves of 0 or 5 px (random and planned alike, step 5 while learning)
    assert set(data["action"].abs().unique().tolist()) <= {0.0, 5.0}
    eps = [r["epsilon"] for r in log.rows]
    assert eps[0] == 1.0 and eps == sorted(eps, reverse=True) and len(eps) == 60
    assert 0 < sum(r["explored"] for r in log.rows) < 60


def test_resume_from_checkpoint_matches_an_uninterrupted_run(env, tmp_path):
    full = parts(env)
    run_mbrl(env, *full, TINY, checkpointer=Checkpointer(tmp_path / "a.pt", every=30))
    # "killed" at 45 actions: the last checkpoint is at 30
    killed = parts(env)
    ckpt = Checkpointer(tmp_path / "b.pt", every=30)
    run_mbrl(env, *killed, TINY, checkpointer=ckpt, stop_after=45)
    assert killed[0].actions == 45
    resumed = parts(env)
    actions, state = Checkpointer(tmp_path / "b.pt", every=30).load()
    assert actions == 30
    load_mbrl_state(state, *resumed)
    assert resumed[0].actions == 30 and len(resumed[0].buffers.explore) == 30
    run_mbrl(env, *resumed, TINY)
    a, b = full[0], resumed[0]
    assert (a.actions, a.train_steps) == (b.actions, b.train_steps) == (60, 41)
    # the checkpoint fell on an episode boundary, so the rest of the run is identical too
    assert (a.buffers.explore[:60] == b.buffers.explore[:60]).all()
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k]), k


def _killed_mid_episode(env, tmp_path):
    """A run checkpointed every 15 actions and killed at 20: the checkpoint is at 15, halfway
    through the first 30-action episode. Returns the checkpoint file."""
    killed = parts(env)
    run_mbrl(
        env, *killed, TINY, checkpointer=Checkpointer(tmp_path / "mid.pt", every=15), stop_after=20
    )
    return tmp_path / "mid.pt"


def _resume(env, path):
    resumed = parts(env)
    actions, state = Checkpointer(path, every=15).load()
    assert actions == 15
    load_mbrl_state(state, *resumed)
    run_mbrl(env, *resumed, TINY)
    return resumed[0]


def test_resume_from_a_mid_episode_checkpoint_restarts_that_episode_reproducibly(env, tmp_path):
    """Killed mid-episode, a resumed run restarts the interrupted episode from a reset, and
    two resumes from one checkpoint are identical.

    The checkpoint holds the learner, the explorer and the planner's generator, not the
    simulated tissue (nor, in general, a robot's), so ``run_mbrl`` cannot continue the
    episode where it stopped: it resets the tissue and explores the rest of the episode's
    actions from rest. A resume that silently continued from whatever state the env was left
    in would depend on what happened after the checkpoint (here: five more actions), and two
    resumes would differ.
    """
    path = _killed_mid_episode(env, tmp_path)
    a, b = _resume(env, path), _resume(env, path)
    assert (a.actions, a.train_steps, len(a.buffers.explore)) == (60, 41, 60)
    assert (a.buffers.explore[:60] == b.buffers.explore[:60]).all()
    for k, v in a.model.state_dict().items():
        assert torch.equal(v, b.model.state_dict()[k]), k
    data = a.buffers.explore[:60]
    # experience 15 (the first after the resume) starts from rest, like experiences 0 and 30
    torch.testing.assert_close(data["tissue_px"][15], data["tissue_px"][0], atol=1e-3, rtol=0)
    torch.testing.assert_close(data["tissue_px"][30], data["tissue_px"][0], atol=1e-3, rtol=0)
    assert not torch.allclose(data["tissue_px"][14], data["tissue_px"][0], atol=1e-3)


@pytest.mark.xfail(
    strict=True,
    reason="by design: the checkpoint holds no env state, so run_mbrl restarts the episode "
    "interrupted at a mid-episode checkpoint from a reset (see run_mbrl's 'Resuming')",
)
def test_resume_from_a_mid_episode_checkpoint_matches_an_uninterrupted_run(env, tmp_path):
    """The bitwise guarantee of episode-boundary checkpoints does not extend mid-episode.

    Strict: if checkpoints learn to carry the env's state (tissue, step count, target), this
    starts passing and the mark must go, making the guarantee a tested one.
    """
    full = parts(env)
    run_mbrl(env, *full, TINY)
    resumed = _resume(env, _killed_mid_episode(env, tmp_path))
    assert (full[0].buffers.explore[:60] == resumed.buffers.explore[:60]).all()


def test_control_stops_envs_at_the_threshold_and_learns_only_from_active_ones():
    benv = TissueEnv(batch_size=[2], seed=5)
    model, buffers = make_learner_parts(benv.num_points, benv.num_arms, seed=0)
    learner = Learner(model, buffers, warmup=10_000)  # store only
    start = benv.reset()
    # env 0's target is where its tissue already is: done before the first action
    target = start["target_px"].clone()
    target[0] = start["tissue_px"][0]
    servo = JacobianServo(max_step_px=5.0, workspace_px=benv.workspace_px)
    res = control(benv, servo, max_actions=8, target_px=target, learner=learner)
    benv.close()
    assert int(res.success_action[0]) == 0
    assert res.errors.shape == (9, 2) and float(res.errors[-1, 0]) < 50.0
    assert learner.actions == len(buffers.explore) == 8  # only env 1 acted
    assert bool((res.errors[:, 0] < 1.0).all())  # env 0 held still (zero action)
    assert abs(float(res.errors[-1, 1]) - float(res.errors[0, 1])) > 0.01  # env 1 moved


def test_control_shows_watch_every_observation_the_planner_acted_on_and_the_last():
    env = TissueEnv(seed=3)
    seen = []
    servo = JacobianServo(max_step_px=5.0, workspace_px=env.workspace_px)
    res = control(env, servo, max_actions=4, stop_on_success=False,
                  watch=lambda obs: seen.append(float(obs["error_px2"])))  # fmt: skip
    env.close()
    assert seen == pytest.approx(res.errors.reshape(-1).tolist())  # reset, then each step


def test_lfd_without_demonstrations_says_how_to_load_them(env):
    model, buffers = make_learner_parts(env.num_points, env.num_arms, seed=0)
    planner = make_planner("random", model, workspace_px=env.workspace_px, num_candidates=10)
    with pytest.raises(ValueError, match="load_demonstrations"):
        run_lfd(env, Learner(model, buffers), planner, LfDConfig())


def test_a_pretrained_model_learns_online_from_the_first_action(env):
    # LfD with fewer demonstration transitions than the warm-up: no waiting for 200
    torch.manual_seed(0)  # env.rollout's random actions
    model, buffers = make_learner_parts(env.num_points, env.num_arms, seed=0)
    buffers.extend_demos(env.rollout(30, break_when_any_done=False))
    learner = Learner(model, buffers, warmup=200, batch_size=20)
    learner.pretrain(5)
    servo = JacobianServo(max_step_px=5.0, workspace_px=env.workspace_px)
    control(env, servo, max_actions=3, learner=learner)
    assert learner.actions >= 1 and len(buffers) == 30 + learner.actions
    assert learner.train_steps == 5 + learner.actions  # one update per action, none waited
