"""The occlusion cost: its wedge geometry, its place in the rollouts' cost, and what it makes a
planner choose. (Against rendered images: ``tests/envs/test_instrument_view.py``.)"""

from __future__ import annotations

import pytest
import torch
from torch import nn

from tissuerl.models import TissueDynamics, TissueDynamicsEnsemble
from tissuerl.planners import (
    CandidateRollout,
    InstrumentView,
    MemberRollout,
    OcclusionCost,
    RandomShooting,
    make_planner,
)

# One shaft running left from its wrist (its vanishing point far to the right), and a second
# arm without a shaft.
VIEW = InstrumentView(
    vanishing_px=torch.tensor([[2000.0, 240.0], [0.0, 0.0]]),
    shaft_half_width_px=torch.tensor([14.0, 0.0]),
    wrist_radius_px=8.0,
    marker_radius_px=6.0,
)
WRISTS = torch.tensor([[300.0, 240.0], [500.0, 240.0]])


def _depth(markers, wrists=WRISTS, clearance=0.0):
    return OcclusionCost(VIEW, clearance_px=clearance).depth_px(torch.tensor(markers), wrists)


def test_a_marker_under_the_shaft_is_as_deep_as_the_wedge_is_wide_there():
    # 100 px beyond the wrist the wedge is 14 * 1800 / 1700 px wide, widened by the marker's 6
    depth = _depth([[200.0, 240.0], [200.0, 250.0], [0.0, 240.0]])
    assert depth[0] == pytest.approx(14 * 1800 / 1700 + 6, abs=1e-3)
    assert depth[1] == pytest.approx(14 * 1800 / 1700 + 6 - 10, abs=1e-3)
    assert depth[2] == pytest.approx(14 * 2000 / 1700 + 6, abs=1e-3)  # wider nearer the camera


def test_the_shaft_hides_nothing_on_the_far_side_of_its_wrist_or_beside_it():
    depth = _depth([[380.0, 240.0], [200.0, 240.0 + 14 * 1800 / 1700 + 6.5], [200.0, 200.0]])
    assert depth.tolist() == [0.0, 0.0, 0.0]


def test_at_the_wrist_its_disc_or_the_shafts_rounded_end_hides_what_lies_under_it():
    # arm 1 has no shaft: its disc (8 px); arm 0's shaft ends in a 14 px cap behind the wrist
    depth = _depth([[510.0, 240.0], [490.0, 240.0], [530.0, 240.0], [310.0, 240.0], [321.0, 240.0]])
    assert depth.tolist() == pytest.approx([4.0, 4.0, 0.0, 10.0, 0.0])


def test_the_clearance_widens_every_cover_and_the_cost_is_weight_times_the_squared_depths():
    markers = torch.tensor([[200.0, 265.0], [522.0, 240.0], [100.0, 100.0], [400.0, 400.0]])
    plain = OcclusionCost(VIEW, clearance_px=0.0).depth_px(markers, WRISTS)
    wide = OcclusionCost(VIEW, clearance_px=10.0).depth_px(markers, WRISTS)
    assert plain[:2].tolist() == [0.0, 0.0] and (wide[:2] > 0).all()
    cost = OcclusionCost(VIEW, weight=3.0, clearance_px=10.0)
    assert cost(markers, WRISTS) == pytest.approx(3.0 * float(wide.square().sum()))
    assert cost.covered(markers, WRISTS).tolist() == [True, True, False, False]


