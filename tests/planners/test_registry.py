"""Planners by name: the paper's settings, the built-in builders, user registrations."""

from __future__ import annotations

import pytest
import torch

from tissuerl.envs.spec import TaskSpec
from tissuerl.models import TissueDynamics
from tissuerl.planners import (
    CEM,
    JacobianServo,
    PlannerSettings,
    RandomShooting,
    StepSchedule,
    UnknownPlannerError,
    list_planners,
    make_planner,
    parse_step,
    planner_entry,
    register_planner,
)
from tissuerl.planners.registry import _PLANNERS

WS = torch.tensor([[[150.0, 200.0], [210.0, 260.0]], [[250.0, 200.0], [310.0, 260.0]]])


def test_default_settings_are_the_papers_robot_mpc():
    """10,000 candidates over H = 12 with the variable step (paper, robot), the task's bound."""
    s = PlannerSettings()
    assert (s.num_candidates, s.horizon, s.step_px, s.seed) == (10_000, 12, None, None)
    assert s.max_step_px == TaskSpec().max_step_px


@pytest.mark.parametrize("field", ["num_candidates", "horizon"])
def test_settings_need_at_least_one_candidate_and_step(field):
    """1 is a valid budget and horizon; 0 is refused by name."""
    assert getattr(PlannerSettings(**{field: 1}), field) == 1
    with pytest.raises(
        ValueError, match=r"^PlannerSettings: num_candidates and horizon must be >= 1$"
    ):
        PlannerSettings(**{field: 0})


def test_random_is_random_shooting_with_the_settings():
    """``--planner random`` builds the paper's random shooting with every setting applied."""
    model = TissueDynamics(seed=0)
    planner = make_planner(
        "random", model, workspace_px=WS, num_candidates=300, horizon=4, step_px=3.0, seed=5
    )
    assert isinstance(planner, RandomShooting) and planner.model is model
    assert (planner.num_candidates, planner.horizon, planner.seed) == (300, 4, 5)
    assert planner.step_schedule == StepSchedule(thresholds_px2=(), steps_px=(3.0,))
    torch.testing.assert_close(planner.workspace_px, WS)
    default = make_planner("random", model, workspace_px=WS)
    assert default.num_candidates == 10_000 and default.horizon == 12
    assert default.step_schedule == StepSchedule()


def test_cem_spends_a_fifth_of_the_budget_per_iteration():
    """``--planner cem`` samples ``N // 5`` per iteration (at least 50), with the settings."""
    model = TissueDynamics(seed=0)
    settings = PlannerSettings(num_candidates=1000, horizon=3, step_px=2.0, seed=7)
    planner = make_planner("cem", model, workspace_px=WS, settings=settings)
    assert isinstance(planner, CEM) and planner.model is model
    assert (planner.num_candidates, planner.horizon, planner.seed) == (200, 3, 7)
    assert planner.step_schedule == StepSchedule(thresholds_px2=(), steps_px=(2.0,))
    torch.testing.assert_close(planner.workspace_px, WS)
    assert make_planner("cem", model, workspace_px=WS, num_candidates=100).num_candidates == 50
    assert make_planner("cem", model, workspace_px=WS, num_candidates=255).num_candidates == 51


def test_jacobian_is_model_free_and_limited_by_the_largest_step():
    """``--planner jacobian`` needs no model; its step limit is the schedule's largest step,
    never more than the env's bound."""
    assert planner_entry("jacobian").uses_model is False
    assert planner_entry("random").uses_model and planner_entry("cem").uses_model
    servo = make_planner("jacobian", None, workspace_px=WS)
    assert isinstance(servo, JacobianServo) and servo.max_step_px == 5.0  # 5/2/1 px
    torch.testing.assert_close(servo.workspace_px, WS)
    robot = StepSchedule(thresholds_px2=(150.0,), steps_px=(8.0, 4.0))
    assert make_planner("jacobian", None, workspace_px=WS, step_px=robot).max_step_px == 8.0
    assert make_planner("jacobian", None, workspace_px=WS, step_px=3.0).max_step_px == 3.0
    capped = make_planner("jacobian", None, workspace_px=WS, step_px=30.0, max_step_px=12.0)
    assert capped.max_step_px == 12.0


def test_parse_step_reads_the_command_line_choices():
    """``variable`` (or nothing): the paper's 5/2/1 px; ``robot``: 8/4 px; a number: fixed."""
    assert parse_step(None) == StepSchedule() and parse_step("variable") == StepSchedule()
    assert parse_step("robot") == StepSchedule(thresholds_px2=(150.0,), steps_px=(8.0, 4.0))
    assert parse_step("2.5") == 2.5 and parse_step(3) == 3.0 and isinstance(parse_step(3), float)


