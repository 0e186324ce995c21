"""The runner on a local Ray: failures recorded, resume, refusals; the cells' own work."""

from __future__ import annotations

import doctest
import json

import pytest
import torch

import tissuerl.bench.study
from tissuerl.bench import (
    MODES,
    Method,
    ResultsDirError,
    Study,
    StudyConfigError,
    read_cells,
    register_mode,
    report,
    run_cell,
    run_study,
)
from tissuerl.bench.cli import main

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module (``run_study`` uses a Ray the caller started)."""
    ray.init(address="local", num_cpus=2, include_dashboard=False, object_store_memory=80 * 2**20,
             log_to_driver=False)  # fmt: skip
    yield
    ray.shutdown()


def _explode(cell, work):
    """A mode that fails, as a user's broken method would."""
    if cell.seed == 1:
        raise RuntimeError("the tissue tore")
    return {}, {"fine": True}


@pytest.fixture
def explode():
    register_mode("explode", _explode)
    yield
    del MODES["explode"]


def test_a_failing_cell_is_recorded_and_the_study_goes_on(tmp_path, local_ray, explode):
    """One cell's exception is written to its file with the traceback, the other cells
    finish, and the report lists it; a rerun keeps the record unless asked to retry. Else
    one bad seed loses a night's study, or a failure hides in a table of successes."""
    study = Study(("paper",), {"x": Method(mode="explode")}, seeds=(0, 1, 2))
    run = run_study(study, tmp_path, progress=False)
    assert sorted(run.computed) == [c.key for c in study.cells()]
    assert run.failed == ["paper__x__seed1"]
    cells = read_cells(tmp_path)
    bad = cells["paper__x__seed1"]
    assert bad["status"] == "failed" and bad["error"] == "RuntimeError: the tissue tore"
    assert "_explode" in bad["traceback"]
    assert cells["paper__x__seed0"]["status"] == "ok"
    assert cells["paper__x__seed0"]["learning"] == {"fine": True}
    text = report(tmp_path)
    assert "1 failed cell(s)" in text and "the tissue tore" in text

    again = run_study(study, tmp_path, progress=False)
    assert again.computed == [] and len(again.skipped) == 3
    assert again.failed == ["paper__x__seed1"]  # kept, and still said
    retried = run_study(study, tmp_path, progress=False, retry_failed=True)
    assert retried.computed == ["paper__x__seed1"] and retried.failed == ["paper__x__seed1"]


def test_a_results_dir_of_another_study_is_refused(tmp_path, local_ray):
    """Resuming into a directory whose cells were run with other settings would mix two
    studies in one table: refused, naming the file."""
    run_study(Study(("paper",), {"idle": Method(mode="idle")}, targets=1), tmp_path,
              progress=False)  # fmt: skip
    with pytest.raises(ResultsDirError, match="paper__idle__seed0.json"):
        run_study(Study(("paper",), {"idle": Method(mode="idle")}, targets=2), tmp_path)


