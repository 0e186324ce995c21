"""The planner interface as users and torchrl see it: keys, device, dtype, records, errors."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tissuerl.models import TissueDynamics
from tissuerl.planners import Planner, RandomShooting


class Greedy(Planner):
    """A user's planner: moves each wrist toward the mean tissue error, at most 3 px."""

    def plan(self, tissue_px, robot_px, target_px):
        pull = (target_px - tissue_px).mean(-2, keepdim=True)
        return pull.expand_as(robot_px).clamp(-3.0, 3.0)


def _obs(batch=(), dtype=torch.float32) -> TensorDict:
    return TensorDict(
        tissue_px=torch.zeros(*batch, 4, 2, dtype=dtype),
        robot_px=torch.zeros(*batch, 2, 2, dtype=dtype),
        target_px=torch.ones(*batch, 4, 2, dtype=dtype) * 10,
        batch_size=batch,
    )


def test_in_keys_name_the_observation_it_reads():
    """``in_keys`` is how torchrl and tensordict pipelines know what to hand the policy.

    A caller that forwards only ``td.select(*planner.in_keys)`` (to a worker, say) would get a
    KeyError, or the planner a missing key, if the declared keys were not the ones it reads.
    """
    planner = Greedy()
    assert sorted(planner.in_keys) == ["robot_px", "target_px", "tissue_px"]
    assert planner.out_keys == ["action"]
    out = planner(_obs().select(*planner.in_keys))
    torch.testing.assert_close(out["action"], torch.full((2, 2), 3.0))


def test_device_is_where_it_was_asked_to_compute():
    """``device=`` is kept as given; without it the planner computes on the CPU.

    A planner built with ``device="cuda:1"`` that reported (and computed on) another device
    would move every observation to the wrong place. ``cpu:0`` stands in for a second device
    here: it compares unequal to plain ``cpu``.
    """
    assert Greedy().device == torch.device("cpu")
    assert Greedy(device=torch.device("cpu", 0)).device == torch.device("cpu", 0)
    assert Greedy(device="cpu:0").device == torch.device("cpu", 0)


def test_nothing_is_recorded_before_the_first_plan():
    """``last_plan``, ``last_horizon`` and ``last_cost`` are ``None`` until a plan is made.

    Logging code checks ``planner.last_plan is None`` before the first step of an episode.
    """
    planner = Greedy()
    assert planner.last_plan is None and planner.last_horizon is None
    assert planner.last_cost is None


def test_a_planner_without_plan_says_which_class_lacks_it():
    """A subclass that forgets ``plan`` names itself in the error (not ``None``/``NoneType``)."""

    class Forgot(Planner):
        pass

    with pytest.raises(NotImplementedError, match=r"^Forgot must implement plan\(\)$"):
        Forgot()(_obs())


def test_float64_observations_get_a_float64_action():
    """An env that observes in float64 gets its action in float64, planned in float32.

    The world model's weights are float32: observations not converted would fail inside the
    rollout, and an action not converted back would not match the env's action spec.
    """
    model = TissueDynamics(seed=0)
    planner = RandomShooting(model, num_candidates=50, horizon=2, seed=0)
    td = _obs((3,), torch.float64)
    td["tissue_px"] = td["tissue_px"] + 200.0
    td["robot_px"] = td["robot_px"] + torch.tensor([[180.0, 230.0], [280.0, 230.0]], dtype=float)
    td["target_px"] = td["tissue_px"] + 5.0
    out = planner(td)
    assert out["action"].dtype == torch.float64 and out["action"].shape == (3, 2, 2)
    assert planner.last_plan.dtype == torch.float32
    assert Greedy()(_obs((2,), torch.float64))["action"].dtype == torch.float64


def test_direct_plan_calls_after_a_policy_call_keep_their_batch():
    """Calling ``plan`` directly after the planner served as a policy records ``[B, ...]``.

    The policy call's batch shape must not leak into later direct calls (their records would be
    reshaped to a batch they do not have).
    """
    model = TissueDynamics(seed=0)
    planner = RandomShooting(model, num_candidates=50, horizon=2, seed=0)
    planner(_obs((2, 1)))
    assert planner.last_plan.shape == (2, 1, 2, 2, 2)
    tissue = torch.rand(3, 4, 2) * 300
    planner.plan(tissue, torch.rand(3, 2, 2) * 300, tissue + 5)
    assert planner.last_plan.shape == (3, 2, 2, 2) and planner.last_cost.shape == (3,)
