"""The bench on a 3-D task seen by a stereo camera: plans, learns and reports in millimetres."""

from __future__ import annotations

import json
import math

import pytest

import tissuerl
from tissuerl.bench import Method, Study, report, run_cell
from tissuerl.bench.cells import make_method_planner
from tissuerl.planners import StepSchedule

TINY = {"candidates": 100, "horizon": 3}


@pytest.fixture(scope="module")
def cells():
    """A Jacobian, an RL and an LfD cell on ``tissue3d`` with tiny budgets, episodes run on."""
    methods = {
        "jacobian": Method(mode="none", planner="jacobian"),
        "rl": Method(mode="rl", budget=40, explore_envs=2, **TINY),
        "lfd": Method(mode="lfd", demos=1, pretrain_steps=20, **TINY),
    }
    study = Study(("tissue3d",), methods, targets=2, target_seed=9600, actions=4,
                  stop_on_success=False)  # fmt: skip
    return study, [run_cell(cell) for cell in study.cells()]


def test_3d_cells_record_errors_in_mm2_under_the_frames_keys(cells):
    _, outs = cells
    for out in outs:
        assert out["status"] == "ok", out.get("traceback")
        (ep,) = out["evaluations"].values()
        assert ep["unit"] == "mm"
        assert {"final_error_mm2", "threshold_mm2", "floor_mm2"} <= set(ep)
        assert not any(k.endswith("_px2") for k in ep)
        assert ep["threshold_mm2"] == [4.0, 4.0]  # the task's 4 mm², not the paper's 50 px²
        assert ep["target_seeds"] == [9600, 9601]
        assert all(len(e) == 5 for e in ep["errors"])  # no stop: initial + 4 actions
        assert all(math.isfinite(e) and e >= 0 for c in ep["errors"] for e in c)
        # the initial error in mm² (tens), nowhere near a pixel error (hundreds)
        assert all(4.0 <= c[0] < 200.0 for c in ep["errors"])
        assert [c[-1] for c in ep["errors"]] == pytest.approx(ep["final_error_mm2"], abs=1e-3)
    assert outs[1]["learning"]["exploration_actions"] == 40
    lfd = outs[2]["learning"]  # demonstrations by the servo on the simulator, for now
    assert (
        lfd["demo_source"] == "stereo videos" and lfd["demo_transitions"] == lfd["demo_count"] > 0
    )


def test_the_report_of_a_3d_study_is_in_mm2(cells, tmp_path):
    study, outs = cells
    (tmp_path / "cells").mkdir()
    (tmp_path / "study.json").write_text(json.dumps(study.to_dict()))
    for out in outs:
        (tmp_path / "cells" / f"{out['key']}.json").write_text(json.dumps(out))
    text = report(tmp_path, timing=False)
    assert "steady-state error mm² (median)" in text and "px²" not in text
    for label in ("jacobian", "rl", "lfd"):
        assert f"| `tissue3d` | {label} |" in text
    header = (tmp_path / "report.csv").read_text().splitlines()[0].split(",")
    assert "steady_error_mm2" in header and "steady_error_px2" not in header


def test_a_study_of_2d_and_3d_tasks_gives_each_value_its_unit(tmp_path):
    (tmp_path / "cells").mkdir()
    study = {"name": "s", "tasks": ["paper", "tissue3d"], "methods": {"a": {}}, "seeds": [0],
             "targets": 1, "target_seed": 9500, "actions": 2}  # fmt: skip
    (tmp_path / "study.json").write_text(json.dumps(study))
    for key, task, errors, unit in (("k0", "paper", [400, 45], None),
                                    ("k1", "tissue3d", [30, 3.5], "mm")):  # fmt: skip
        ep = {"success_action": [1], "errors": [errors], **({"unit": unit} if unit else {})}
        cell = {"key": key, "cell": {"task": task, "label": "a", "seed": 0,
                "stop_on_success": True}, "status": "ok", "wall_s": 1.0,
                "evaluations": {"a": ep}}  # fmt: skip
        (tmp_path / "cells" / f"{key}.json").write_text(json.dumps(cell))
    lines = report(tmp_path, timing=False).splitlines()
    assert "steady-state error (task's unit) (median)" in lines[4]
    assert lines[-2].endswith("| 45.0 px² |") and lines[-1].endswith("| 3.5 mm² |")


def test_variable_step_is_the_tasks_own_schedule():
    """ "variable" on a 3-D task is its 1.5 / 0.6 / 0.3 mm schedule (the servo's step limit its
    largest step), on the paper's the 5 / 2 / 1 px one; "robot" (pixels) is refused in mm."""
    env3, env2 = tissuerl.make("tissue3d"), tissuerl.make("paper", obs_source="state")
    schedule = env3.task_spec.step_schedule
    model = Method(mode="rl", **TINY)
    from tissuerl.training.builders import make_learner_parts

    net, _ = make_learner_parts(env3.num_points, env3.num_arms, seed=0, frame=env3.frame)
    assert make_method_planner(model, net, env3, 0).step_schedule == schedule
    servo = make_method_planner(Method(mode="none", planner="jacobian"), None, env3, 0)
    assert servo.max_step_px == pytest.approx(1.5) and servo.frame is env3.frame
    net2, _ = make_learner_parts(env2.num_points, env2.num_arms, seed=0)
    assert make_method_planner(model, net2, env2, 0).step_schedule == StepSchedule()
    with pytest.raises(ValueError, match="robot"):
        make_method_planner(model, net, env3, 0, step="robot")
    env3.close(), env2.close()
