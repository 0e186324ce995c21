"""The SAC baseline's pieces: observation, policy as a Planner, training loop, seeding, errors.

The loop runs on the kinematic toy (microseconds per step) with tiny budgets; the one learning
check, on the simulated tissue, is marked slow.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tissuerl.envs import KinematicConfig, KinematicEnv
from tissuerl.training import SACConfig, SACPolicy, control, sac_observation, train_sac

TINY = SACConfig(warmup=16, batch_size=8, hidden=(16, 16), episode_length=10, seed=3)


def toy(batch=(2,), seed=0) -> KinematicEnv:
    return KinematicEnv(KinematicConfig(), batch_size=batch, seed=seed)


def obs(batch=(), tissue=0.0, robot=0.0, target=1.0) -> TensorDict:
    return TensorDict(tissue_px=torch.full((*batch, 4, 2), tissue),
                      robot_px=torch.full((*batch, 2, 2), robot),
                      target_px=torch.full((*batch, 4, 2), target), batch_size=batch)  # fmt: skip


def weights(policy: SACPolicy) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in policy.actor.parameters()])


def test_observation_is_the_scaled_error_and_wrist_offset():
    config = SACConfig(error_scale_px=10.0, wrist_scale_px=50.0)
    tissue = torch.arange(8.0).reshape(4, 2)
    target = torch.full((4, 2), 5.0)
    robot = torch.tensor([[110.0, 200.0], [300.0, 150.0]])
    centre = torch.tensor([[100.0, 200.0], [300.0, 100.0]])
    x = sac_observation(tissue, robot, target, centre, config)
    assert x.shape == (20,) and x.dtype == torch.float32
    assert torch.allclose(x[:8], (torch.arange(8.0) - 5.0) / 10.0)
    assert torch.allclose(x[8:12], torch.tensor([0.2, 0.0, 0.0, 1.0]))
    middle = torch.tensor([200.0, 150.0])  # of the two squares
    assert torch.allclose(x[12:], ((tissue - middle) / 50.0).reshape(-1))
    batched = sac_observation(tissue.expand(3, 4, 2), robot.expand(3, 2, 2),
                              target.expand(3, 4, 2), centre, config)  # fmt: skip
    assert batched.shape == (3, 20) and torch.equal(batched[1], x)


@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
def test_policy_is_a_planner_bounded_deterministic_any_batch(batch):
    torch.manual_seed(0)
    policy = SACPolicy.untrained(4, 2, torch.zeros(2, 2), 10.0)
    with torch.no_grad():  # a large last layer: the squashed mean hits the bound
        policy.actor[0][-1].weight.mul_(1000.0)
    td = obs(batch, target=torch.randn(()).item() * 30)
    a = policy(td.clone())["action"]
    assert a.shape == (*batch, 2, 2) and a.dtype == torch.float32
    assert float(a.abs().max()) <= 10.0 + 1e-5 and float(a.abs().max()) > 9.0
    assert torch.equal(a, policy(td.clone())["action"])  # the mean, not a sample


def test_policy_refuses_what_it_was_not_made_for():
    with pytest.raises(ValueError, match="max_step_px must be positive"):
        SACPolicy.untrained(4, 2, torch.zeros(2, 2), 0.0)
    with pytest.raises(ValueError, match=r"centre_px must be \[A, 2\]"):
        SACPolicy.untrained(4, 2, torch.zeros(4), 10.0)
    policy = SACPolicy.untrained(4, 2, torch.zeros(2, 2), 10.0)
    td = TensorDict(tissue_px=torch.zeros(4, 2), robot_px=torch.zeros(3, 2),
                    target_px=torch.zeros(4, 2))  # fmt: skip
    with pytest.raises(ValueError, match="trained for 2 arms"):
        policy(td)


@pytest.mark.parametrize(
    "kw, match",
    [({"gamma": 1.0}, "gamma"), ({"lr": 0.0}, "lr"), ({"batch_size": 0}, "batch_size"),
     ({"warmup": -1}, "warmup"), ({"hidden": ()}, "hidden"), ({"hidden": (8, 0)}, "widths"),
     ({"reward_scale_px2": -1.0}, "reward_scale_px2")],
)  # fmt: skip
def test_bad_configs_say_what_is_wrong(kw, match):
    with pytest.raises(ValueError, match=match):
        SACConfig(**kw)


def test_training_counts_actions_updates_and_snapshots():
    env = toy((2,))
    seen = []
    run = train_sac(env, TINY, actions=40, snapshots=[20, 2, 20, 40],
                    on_snapshot=lambda k, p: seen.append((k, p)))  # fmt: skip
    assert run.actions == 40
    assert run.updates == 2 * ((40 - 16) // 2 + 1)  # from the warm-up on, 2 per env step
    assert [k for k, _ in seen] == [2, 20, 40]  # each mark once, as soon as it is passed
    assert run.episodes >= 40 // TINY.episode_length and 0 <= run.successes <= run.episodes
    assert all(isinstance(p, SACPolicy) and p is not run.policy for _, p in seen)
    assert not torch.equal(weights(seen[0][1]), weights(run.policy))  # it learnt since
    assert torch.equal(weights(seen[-1][1]), weights(run.policy))  # no update after the last
    assert set(run.loss) == {"loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy"}
    assert all(torch.isfinite(torch.tensor(v)) for v in run.loss.values())


def test_no_update_before_the_warmup_and_whole_env_steps():
    run = train_sac(toy(()), TINY, actions=TINY.warmup - 1)
    assert run.updates == 0 and run.actions == TINY.warmup - 1
    assert train_sac(toy((2,)), TINY, actions=5).actions == 6  # rounded up: 2 tissues a step


def test_same_seed_same_policy_other_seed_other_and_the_global_rng_untouched():
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    a = train_sac(toy(seed=0), TINY, actions=40)
    assert torch.equal(torch.rand(3), expected)  # training forks the global RNG
    b = train_sac(toy(seed=7), TINY, actions=40)  # the env's own seed is the config's
    c = train_sac(toy(), SACConfig(**{**TINY.__dict__, "seed": 4}), actions=40)
    assert torch.equal(weights(a.policy), weights(b.policy)) and a.loss == b.loss
    assert not torch.equal(weights(a.policy), weights(c.policy))


def test_the_policy_runs_in_the_evaluation_loop():
    env = toy(())
    run = train_sac(env, TINY, actions=30)
    env.set_seed(5)
    r = control(env, run.policy, max_actions=4, stop_on_success=False)
    assert r.errors.shape == (5,) and bool(torch.isfinite(r.errors).all())


def test_bad_arguments_are_refused():
    env = toy(())
    with pytest.raises(ValueError, match="actions >= 1"):
        train_sac(env, TINY, actions=0)
    with pytest.raises(ValueError, match=r"snapshots must lie in \[1, 10\]"):
        train_sac(env, TINY, actions=10, snapshots=[11])


@pytest.mark.slow
def test_sac_learns_the_paper_task():
    """The shipped settings on the simulated tissue: after 3,000 actions (1,000 random, then
    one update per action) the policy reaches the threshold on at least 5 of 10 of the tests'
    own episodes (seeds from 300; measured 6 of 10; the untrained policy reaches none, and
    the study in docs/results.md measured 55 % of its held-out episodes at 3,000 actions)."""
    import tissuerl
    from tissuerl.bench.cells import episode_seeds, evaluate_controller

    env = tissuerl.make("paper", batch_size=[5], num_threads=1)
    run = train_sac(env, SACConfig(seed=0), actions=3000)
    env.close()
    out = evaluate_controller("paper", lambda e, i: (run.policy, None),
                              episode_seeds("paper", 300, 10), actions=150)  # fmt: skip
    assert sum(a >= 0 for a in out["success_action"]) >= 5, out["success_action"]
