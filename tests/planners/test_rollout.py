"""The candidate rollout at its edges: walls on every side, model depths, shapes, caches."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from tissuerl.models import TissueDynamics
from tissuerl.planners import CandidateRollout

TISSUE = torch.tensor([[200.0, 200.0], [260.0, 200.0], [200.0, 260.0], [260.0, 260.0]])
WS = torch.tensor([[[150.0, 200.0], [210.0, 260.0]], [[250.0, 200.0], [310.0, 260.0]]])


class Generic(torch.nn.Module):
    """The same model without ``fused_layers``: the rollout's step-by-step reference path."""

    def __init__(self, inner):
        super().__init__()
        self.inner = inner

    def velocity(self, *args):
        return self.inner.velocity(*args)


def _model(hidden=(12, 12), seed=0, arms=2):
    model = TissueDynamics(4, arms, seed=seed, hidden_sizes=hidden)
    g = torch.Generator().manual_seed(seed)
    model.fit_normalization(
        torch.randn(500, 8 + 4 * arms, generator=g) * 30 + 200,
        torch.randn(500, 8, generator=g) * 2,
    )
    return model


def _disp(shape, seed=0, high=5):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(-high, high + 1, shape, generator=g).float()


def _both(model, args, workspace=WS, **kwargs):
    """Prefix costs from the fast path and from the generic path."""
    fast = CandidateRollout(model, workspace_px=workspace).prefix_costs(*args, **kwargs).clone()
    generic = CandidateRollout(Generic(model), workspace_px=workspace).prefix_costs(*args, **kwargs)
    return fast, generic


