"""The occlusion and online-adaptation study scripts, run with tiny budgets: each about two
minutes, so they sit in a file of their own, which xdist's ``--dist loadfile`` gives to
whichever worker is free (beside ``test_study_scripts.py``'s three)."""

from __future__ import annotations

import json
import re

from script_runs import NUMBER, TINY_MPC, cell_files, check_report, run


def test_occlusion_mpc(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--targets", "1", "--actions", "3", "--num-demos", "1", "--pretrain-steps", "20"]
    args += ["--weights", "0.5", *TINY_MPC, "--out", str(out), "--study-dir", str(study)]
    stdout = run("examples/occlusion_mpc.py", [*args, "--workers", "2"], tmp_path)
    labels = ["LfD, without the term", "LfD, occlusion term 0.5"]
    markdown = check_report(out, stdout, labels, study)
    assert "| hidden marker-frames (episodes) | swapped frames | worst tracking px |" in markdown
    for label in labels:  # each row has the tracking audit's three columns filled
        assert re.search(
            rf"\| {label} \|(?: [^|]+ \|){{4}} \d+ \(\d\) \| \d+ \| {NUMBER} \|", markdown
        )
    cells = [json.loads(b) for b in cell_files(study).values()]
    assert sorted(c["cell"]["method"]["occlusion"] for c in cells) == [0.0, 0.5]
    for c in cells:  # one episode of up to 3 actions, audited from its reset on
        (episodes,) = c["evaluations"].values()
        (tracking,) = episodes["tracking"]
        assert 2 <= tracking["frames"] <= 4 and tracking["swapped"] == 0


def test_online_adaptation(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--budget", "40", "--explore-envs", "2", "--targets", "1", "--actions", "3"]
    args += [*TINY_MPC, "--out", str(out), "--study-dir", str(study), "--workers", "2"]
    stdout = run("examples/online_adaptation.py", args, tmp_path)
    labels = ["RL, fixed model", "RL, learning online", "Jacobian servo"]
    markdown = check_report(out, stdout, labels, study)
    assert all(f"| `heterogeneous` | {label} |" in markdown for label in labels)
    cells = [json.loads(b) for b in cell_files(study).values()]
    assert sorted(str(c["cell"]["method"]["online"]) for c in cells) == ["None", "None", "True"]