def test_a_users_planner_is_listed_built_and_protected():
    """A planner registered in a user's script is listed, built by name, refused a second time
    under the same name unless ``overwrite=True``, and unknown names list the known ones."""

    def build(model, workspace_px, settings):
        return JacobianServo(max_step_px=settings.max_step_px, workspace_px=workspace_px)

    try:
        entry = register_planner("my-servo", build, uses_model=False, description="mine")
        assert (entry.name, entry.build, entry.uses_model, entry.description) == (
            "my-servo",
            build,
            False,
            "mine",
        )
        assert planner_entry("my-servo") is entry
        names = list_planners()  # other tests (the extending guide) may have added theirs
        assert {"cem", "jacobian", "my-servo", "random"} <= set(names)
        assert names == sorted(names)
        assert make_planner("my-servo", None, workspace_px=WS, max_step_px=4.0).max_step_px == 4.0
        with pytest.raises(ValueError):
            register_planner("my-servo", build)
        again = register_planner("my-servo", build, overwrite=True)
        assert planner_entry("my-servo") is again and again.uses_model is True
        assert register_planner("my-servo", build, overwrite=True).description == ""
        with pytest.raises(UnknownPlannerError, match="cem"):
            planner_entry("no-such-planner")
    finally:
        _PLANNERS._entries.pop("my-servo", None)
    assert "my-servo" not in list_planners()


@pytest.mark.parametrize(("name", "cls", "candidates"), [("pets", RandomShooting, 300),
                                                         ("pets-cem", CEM, 60)])  # fmt: skip
def test_pets_planners_propagate_every_member_with_the_settings_risk(name, cls, candidates):
    """``--planner pets`` / ``pets-cem``: trajectory sampling over an ensemble's members, the
    settings' risk in the cost, and the entry says its model must be an ensemble."""
    from tissuerl.models import TissueDynamicsEnsemble
    from tissuerl.planners import MemberRollout

    ens = TissueDynamicsEnsemble(3, seed=0)
    planner = make_planner(name, ens, workspace_px=WS, num_candidates=300, risk=-0.5, seed=1)
    assert isinstance(planner, cls) and isinstance(planner.rollout, MemberRollout)
    assert planner.rollout.risk == -0.5 and planner.num_candidates == candidates
    assert len(planner.rollout.members) == 3 and planner.seed == 1
    assert planner_entry(name).ensemble and not planner_entry("random").ensemble
    with pytest.raises(ValueError, match="ensemble"):
        make_planner(name, TissueDynamics(seed=0), workspace_px=WS)


def test_gaussian_cem_moves_up_to_the_schedules_largest_step_within_the_bound():
    """``gaussian-cem``: continuous moves, a fifth of the budget per iteration, each coordinate
    up to the schedule's largest step and never past the env's bound, in the settings' frame."""
    from tissuerl.frames import CAMERA
    from tissuerl.planners import GaussianCEM, StepSchedule

    schedule = StepSchedule(thresholds_px2=(12.0, 6.0), steps_px=(1.5, 0.6, 0.3))
    model = TissueDynamics(seed=0, frame=CAMERA)
    ws = torch.tensor([[[-10.0, -10.0, 100.0], [10.0, 10.0, 120.0]]] * 2)
    planner = make_planner(
        "gaussian-cem", model, workspace_px=ws, num_candidates=3000, step_px=schedule,
        max_step_px=2.0, frame=CAMERA, seed=3,
    )  # fmt: skip
    assert isinstance(planner, GaussianCEM) and planner.num_candidates == 600
    assert planner.max_step_px == 1.5 and planner.frame is CAMERA and planner.seed == 3
    capped = make_planner("gaussian-cem", model, workspace_px=ws, step_px=5.0, max_step_px=2.0)
    assert capped.max_step_px == 2.0


@pytest.mark.parametrize("name", ["random", "cem", "gaussian-cem"])
def test_a_risk_for_a_planner_without_one_is_refused(name):
    """A risk the planner would ignore is an error naming the planners that have one."""
    with pytest.raises(ValueError, match=r"no risk term .* pets, pets-cem"):
        make_planner(name, TissueDynamics(seed=0), workspace_px=WS, risk=1.0)


def test_model_members_follow_the_planner():
    """An ensemble of 5 for the pets planners unless asked otherwise, 1 model for the rest."""
    from tissuerl.models import TissueDynamicsEnsemble
    from tissuerl.training.builders import make_learner_parts, model_members

    assert model_members("pets") == 5 and model_members("random") == 1
    assert model_members("random", 3) == 3 and model_members("pets-cem", 2) == 2
    with pytest.raises(ValueError, match="needs >= 2 model members"):
        model_members("pets", 1)
    with pytest.raises(ValueError, match="needs >= 1 model members"):
        model_members("random", 0)
    model, _ = make_learner_parts(4, 2, seed=0, members=4)
    assert isinstance(model, TissueDynamicsEnsemble) and len(model) == 4
    assert isinstance(make_learner_parts(4, 2, seed=0)[0], TissueDynamics)
