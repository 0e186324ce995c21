"""The bench mode ``"sac"``: registered, validated, and a real cell with a tiny budget."""

from __future__ import annotations

import pytest

from tissuerl.bench import MODES, Method, Study, StudyConfigError, list_methods, run_cell
from tissuerl.bench.cli import main


def test_sac_is_a_mode_and_a_preset_the_cli_lists(capsys):
    assert "sac" in MODES and "sac" in list_methods()
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "sac" in out.split("modes:")[1].splitlines()[0]


@pytest.mark.parametrize(
    "kw, named",
    [({"planner": "cem"}, "planner"), ({"steps": (5.0,)}, "steps"),
     ({"candidates": 10, "horizon": 2}, "candidates, horizon"), ({"risk": 1.0}, "risk")],
)  # fmt: skip
def test_mpc_options_are_refused_for_sac(kw, named):
    """A policy acts: an MPC option given to a SAC method would be silently ignored."""
    with pytest.raises(StudyConfigError, match=f"mode 'sac' .*: {named} do not apply"):
        Method(mode="sac", **kw)
    Method(mode="rl", **kw)  # the same options are the MPC's own there


def test_sac_evaluates_each_snapshot():
    m = Method(mode="sac", budget=1000, snapshots=(0.1, 1.0))
    assert [(s, f) for s, f, _ in m.evaluations()] == [(" 10 %", 0.1), (" 100 %", 1.0)]


def test_a_sac_cell_trains_and_evaluates_its_snapshots():
    method = Method(mode="sac", budget=40, explore_envs=2, snapshots=(0.25, 1.0))
    study = Study(("paper",), {"sac": method}, targets=1, actions=3, stop_on_success=False)
    out = run_cell(study.cells()[0])
    assert out["status"] == "ok", out.get("traceback")
    learning = out["learning"]
    assert learning["actions"] == 40 and learning["updates"] == 0  # inside the warm-up
    assert learning["snapshot_actions"] == {"0.25": 10, "1": 40}
    assert set(out["evaluations"]) == {"sac 25 %", "sac 100 %"}
    for ep in out["evaluations"].values():
        assert len(ep["errors"]) == 1 and len(ep["errors"][0]) == 4  # run on: 3 actions
        assert ep["target_seeds"][0] >= study.target_seed
