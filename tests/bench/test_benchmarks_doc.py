"""docs/benchmarks.md says what the code does: its config file parses to the study it
describes, and every flag and preset it names exists."""

from __future__ import annotations

import re
from pathlib import Path

from tissuerl.bench import METHODS, Study, list_methods
from tissuerl.bench.cli import parser

DOC = Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md"


def test_the_config_file_shown_is_a_study(tmp_path):
    block = re.search(r"```toml\n(.*?)```", DOC.read_text(), re.S).group(1)
    (tmp_path / "study.toml").write_text(block)
    study = Study.from_toml(tmp_path / "study.toml")
    assert study.tasks == ("paper", "surface", "viscoelastic") and study.seeds == (0, 1, 2)
    assert study.methods["jacobian"] == METHODS.get("jacobian")
    assert (study.methods["rl-cem"].planner, study.methods["rl-cem"].budget) == ("cem", 2000)
    assert (study.methods["mine"].mode, study.methods["mine"].demos) == ("lfd", 5)


def test_flags_and_presets_named_exist():
    text = DOC.read_text()
    run = parser()._subparsers._group_actions[0].choices["run"]
    flags = {s for a in run._actions for s in a.option_strings}
    named = set(re.findall(r"`(--[a-z-]+)`", text))
    assert named and named <= flags, named - flags
    table = text.split("The presets:")[1].split("Options change")[0]
    presets = {p for row in re.findall(r"^\| (`[^|]+)\|", table, re.M)
               for p in re.findall(r"`([a-z-]+)`", row)}  # fmt: skip
    assert presets == set(list_methods())
