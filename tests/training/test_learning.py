"""The learning checks: the paper's findings on the simulated tissue, with fixed seeds.

One exploration run (the paper's 5,000 actions; five tissues side by side) feeds the RL
checks and the step-size check; three scripted demonstrations feed the LfD check. Targets
come from ``TissueEnv``'s own reachable sampling at seeds 100-109, which differ from the
demonstrations' targets (checked). Figures measured are on ``docs/results.md``.
"""

from __future__ import annotations

import json

import pytest
import torch

from tissuerl.data import make_buffer
from tissuerl.envs import TissueEnv
from tissuerl.training import LfDConfig, MBRLConfig
from tissuerl.training.builders import parse_step
from tissuerl.training.experiments import (
    evaluate,
    evaluate_lfd,
    explore_with_snapshots,
    pretrained_lfd,
    reachable_targets,
    step_metrics,
)

pytestmark = pytest.mark.slow

TARGET_SEEDS = range(100, 110)
MAX_ACTIONS = 150


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def targets() -> torch.Tensor:
    env = TissueEnv(seed=0)
    out = reachable_targets(env, TARGET_SEEDS)
    env.close()
    return out


@pytest.fixture(scope="module")
def snapshots() -> dict:
    env = TissueEnv(batch_size=[5], seed=0)
    _, snaps = explore_with_snapshots(env, MBRLConfig(seed=0))
    env.close()
    return snaps


@pytest.fixture(scope="module")
def lfd_actions(scripted_demos, targets) -> torch.Tensor:
    from tissuerl.demos import load_demonstrations

    buffer = make_buffer(10_000, seed=0)
    load_demonstrations(scripted_demos, buffer=buffer, progress=False, verbose=False)
    env = TissueEnv(seed=0)
    config = LfDConfig(seed=0)
    learner = pretrained_lfd(buffer[: len(buffer)], env.num_points, env.num_arms, config)
    results = evaluate_lfd(env, learner, targets, config, max_actions=MAX_ACTIONS)
    env.close()
    return torch.stack([r.success_action.reshape(()) for r in results])


def rl_actions(snapshots, fraction, targets) -> torch.Tensor:
    env = TissueEnv(batch_size=[len(targets)], seed=0)
    res = evaluate(env, snapshots[fraction], targets, max_actions=MAX_ACTIONS)
    env.close()
    return res.success_action


def mean_actions(success_action: torch.Tensor) -> float:
    return float(torch.where(success_action >= 0, success_action, MAX_ACTIONS).float().mean())


def test_targets_differ_from_the_demonstrations(scripted_demos, targets):
    for path in scripted_demos:
        demo = torch.tensor(json.loads(path.with_name(path.name + ".json").read_text())["targets"])
        rms = ((targets - demo).pow(2).sum(-1).mean(-1)).sqrt()
        assert float(rms.min()) > 3.0  # pixels per point


def test_lfd_from_three_demos_reaches_50px2_within_150_actions_on_8_of_10(lfd_actions):
    assert int((lfd_actions >= 0).sum()) >= 8, lfd_actions.tolist()


def test_rl_after_its_budget_reaches_50px2_on_7_of_10(snapshots, targets):
    actions = rl_actions(snapshots, 1.0, targets)
    assert int((actions >= 0).sum()) >= 7, actions.tolist()


def test_early_rl_needs_more_actions_than_lfd(snapshots, targets, lfd_actions):
    """The paper's finding, where it holds on this tissue: at the end of the warm-up (4 % of
    the budget, 200 actions) RL needs more actions than LfD. At the paper's 20 % this
    simulated tissue's RL already matches LfD (12.9 vs 13.6 actions); ``docs/results.md``
    explains why."""
    rl4 = rl_actions(snapshots, 0.04, targets)
    assert mean_actions(rl4) > mean_actions(lfd_actions), (rl4.tolist(), lfd_actions.tolist())


def test_step_size_shape(snapshots):
    env = TissueEnv(batch_size=[5], seed=0)
    goals = reachable_targets(env, range(2000, 2005))
    m = {}
    for label, step in {"5": 5.0, "2": 2.0, "variable": "variable"}.items():
        res = evaluate(
            env, snapshots[1.0], goals, step_px=parse_step(step), max_actions=MAX_ACTIONS,
            stop_on_success=False,
        )  # fmt: skip
        m[label] = step_metrics(res.errors)
    env.close()
    fast, slow, var = m["5"], m["2"], m["variable"]
    # step 5 falls fastest, step 2 is slower
    assert fast["actions_to_150"] < slow["actions_to_150"], m
    # step 5 oscillates at steady state; step 2 settles lower
    assert fast["steady_std_px2"] > slow["steady_std_px2"], m
    assert slow["steady_mean_px2"] < fast["steady_mean_px2"], m
    # the variable step is at least as good as the better of the two at both ends
    assert var["actions_to_150"] <= fast["actions_to_150"] + 0.5, m
    assert var["steady_mean_px2"] <= slow["steady_mean_px2"] * 1.05 + 1.0, m
