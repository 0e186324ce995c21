"""A study's grid, its method specs and config files: plain data, checked before anything runs."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tissuerl.bench import (
    METHODS,
    Method,
    Study,
    StudyConfigError,
    UnknownMethodError,
    parse_method,
)


def test_method_spec_changes_a_preset_and_labels_it():
    """``PRESET:KEY=VALUE`` changes only the named options; ``LABEL=`` names the row."""
    label, m = parse_method("rl:planner=cem,budget=1000,online=false")
    assert label == "rl:planner=cem,budget=1000,online=false"
    assert (m.mode, m.planner, m.budget, m.online) == ("rl", "cem", 1000, False)
    assert m.candidates == METHODS.get("rl").candidates
    label, m = parse_method("fig7=rl:steps=5;2;variable,snapshots=0.5;1")
    assert label == "fig7" and m.steps == (5, 2, "variable") and m.snapshots == (0.5, 1)
    assert parse_method("servo=jacobian") == ("servo", METHODS.get("jacobian"))
    _, m = parse_method("rl-pets:members=3,risk=1.5,explore_risk=-1")
    assert (m.mode, m.planner, m.members, m.risk, m.explore_risk) == ("rl", "pets", 3, 1.5, -1)
    assert parse_method("lfd:demo_map=homography")[1].demo_map == "homography"


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("nosuch", "no method named 'nosuch'.*jacobian"),
        ("rl:budgt=10", r"unknown method options \['budgt'\]"),
        ("rl:budget", "not KEY=VALUE"),
        ("rl:budget=0", ">= 1"),
        ("rl:steps=fast", "'variable', 'robot' or pixels"),
        ("rl:snapshots=1.5", r"fractions in \(0, 1\]"),
        ("lfd-pets:members=-1", "members >= 0"),
        ("lfd:occlusion=-0.5", "occlusion, members >= 0"),
        ("lfd:demo_map=affine", r"demo_map is one of \('none', 'homography'\)"),
    ],
)
def test_bad_method_specs_say_what_is_wrong(spec, match):
    with pytest.raises((StudyConfigError, UnknownMethodError), match=match):
        parse_method(spec)


def test_evaluations_one_per_snapshot_and_step():
    """RL evaluates every snapshot with every step rule, labelled so; other modes ignore
    snapshots (they have no exploration budget to take fractions of)."""
    m = Method(mode="rl", snapshots=(0.2, 1.0), steps=(5.0, "variable"))
    assert [s for s, _, _ in m.evaluations()] == [
        " 20 %, step 5",
        " 20 %, variable",
        " 100 %, step 5",
        " 100 %, variable",
    ]
    assert [f for _, f, _ in m.evaluations()] == [0.2, 0.2, 1.0, 1.0]
    assert Method(mode="lfd", snapshots=(0.2, 1.0)).evaluations() == [("", 1.0, "variable")]
    assert [s for s, _, _ in Method(steps=(2, "robot")).evaluations()] == [" step 2", " robot"]


def test_cells_are_the_grid_task_major():
    s = Study(("paper", "surface"), {"a": Method(), "b": Method(mode="lfd")}, seeds=(0, 1))
    keys = [c.key for c in s.cells()]
    assert len(keys) == 8 and len(set(keys)) == 8
    assert keys[:4] == ["paper__a__seed0", "paper__a__seed1", "paper__b__seed0", "paper__b__seed1"]


@given(st.lists(st.text(min_size=1, max_size=12), min_size=1, max_size=5, unique=True))
def test_cell_keys_are_file_names_or_the_study_refuses(labels):
    """Any labels give file-safe keys; labels a file name cannot tell apart are refused
    rather than letting two cells overwrite one file."""
    methods = {label: Method() for label in labels}
    try:
        study = Study(("paper",), methods)
    except StudyConfigError as exc:
        assert "clashing" in str(exc)
        return
    keys = [c.key for c in study.cells()]
    assert len(set(keys)) == len(keys)
    assert all("/" not in k and not k.startswith(".") and k.isascii() for k in keys)


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"tasks": ()}, "at least one task"),
        ({"tasks": ("paper", "paper")}, "tasks repeat"),
        ({"seeds": (1, 1)}, "seeds repeat"),
        ({"targets": 0}, ">= 1"),
    ],
)
def test_bad_grids_are_refused(fields, match):
    with pytest.raises(StudyConfigError, match=match):
        Study(**{"tasks": ("paper",), "methods": {"rl": Method()}, **fields})


def test_config_file_round_trip(tmp_path):
    """A TOML file names presets, changes their options or defines a method whole; the
    study it gives survives ``to_dict`` / ``from_dict`` (what ``study.json`` holds)."""
    path = tmp_path / "cmp.toml"
    path.write_text(
        'tasks = ["paper", "surface"]\nseeds = [0, 1, 2]\ntargets = 5\n'
        "[methods]\njacobian = {}\n"
        'rl-cem = { preset = "rl", planner = "cem", budget = 2000, steps = [5, "variable"] }\n'
        'mine = { mode = "lfd", demos = 2 }\n'
    )
    study = Study.from_toml(path)
    assert study.name == "cmp" and study.seeds == (0, 1, 2) and study.targets == 5
    assert study.methods["jacobian"] == METHODS.get("jacobian")
    assert study.methods["rl-cem"] == Method(planner="cem", budget=2000, steps=(5, "variable"))
    assert study.methods["mine"] == Method(mode="lfd", demos=2)
    assert Study.from_dict(study.to_dict()) == study
    path.write_text('tasks = ["paper"]\ncolour = "red"\n[methods]\nrl = {}\n')
    with pytest.raises(StudyConfigError, match="unknown study settings"):
        Study.from_toml(path)
    path.write_text("tasks = [")
    with pytest.raises(StudyConfigError, match="cmp.toml"):
        Study.from_toml(path)


def test_flags_override_the_config_file(tmp_path):
    """``tissuerl-bench run FILE --seeds ...`` keeps the file's methods and settings and
    replaces only what the flags give; a file without tasks is refused by name."""
    from tissuerl.bench.cli import _study, parser

    path = tmp_path / "s.toml"
    path.write_text('tasks = ["surface"]\nseeds = [3]\ntargets = 2\n[methods]\nidle = {}\n')
    args = parser().parse_args(["run", str(path), "--seeds", "1", "2", "--out", "x"])
    study = _study(args)
    assert (study.tasks, study.seeds, study.targets, study.name) == (("surface",), (1, 2), 2, "s")
    assert list(study.methods) == ["idle"]
    args = parser().parse_args(["run", str(path), "--methods", "jacobian", "--out", "x"])
    assert list(_study(args).methods) == ["jacobian"]
    path.write_text("seeds = [1]\n")
    with pytest.raises(StudyConfigError, match="needs its tasks"):
        Study.from_toml(path)
