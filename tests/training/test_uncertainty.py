"""The uncertainty-aware MPC's learning check: trajectory sampling over an ensemble's members
is not worse than planning over the ensemble's mean, on the paper's task.

One ensemble of five (LfD from the three scripted demonstrations, the paper's 3,000
pretraining steps) controls the paper's tissue on the learning checks' ten targets (seeds
100-109, as ``test_learning.py``) with each planner, learning online from each action
(Algorithm 2). Figures on held-out targets: ``docs/results.md``.
"""

from __future__ import annotations

import pytest
import torch

from tissuerl.data import make_buffer
from tissuerl.envs import TissueEnv
from tissuerl.training import LfDConfig
from tissuerl.training.experiments import evaluate_lfd, pretrained_lfd, reachable_targets

pytestmark = pytest.mark.slow

TARGET_SEEDS = range(100, 110)
MAX_ACTIONS = 150
CONFIG = LfDConfig(members=5, seed=0)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    torch.set_num_threads(1)


@pytest.fixture(scope="module")
def outcomes(scripted_demos) -> dict[str, tuple[int, float]]:
    """``{planner: (successes of 10, mean actions with failures as 150)}``."""
    from tissuerl.demos import load_demonstrations

    buffer = make_buffer(10_000, seed=0)
    load_demonstrations(scripted_demos, buffer=buffer, progress=False, verbose=False)
    env = TissueEnv(seed=0)
    targets = reachable_targets(env, TARGET_SEEDS)
    learner = pretrained_lfd(buffer[: len(buffer)], env.num_points, env.num_arms, CONFIG)
    out = {}
    for name, kw in {
        "mean": {"planner": "random"},
        "members": {"planner": "pets"},
        "members, risk 1": {"planner": "pets", "risk": 1.0},
    }.items():
        results = evaluate_lfd(env, learner, targets, CONFIG, max_actions=MAX_ACTIONS, **kw)
        actions = torch.stack([r.success_action.reshape(()) for r in results])
        solved = actions >= 0
        mean = float(torch.where(solved, actions, MAX_ACTIONS).float().mean())
        out[name] = (int(solved.sum()), mean)
    env.close()
    print(out)
    return out


@pytest.mark.parametrize("planner", ["members", "members, risk 1"])
def test_sampling_over_members_is_not_worse_than_the_mean(outcomes, planner):
    """As many targets reached as with the ensemble's mean, and no more than 10 % more
    actions on average (failures counted as 150)."""
    successes, actions = outcomes[planner]
    mean_successes, mean_actions = outcomes["mean"]
    assert mean_successes >= 8, outcomes  # the baseline itself works
    assert successes >= mean_successes, outcomes
    assert actions <= 1.1 * mean_actions, outcomes