@pytest.mark.parametrize("hidden", [(), (10,), (12, 12), (8, 10, 6)])
def test_fast_path_agrees_with_the_model_for_any_depth(hidden):
    """An affine model and models with one, two or three hidden layers predict the same costs
    on the fast path as step by step through ``model.velocity``."""
    model = _model(hidden)
    robot = torch.tensor([[180.0, 230.0], [280.0, 230.0]]).expand(2, 2, 2)
    args = (TISSUE.expand(2, 4, 2), robot, TISSUE.expand(2, 4, 2) + 4.0, _disp((4, 4, 2, 50)))
    fast, generic = _both(model, args)
    torch.testing.assert_close(fast, generic, rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize("wall", ["upper", "lower"])
@pytest.mark.parametrize("given", ["max_step", "step_px", "neither"])
def test_wrists_near_any_wall_stop_at_it(wall, given):
    """Wrists 1 px from an upper (or lower) wall and far from the opposite one stop at the wall
    from the first step on, whether the caller gives the bound on a step, the step in pixels,
    or neither; the fast path predicts what the step-by-step path does."""
    lo, hi = WS[:, 0], WS[:, 1]
    robot = (hi - 1.0 if wall == "upper" else lo + 1.0)[None]
    units = _disp((4, 3, 1, 200), seed=1, high=1)  # steps of -1, 0, 1 units
    args = (TISSUE[None], robot, TISSUE[None] + 6.0)
    if given == "step_px":
        kwargs = {"step_px": torch.tensor([5.0])}
        disp = units
    else:
        kwargs = {"max_step_px": 5.0} if given == "max_step" else {}
        disp = units * 5.0
    fast, generic = _both(_model(), (*args, disp), **kwargs)
    torch.testing.assert_close(fast, generic, rtol=1e-4, atol=1e-2)
    free, _ = _both(_model(), (*args, disp), workspace=None, **kwargs)
    assert not torch.allclose(fast, free)  # the walls mattered


def test_stop_only_candidates_and_a_wrist_outside_its_square():
    """All-zero displacements (every candidate stops) are fine, and a wrist that starts outside
    its square is first brought back inside, as the env clips its position."""
    robot = torch.tensor([[[140.0, 230.0], [280.0, 230.0]]])  # wrist 0 10 px left of its square
    disp = torch.zeros(4, 3, 1, 20)
    args = (TISSUE[None], robot, TISSUE[None] + 3.0, disp)
    fast, generic = _both(_model(), args)
    torch.testing.assert_close(fast, generic, rtol=1e-4, atol=1e-2)
    free, _ = _both(_model(), args, workspace=None)
    assert not torch.allclose(fast, free)


def test_generic_path_clamps_and_scales_per_env():
    """The step-by-step path clamps to the workspace and scales each env by its own step."""
    model = _model()
    robot = torch.tensor([[180.0, 230.0], [280.0, 230.0]]).expand(2, 2, 2)
    units = _disp((4, 3, 2, 30), seed=2, high=1)
    step = torch.tensor([20.0, 3.0])
    args = (TISSUE.expand(2, 4, 2), robot, TISSUE.expand(2, 4, 2) + 5.0)
    generic = CandidateRollout(Generic(model), workspace_px=WS)
    scaled = generic.prefix_costs(*args, units, step_px=step).clone()
    pixels = units * step.view(1, 1, 2, 1)
    torch.testing.assert_close(scaled, generic.prefix_costs(*args, pixels))
    free = CandidateRollout(Generic(model)).prefix_costs(*args, pixels)
    assert not torch.allclose(scaled, free)  # 20 px steps hit the walls: the clamp applied
    fast = CandidateRollout(model, workspace_px=WS).prefix_costs(*args, units, step_px=step)
    torch.testing.assert_close(scaled, fast, rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize("layout", ["per_arm", "per_env", "numpy"])
def test_workspace_layouts(layout):
    """``[A, 2, 2]``, ``[B, A, 2, 2]`` (one square per env) and numpy arrays are accepted."""
    model = _model()
    robot = torch.tensor([[180.0, 230.0], [280.0, 230.0]]).expand(2, 2, 2)
    args = (TISSUE.expand(2, 4, 2), robot, TISSUE.expand(2, 4, 2) + 5.0, _disp((4, 3, 2, 40)))
    expected = CandidateRollout(model, workspace_px=WS).prefix_costs(*args).clone()
    ws = {"per_arm": WS, "per_env": WS.expand(2, 2, 2, 2), "numpy": WS.numpy().astype(np.float64)}
    got = CandidateRollout(model, workspace_px=ws[layout]).prefix_costs(*args)
    torch.testing.assert_close(got, expected)
    generic = CandidateRollout(Generic(model), workspace_px=ws[layout]).prefix_costs(*args)
    torch.testing.assert_close(generic, expected, rtol=1e-4, atol=1e-2)


def test_shape_errors_name_the_expected_layout():
    """A wrong workspace or displacement shape is refused with the layout it should have."""
    model = _model()
    robot = torch.tensor([[[180.0, 230.0], [280.0, 230.0]]])
    args = (TISSUE[None], robot, TISSUE[None] + 5.0)
    with pytest.raises(ValueError, match=r"workspace_px must be \[A, 2, 2\].* A=2, got shape"):
        CandidateRollout(model, workspace_px=torch.zeros(3, 2, 2)).prefix_costs(
            *args, torch.zeros(4, 2, 1, 5)
        )
    rollout = CandidateRollout(model)
    for bad in (torch.zeros(6, 2, 1, 5), torch.zeros(4, 2, 3, 5)):  # wrong D A, wrong B
        with pytest.raises(
            ValueError, match=r"^displacement must be \[D A, H, B, N\] = \[4, H, 1, N\], got \("
        ):
            rollout.prefix_costs(*args, bad)


def test_one_rollout_serves_changing_batches_and_workspaces():
    """The same rollout, called for 1 env, then 2, then with a new workspace, uses the bounds
    of each call (its cache must follow the batch and the workspace it is given)."""
    model = _model()
    rollout = CandidateRollout(model, workspace_px=WS)
    robot = torch.tensor([[180.0, 230.0], [280.0, 230.0]])
    disp = _disp((4, 3, 2, 40), seed=3)
    for batch in (1, 2):
        args = (TISSUE.expand(batch, 4, 2), robot.expand(batch, 2, 2), TISSUE.expand(batch, 4, 2))
        got = rollout.prefix_costs(*args, disp[:, :, :batch]).clone()
        fresh = CandidateRollout(model, workspace_px=WS).prefix_costs(*args, disp[:, :, :batch])
        torch.testing.assert_close(got, fresh)
    tight = torch.stack([robot - 2.0, robot + 2.0], 1)
    rollout.workspace_px = tight
    got = rollout.prefix_costs(*args, disp).clone()
    torch.testing.assert_close(
        got, CandidateRollout(model, workspace_px=tight).prefix_costs(*args, disp)
    )


@pytest.mark.parametrize("hidden", [(), (12, 12)])
def test_prefix_costs_emit_no_warnings(hidden):
    """Called every control period, the rollout must not warn (e.g. that PyTorch resized an
    output buffer of the wrong shape): a warning per period floods a run's log."""
    model = _model(hidden)
    robot = torch.tensor([[[180.0, 230.0], [280.0, 230.0]]])
    args = (TISSUE[None], robot, TISSUE[None] + 5.0, _disp((4, 3, 1, 30)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(2):
            CandidateRollout(model, workspace_px=WS).prefix_costs(*args)