def test_batched_shapes_broadcast():
    cost = OcclusionCost(VIEW)
    tissue = torch.rand(3, 7, 4, 2) * 640
    robot = torch.rand(3, 7, 2, 2) * 480
    assert cost(tissue, robot).shape == (3, 7)
    assert cost.depth_px(tissue, robot).shape == (3, 7, 4)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(weight=0.0), "weight"),
        (dict(weight=-1.0), "weight"),
        (dict(clearance_px=-1.0), "clearance"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        OcclusionCost(VIEW, **kwargs)


def test_bad_views_and_wrist_counts_are_refused():
    with pytest.raises(ValueError, match=r"\[A, 2\]"):
        InstrumentView(torch.zeros(2, 3), torch.zeros(2), 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        InstrumentView(torch.full((1, 2), float("nan")), torch.zeros(1), 1.0, 1.0)
    with pytest.raises(ValueError, match="radii"):
        InstrumentView(torch.zeros(1, 2), torch.zeros(1), -1.0, 1.0)
    with pytest.raises(ValueError, match="2 instruments"):
        OcclusionCost(VIEW)(torch.zeros(4, 2), torch.zeros(3, 2))


# -- in the rollouts -----------------------------------------------------------------------
TISSUE = torch.tensor([[[200.0, 230.0], [260.0, 200.0], [200.0, 260.0], [330.0, 260.0]]])
TARGET = TISSUE + 5.0
WS = torch.stack([WRISTS - 40, WRISTS + 40], dim=1)  # [A, 2, 2], binding within the horizon


class _Generic(nn.Module):
    """A model without ``fused_layers``: the rollout's step-by-step path."""

    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def velocity(self, *args):
        return self.inner.velocity(*args)


def _model(seed=0):
    model = TissueDynamics(seed=seed)
    g = torch.Generator().manual_seed(seed)
    model.fit_normalization(
        torch.randn(400, 16, generator=g) * 30 + 220, torch.randn(400, 8, generator=g) * 3
    )
    return model


def _disp(n=64, horizon=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(-1, 2, (4, horizon, 1, n), generator=g).float() * 9.0


def _reference_state_costs(model, disp, cost):
    """The state costs summed over every prefix, by a plain loop over candidates."""
    _, horizon, _, n = disp.shape
    out = torch.empty(horizon, 1, n)
    for j in range(n):
        t, w = TISSUE[0], WRISTS
        for h in range(horizon):
            new_w = torch.maximum(
                torch.minimum(w + disp[:, h, 0, j].view(2, 2), WS[:, 1]), WS[:, 0]
            )
            t = t + model.velocity(t[None], w[None], (new_w - w)[None])[0]
            w = new_w
            out[h, 0, j] = cost(t, w) + (out[h - 1, 0, j] if h else 0.0)
    return out


@pytest.mark.parametrize("path", ["fused", "generic"])
def test_the_rollout_adds_the_state_cost_of_every_predicted_step(path):
    model = _model()
    rolled = model if path == "fused" else _Generic(model)
    cost = OcclusionCost(VIEW, clearance_px=8.0)
    disp = _disp()
    with torch.no_grad():
        plain = (
            CandidateRollout(rolled, workspace_px=WS)
            .prefix_costs(TISSUE, WRISTS[None], TARGET, disp)
            .clone()
        )
        both = CandidateRollout(rolled, workspace_px=WS, state_cost=cost).prefix_costs(
            TISSUE, WRISTS[None], TARGET, disp
        )
        expected = _reference_state_costs(model, disp, cost)
    assert expected.abs().sum() > 0  # some candidates do cover a marker
    torch.testing.assert_close(both - plain, expected, atol=0.05, rtol=1e-4)


@pytest.mark.parametrize("risk", [0.0, 1.0])
def test_over_members_the_state_cost_is_averaged_and_kept_out_of_the_disagreement(risk):
    ens = TissueDynamicsEnsemble(3, seed=0)
    g = torch.Generator().manual_seed(1)
    for m in ens.members:
        m.fit_normalization(
            torch.randn(400, 16, generator=g) * 30 + 220, torch.randn(400, 8, generator=g) * 3
        )
    cost = OcclusionCost(VIEW, clearance_px=8.0)
    disp = _disp()
    with torch.no_grad():
        plain = (
            MemberRollout(ens, workspace_px=WS, risk=risk)
            .prefix_costs(TISSUE, WRISTS[None], TARGET, disp)
            .clone()
        )
        both = MemberRollout(ens, workspace_px=WS, risk=risk, state_cost=cost).prefix_costs(
            TISSUE, WRISTS[None], TARGET, disp
        )
        mean = torch.stack([_reference_state_costs(m, disp, cost) for m in ens.members]).mean(0)
    assert mean.abs().sum() > 0
    torch.testing.assert_close(both - plain, mean, atol=0.05, rtol=1e-4)


class _FollowWrist1(nn.Module):
    """Tissue points 0-2 move with wrist 1; point 3 stays where it is."""

    def velocity(self, tissue_px, robot_px, action):
        out = action[..., 1:, :].expand_as(tissue_px).clone()
        out[..., 3, :] = 0.0
        return out


def test_the_term_sends_the_planner_around_a_marker_that_the_straight_plan_covers():
    # The target is 20 px left (two 10 px steps of wrist 1). Marker 3 sits 16 px below the
    # straight path's midpoint: inside wrist 1's disc (8 + 6 + 3 px). Up, left, left and down
    # reach the target in four steps and keep it clear all the way.
    from tensordict import TensorDict

    tissue = torch.tensor([[100.0, 100.0], [100.0, 400.0], [600.0, 100.0], [490.0, 256.0]])
    target = tissue - torch.tensor([[20.0, 0.0]] * 3 + [[0.0, 0.0]])
    obs = dict(tissue_px=tissue, robot_px=WRISTS.clone(), target_px=target)
    cost = OcclusionCost(VIEW, clearance_px=3.0)
    assert cost.depth_px(tissue, WRISTS)[3] == 0  # clear now, and at the target
    assert cost.depth_px(tissue, WRISTS - torch.tensor([[0.0, 0.0], [20.0, 0.0]]))[3] == 0
    picks = {}
    for name, state_cost in (("without", None), ("with", cost)):
        planner = RandomShooting(
            _FollowWrist1(), num_candidates=6000, horizon=4, step_px=10.0, seed=0,
            workspace_px=WS, state_cost=state_cost,
        )  # fmt: skip
        picks[name] = planner(TensorDict(obs, batch_size=[]))["action"][1].tolist()
        assert planner.last_cost < 1e-6  # a plan that reaches the target for free
    assert picks == {"without": [-10.0, 0.0], "with": [0.0, -10.0]}


def test_the_registry_passes_the_state_cost_and_model_free_planners_refuse_it():
    cost = OcclusionCost(VIEW)
    for name in ("random", "cem"):
        planner = make_planner(name, _model(), workspace_px=WS, state_cost=cost)
        assert planner.rollout.state_cost is cost
    pets = make_planner("pets", TissueDynamicsEnsemble(2, seed=0), workspace_px=WS, state_cost=cost)
    assert all(m.state_cost is cost for m in pets.rollout.members)
    with pytest.raises(ValueError, match="model-free"):
        make_planner("jacobian", None, workspace_px=WS, state_cost=cost)
