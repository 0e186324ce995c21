"""The study scripts beyond the paper (issue 15) as a user runs them, with a tiny budget: the
report each writes, its methods' rows, its cells (a file of its own so that pytest-xdist runs
it beside ``test_scripts.py``)."""

from __future__ import annotations

import csv
import json
import re

from script_runs import NUMBER, TINY_MPC, cell_files, check_png, check_report, run


def test_uncertainty_mpc(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--budget", "60", "--explore-envs", "1", "--targets", "1", "--actions", "2"]
    args += ["--num-demos", "1", "--pretrain-steps", "20", "--members", "2", "--tasks", "paper"]
    args += [*TINY_MPC, "--out", str(out), "--study-dir", str(study), "--workers", "2"]
    stdout = run("examples/uncertainty_mpc.py", args, tmp_path)
    kinds = ["1 model", "mean of 2", "members", "members, risk 1"]
    labels = [f"{m}, {k}" for m in ("LfD", "RL 60") for k in kinds] + ["RL 60, seek, risk 1"]
    check_report(out, stdout, labels, study)
    with open(out / "report.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == labels


def test_camera_shift_lfd(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--targets", "1", "--actions", "2", "--num-demos", "1", "--pretrain-steps", "20"]
    args += ["--check-states", "2", *TINY_MPC, "--out", str(out), "--study-dir", str(study)]
    stdout = run("examples/camera_shift_lfd.py", [*args, "--workers", "2"], tmp_path)
    labels = ["LfD, as recorded", "LfD, through a homography", "LfD, recorded by this camera",
              "Jacobian servo"]  # fmt: skip
    check_report(out, stdout, labels, study)
    check = json.loads((out / "homography.json").read_text())
    assert check["states"] == 2 and 0 <= check["mean_px"] <= check["max_px"] < 1.0
    assert re.search(rf"homography over 2 settled states: mean {NUMBER} px", stdout)


def test_sample_efficiency(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--tasks", "paper", "--targets", "1", "--actions", "3", "--explore-envs", "2"]
    args += ["--rl-budget", "60", "--rl-snapshots", "0.5,1", "--sac-budget", "40"]
    args += ["--sac-snapshots", "0.25,1", "--demos", "1", "--pretrain-steps", "20"]
    args += [*TINY_MPC, "--out", str(out), "--study-dir", str(study), "--workers", "2"]
    stdout = run("examples/sample_efficiency.py", args, tmp_path)
    check_png(out / "success_vs_actions.png")
    table = (out / "sample_efficiency.md").read_text()
    assert table.strip() in stdout
    labels = ["MBRL", "LfD, 1 demos", "SAC"]  # MBRL, LfD, SAC, whatever the cells' order
    for label in labels:
        assert f"| `paper` | {label} |" in table, label
    results = json.loads((out / "sample_efficiency.json").read_text())["results"]
    assert [r["method"] for r in results] == labels
    points = {r["method"]: [x for x, _ in r["points"]] for r in results}
    assert points["MBRL"] == [30, 60] and points["SAC"] == [10, 40]
    demo = points["LfD, 1 demos"][0]
    assert demo > 10 and points["LfD, 1 demos"] == [demo, demo + 1, demo + 2, demo + 3]
    for r in results:
        assert all(0.0 <= s <= 1.0 for _, s in r["points"]) and r["episodes"] == 1
        reach = r["goal"]["actions"]
        assert reach is None or reach in points[r["method"]]
    with open(out / "sample_efficiency.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 2 + 4 + 2
    assert (out / "report.md").exists() and len(cell_files(study)) == 3
    cells = cell_files(study)
    run("examples/sample_efficiency.py", args, tmp_path)  # resumed: read back, not recomputed
    assert cell_files(study) == cells
