"""The sampling planners' shared base: horizon, moving between devices, reseeding, fixed steps."""

from __future__ import annotations

import pytest
import torch

from tissuerl.models import TissueDynamics
from tissuerl.planners import CEM, RandomShooting


def _args(batch: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    tissue = torch.rand(batch, 4, 2, generator=g) * 100 + 150
    robot = torch.rand(batch, 2, 2, generator=g) * 100 + 150
    return tissue, robot, tissue + torch.rand(batch, 4, 2, generator=g) * 20 - 10


def test_one_step_horizon_is_accepted_and_zero_is_refused():
    """``horizon=1`` is a valid (greedy, one-period) MPC; ``horizon=0`` is refused by name."""
    planner = RandomShooting(TissueDynamics(seed=0), num_candidates=20, horizon=1, seed=0)
    planner.plan(*_args(1))
    assert planner.last_plan.shape == (1, 1, 2, 2) and int(planner.last_horizon) == 1
    with pytest.raises(ValueError, match="horizon must be >= 1, got 0"):
        RandomShooting(TissueDynamics(seed=0), horizon=0)


@pytest.mark.parametrize("kind", ["rs", "cem"])
def test_to_the_device_it_is_on_changes_nothing(kind):
    """``planner.to(its own device)`` (or to a dtype) keeps its random stream and warm start.

    Moving a planner where it already is, as generic code does (``policy.to(device)`` before
    every run), must not restart its generator: the same seed would then replay the same
    candidates every episode, and a CEM would forget its warm start.
    """
    model = TissueDynamics(seed=0)
    make = {
        "rs": lambda: RandomShooting(model, num_candidates=30, horizon=3, seed=0),
        "cem": lambda: CEM(model, num_candidates=30, num_elites=5, iterations=2, seed=0),
    }[kind]
    args = _args(2)
    reference = make()
    first = reference.plan(*args).clone()
    expected = reference.plan(*args).clone()  # the second call of an uninterrupted run
    assert not torch.equal(first, expected)

    for move in (
        lambda p: p.to("cpu"),
        lambda p: p.to(torch.device("cpu")),
        lambda p: p.to(device="cpu"),
        lambda p: p.to(torch.float32),
    ):
        planner = make()
        planner.plan(*args)
        assert move(planner) is planner
        torch.testing.assert_close(planner.plan(*args), expected)
        assert planner.device == torch.device("cpu")


@pytest.mark.parametrize("how", ["positional", "keyword"])
def test_to_another_device_is_reported_and_starts_afresh(how):
    """After ``planner.to(device)`` the planner reports that device and plans from its seed.

    ``cpu:0`` compares unequal to ``cpu``, so it stands in for a second device on a machine
    without a GPU (the CUDA tests in ``test_devices.py`` check the placement itself).
    """
    planner = RandomShooting(TissueDynamics(seed=0), num_candidates=30, horizon=3, seed=0)
    args = _args(2)
    first = planner.plan(*args).clone()
    planner.plan(*args)
    target = torch.device("cpu", 0)
    out = planner.to(target) if how == "positional" else planner.to(device=target)
    assert out is planner and planner.device == target
    # the runtime (generator included) is rebuilt for the new device: the seed's plans again
    torch.testing.assert_close(planner.plan(*args), first)


def test_device_given_at_construction_is_kept():
    """``RandomShooting(..., device=d)`` computes on ``d`` and says so (``cpu:0`` stands in)."""
    planner = RandomShooting(TissueDynamics(seed=0), num_candidates=30, device="cpu:0")
    assert planner.device == torch.device("cpu", 0)
    assert planner.plan(*_args(1)).shape == (1, 2, 2)


def test_manual_seed_replays_the_plans_of_that_seed():
    """``manual_seed(s)`` makes the next plans those of a fresh planner with ``seed=s``."""
    model = TissueDynamics(seed=0)
    args = _args(2)
    fresh = RandomShooting(model, num_candidates=30, horizon=3, seed=5).plan(*args)
    planner = RandomShooting(model, num_candidates=30, horizon=3, seed=0)
    planner.plan(*args)
    planner.manual_seed(5)
    torch.testing.assert_close(planner.plan(*args), fresh)


def test_fixed_step_follows_a_change_of_batch_size():
    """A fixed-step planner asked for 2 envs, then 3, then 1 plans for each batch it is given.

    (The step tensor is kept between calls; a stale one would have the old batch's size.)
    """
    planner = RandomShooting(
        TissueDynamics(seed=0), num_candidates=30, horizon=2, step_px=3.0, seed=0
    )
    for batch in (2, 3, 3, 1):
        action = planner.plan(*_args(batch))
        assert action.shape == (batch, 2, 2)
        size = planner.last_plan.abs()
        assert ((size == 0) | (size == 3.0)).all() and (size.amax(dim=(1, 2, 3)) == 3.0).all()