@pytest.mark.parametrize(
    ("methods", "tasks", "match"),
    [
        ({"m": Method()}, ("nosuch",), "unknown task 'nosuch'"),
        ({"m": Method(planner="nosuch")}, ("paper",), "unknown planner 'nosuch'"),
        ({"m": Method(mode="nosuch")}, ("paper",), "unknown mode 'nosuch'"),
        ({"m": Method(mode="none", planner="random")}, ("paper",), "needs one"),
    ],
)
def test_wrong_names_fail_before_any_cell_runs(tmp_path, methods, tasks, match):
    with pytest.raises(StudyConfigError, match=match):
        run_study(Study(tasks, methods), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_cell_learns_and_evaluates_on_held_out_targets():
    """A real cell in this process: the Jacobian servo on the paper task, two held-out
    episodes that do not start solved, every error curve from the start to the last action."""
    study = Study(("paper",), {"j": Method(mode="none", planner="jacobian")}, targets=2,
                  actions=4, stop_on_success=False)  # fmt: skip
    out = run_cell(study.cells()[0])
    assert out["status"] == "ok", out.get("traceback")
    ep = out["evaluations"]["j"]
    assert len(ep["target_seeds"]) == 2 and min(ep["target_seeds"]) >= study.target_seed
    assert all(len(e) == 5 for e in ep["errors"])  # no stop: initial + 4 actions
    assert [e[-1] for e in ep["errors"]] == pytest.approx(ep["final_error_px2"], abs=1e-3)
    assert all(t >= 50.0 for t in ep["threshold_px2"])
    assert all(e[0] >= t for e, t in zip(ep["errors"], ep["threshold_px2"], strict=True))


def _cell(key, task, label, seed, actions, errors, wall=1.0, status="ok"):
    spec = {"task": task, "label": label, "seed": seed, "stop_on_success": True}
    ep = {"success_action": actions, "errors": errors}
    return {"key": key, "cell": spec, "status": status, "wall_s": wall, "learn_s": 0.5,
            "evaluations": {label: ep}}  # fmt: skip


def test_report_pools_seeds_and_targets(tmp_path):
    """The table from hand-made cells: successes pooled over seeds, the Wilson interval,
    the median actions of the successes only, the final error of stopped episodes."""
    (tmp_path / "cells").mkdir()
    study = {"name": "s", "tasks": ["paper"], "methods": {"a": {}}, "seeds": [0, 1],
             "targets": 2, "target_seed": 9500, "actions": 3}  # fmt: skip
    (tmp_path / "study.json").write_text(json.dumps(study))
    cells = [
        _cell("k0", "paper", "a", 0, [2, -1], [[400, 100, 40], [400, 300, 300, 200]]),
        _cell("k1", "paper", "a", 1, [1, 3], [[400, 45], [400, 300, 100, 49]], wall=3.0),
        {"key": "k2", "cell": {"task": "paper", "label": "a", "seed": 2}, "status": "failed",
         "error": "RuntimeError: boom\nmore"},
    ]  # fmt: skip
    for c in cells:
        (tmp_path / "cells" / f"{c['key']}.json").write_text(json.dumps(c))
    text = report(tmp_path)
    row = "| `paper` | a | 75% (3/4) | 30%-95% | 2 | 47.0 | 2 |"
    assert row in text, text
    assert "- `k2`: RuntimeError: boom" in text and "more" not in text
    csv = (tmp_path / "report.csv").read_text().splitlines()
    assert csv[0].startswith("task,method,cells,episodes,successes,success_rate,ci_low")
    assert csv[1].startswith("paper,a,2,4,3,0.75,0.30")
    assert "wall_s" not in report(tmp_path, tmp_path / "quiet", timing=False)
    for png in ("error_curves.png", "success_vs_budget.png"):
        assert (tmp_path / png).stat().st_size > 5000


def test_cli_lists_and_refuses_bad_input(tmp_path, capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "jacobian" in out and "rl-cem" in out and "paper" in out and "idle" in out
    with pytest.raises(SystemExit) as exc:
        main(["run", "--methods", "rl:budgt=1", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "unknown method options ['budgt']" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["report", str(tmp_path / "empty")])
    assert "holds no study" in capsys.readouterr().err


def test_docs_examples_run():
    assert doctest.testmod(tissuerl.bench.study).failed == 0


def test_ctrl_c_stops_the_study_and_keeps_the_finished_cells(tmp_path):
    """Ctrl-C ends a local study at once with a line on how to go on (exit 130, no
    traceback), keeps every finished cell whole and leaves no half-written file (resuming
    is the cluster test's)."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "s"
    cmd = [sys.executable, "-m", "tissuerl.bench.cli", "run", "--tasks", "paper", "surface",
           "--methods", "jacobian", "--seeds", "0", "1", "2", "--targets", "2", "--actions", "4",
           "--out", str(out), "--no-progress", "--workers", "1"]  # fmt: skip
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # A test run started in the background (``cmd &`` without job control, nohup) ignores
        # SIGINT and the study would inherit that: Python then installs no KeyboardInterrupt
        # handler, the Ctrl-C below is lost and the study runs to its end (a loaded run did).
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not list((out / "cells").glob("*.json")):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command again" in err and "Traceback" not in err
    kept = {p.name: p.read_bytes() for p in (out / "cells").iterdir()}
    assert kept and all(not name.startswith(".") for name in kept)  # no temporary files
    assert len(kept) < 6
    assert all(json.loads(data)["status"] == "ok" for data in kept.values())


def test_the_report_shows_what_vision_lost_where_episodes_were_audited(tmp_path):
    (tmp_path / "cells").mkdir()
    study = {"name": "s", "tasks": ["occlusion", "paper"], "methods": {"a": {}}, "seeds": [0],
             "targets": 2, "target_seed": 9500, "actions": 3}  # fmt: skip
    (tmp_path / "study.json").write_text(json.dumps(study))
    seen = _cell("k0", "occlusion", "a", 0, [2, 1], [[400, 100, 40], [400, 45]])
    seen["evaluations"]["a"]["tracking"] = [
        {"frames": 3, "hidden": 5, "swapped": 2, "worst_px": 12.5},
        {"frames": 2, "hidden": 0, "swapped": 0, "worst_px": 0.25},
    ]
    plain = _cell("k1", "paper", "a", 0, [1, 1], [[400, 45], [400, 40]])
    for c in (seen, plain):
        (tmp_path / "cells" / f"{c['key']}.json").write_text(json.dumps(c))
    text = report(tmp_path, timing=False)
    assert "| hidden marker-frames (episodes) | swapped frames | worst tracking px |" in text
    assert "| 5 (1) | 2 | 12.5 |" in text.splitlines()[-2]  # occlusion's row
    assert text.splitlines()[-1].endswith("| - | - | - |")  # paper: state, not audited
    csv = (tmp_path / "report.csv").read_text().splitlines()
    assert csv[0].endswith("hidden_marker_frames,episodes_with_hidden,swapped_frames,"
                           "worst_track_error_px")  # fmt: skip
    assert csv[1].endswith(",5,1,2,12.5") and csv[2].endswith(",,,,")


def test_a_method_planner_carries_its_occlusion_cost_from_the_envs_instruments():
    import tissuerl
    from tissuerl.bench.cells import make_method_planner
    from tissuerl.models import TissueDynamics

    env = tissuerl.make("occlusion", obs_source="state")
    try:
        with_term = make_method_planner(Method(mode="lfd", occlusion=0.5), TissueDynamics(), env, 0)
        without = make_method_planner(Method(mode="lfd"), TissueDynamics(), env, 0)
        view = env.instrument_view()
    finally:
        env.close()
    cost = with_term.rollout.state_cost
    assert cost.weight == 0.5 and without.rollout.state_cost is None
    assert cost.view.vanishing_px.tolist() == view.vanishing_px.tolist()


def test_rl_learning_online_adapts_the_explored_model_and_fixed_is_the_default():
    """``online=True``: each episode plans with a copy of the explored learner that learns
    from every action; unset, RL plans with the fixed model (the paper's Algorithm 1)."""
    base = dict(mode="rl", budget=60, explore_envs=2, candidates=100, horizon=2)
    methods = {k: Method(**base, online=v) for k, v in (("fixed", None), ("off", False),
                                                         ("online", True))}  # fmt: skip
    study = Study(("paper",), methods, targets=2, actions=4, stop_on_success=False)
    runs = {c.label: run_cell(c) for c in study.cells()}
    assert all(r["status"] == "ok" for r in runs.values()), runs
    errors = {k: r["evaluations"][k]["errors"] for k, r in runs.items()}
    assert errors["fixed"] == errors["off"]  # the same seeds, the same fixed model
    assert [e[0] for e in errors["online"]] == [e[0] for e in errors["fixed"]]
    assert errors["online"] != errors["fixed"]  # the model changed as it acted


def test_each_online_episode_starts_from_the_explored_learner_not_the_last_episodes(tmp_path):
    import tissuerl
    from tissuerl.training import control

    method = Method(mode="rl", budget=60, explore_envs=2, candidates=100, horizon=2, online=True)
    cell = Study(("paper",), {"a": method}, targets=1, actions=3).cells()[0]
    controllers, _ = MODES["rl"](cell, tmp_path)
    make = controllers[""]
    env = tissuerl.make("paper", obs_source="state")
    planner, first = make(env, 0)
    assert planner.model is first.model  # the planner plans with the model that learns
    before = {k: v.clone() for k, v in first.model.state_dict().items()}
    held = len(first.buffers)
    control(env, planner, max_actions=3, learner=first, stop_on_success=False)
    _, second = make(env, 1)
    env.close()
    assert len(first.buffers) == held + 3 and len(second.buffers) == held
    moved = first.model.state_dict()
    assert any(not torch.equal(moved[k], before[k]) for k in before)
    assert all(torch.equal(second.model.state_dict()[k], before[k]) for k in before)
