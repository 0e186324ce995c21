"""Every script in ``examples/`` and ``benchmarks/`` as a user runs it: a subprocess with a tiny
budget (``mbrl_raven.py`` has its own file). A test checks what the script leaves behind (the
files it writes parse; the benchmark prints its figures as positive numbers), never a timing."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tissuerl.training.experiments import FRACTIONS

ROOT = Path(__file__).resolve().parents[2]
TINY_MPC = ["--candidates", "100", "--horizon", "2", "--no-progress"]
NUMBER = r"([-+0-9.eE]+|nan|inf)"


def run(script: str, args: list[str], cwd: Path, timeout: float = 300) -> str:
    """Runs ``script`` from the repository root; returns its stdout, failing on a non-zero exit."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run(
        [sys.executable, str(ROOT / script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd,
    )
    assert proc.returncode == 0, f"{script} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    return proc.stdout


def figure(pattern: str, stdout: str, *, positive: bool = True) -> float:
    """The number that ``pattern`` (one ``NUMBER`` group) finds in ``stdout``: finite, > 0."""
    match = re.search(pattern.replace("NUMBER", NUMBER), stdout, re.MULTILINE)
    assert match, f"no line matching {pattern!r} in:\n{stdout}"
    value = float(match.group(1))
    assert math.isfinite(value) and (value > 0 if positive else value >= 0), match.group(0)
    return value


def printed_json(stdout: str) -> dict:
    """The JSON summary a figure script prints last (torchrl may log lines before it)."""
    text = "\n" + stdout
    return json.loads(text[text.index("\n{\n") :])


def check_png(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"


def read_table(path: Path, rows: int) -> tuple[list[str], list[list[float]]]:
    """Header and numeric rows of a CSV written by a figure script; all cells finite."""
    with open(path, newline="") as f:
        header, *body = list(csv.reader(f))
    assert header[0] == "action" and len(body) == rows
    values = [[float(x) for x in row] for row in body]
    assert all(len(v) == len(header) and all(map(math.isfinite, v)) for v in values)
    assert [v[0] for v in values] == list(range(rows))
    return header, values


def cell_files(study_dir: Path) -> dict[str, bytes]:
    """The cell results of a study directory, as bytes."""
    return {p.name: p.read_bytes() for p in sorted((study_dir / "cells").glob("*.json"))}


def test_fig7_step_size(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--budget", "60", "--explore-envs", "2", "--targets", "2", "--actions", "3"]
    args += [*TINY_MPC, "--out", str(out), "--study-dir", str(study), "--workers", "2"]
    stdout = run("examples/fig7_step_size.py", args, tmp_path)
    labels = ["step 5", "step 2", "variable"]
    check_png(out / "fig7_step_size.png")
    header, _ = read_table(out / "fig7_step_size.csv", rows=4)
    assert header[1:4] == [f"{k} mean" for k in labels] and len(header) == 1 + 3 + 3 * 2
    summary = json.loads((out / "fig7_step_size.json").read_text())
    assert summary == printed_json(stdout)
    assert set(summary["metrics"]) == set(labels) and summary["targets"] == 2
    assert summary["learn_s"] > 0
    for m in summary["metrics"].values():
        assert set(m) == {"actions_to_150", "steady_mean_px2", "steady_std_px2"}
        assert all(math.isfinite(x) and x >= 0 for x in m.values())
    cells = cell_files(study)
    assert list(cells) == ["paper__RL__seed0.json"]
    # resumed: the cell is read back, not recomputed, and the outputs are the same
    assert printed_json(run("examples/fig7_step_size.py", args, tmp_path)) == summary
    assert cell_files(study) == cells


def test_fig8_lfd_vs_rl(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--budget", "60", "--explore-envs", "1", "--targets", "2", "--actions", "3"]
    args += ["--num-demos", "1", "--pretrain-steps", "20"]
    args += [*TINY_MPC, "--out", str(out), "--study-dir", str(study), "--workers", "2"]
    stdout = run("examples/fig8_lfd_vs_rl.py", args, tmp_path)
    labels = ["LfD (1 demos)", *[f"RL {round(f * 100)} %" for f in FRACTIONS]]
    check_png(out / "fig8_lfd_vs_rl.png")
    header, _ = read_table(out / "fig8_lfd_vs_rl.csv", rows=4)
    assert header[1:] == [f"{k} median" for k in labels]
    summary = json.loads((out / "fig8_lfd_vs_rl.json").read_text())
    assert summary == printed_json(stdout)
    assert list(summary["results"]) == labels
    for r in summary["results"].values():
        assert r["of"] == 2 and 0 <= r["successes"] <= 2 and len(r["actions"]) == 2
        assert 0 < r["mean_actions"] <= 3 and r["wall_s"] > 0
    seeds = summary["target_seeds"]
    assert summary["demo_transitions"] > 0 and len(seeds) == 2 and 100 <= seeds[0] < seeds[1]
    cells = cell_files(study)
    assert len(cells) == 2
    # resumed: the cells are read back, not recomputed
    again = printed_json(run("examples/fig8_lfd_vs_rl.py", args, tmp_path))
    assert again["results"] == summary["results"] and cell_files(study) == cells


def test_bench_env(tmp_path):
    stdout = run("benchmarks/bench_env.py", ["--steps", "2", "--task", "unreachable"], tmp_path)
    for obs in ("state", "pixels", "task unreachable"):
        figure(rf"^{obs}\s+NUMBER\s", stdout)  # ms/step
        figure(rf"^{obs}\s+\S+\s+NUMBER$", stdout)  # x real time
    figure(r"one by one :\s+NUMBER ms", stdout)
    figure(r"2 threads  :\s+NUMBER ms", stdout)
    figure(r"batched speed-up\s+:\s+NUMBERx", stdout)


def test_bench_study(tmp_path):
    stdout = run("benchmarks/bench_study.py", ["--quick"], tmp_path)
    for workers in (1, 2):
        figure(rf"{workers} worker\(s\): Ray started in NUMBER s, 2 cells in NUMBER s", stdout)
    figure(r"2 workers are NUMBERx faster", stdout)
    figure(r"overhead: NUMBER ms per idle cell", stdout)
    peak = figure(r"memory: 10 cells .* driver peak RSS NUMBER MiB", stdout)
    assert peak < 1024


def test_bench_planners(tmp_path):
    args = ["--threads", "1", "--repeats", "1", "--torchrl-repeats", "1"]
    stdout = run("benchmarks/bench_planners.py", args, tmp_path)
    for n, h in [(10_000, 12), (5_000, 5)]:
        figure(rf"RandomShooting N=\s*{n} H=\s*{h}: median\s+NUMBER ms", stdout)
        figure(rf"CEMPlanner\(optim_steps=1\) N=\s*{n} H=\s*{h}: median\s+NUMBER ms", stdout)
        figure(rf"CEMPlanner.* N=\s*{n} H=\s*{h}:.*RandomShooting is\s+NUMBERx faster", stdout)
    figure(r"memory added by RandomShooting: NUMBER MB", stdout, positive=False)


@pytest.mark.parametrize("source", [["--frames", "3"], ["--env", "2"]], ids=["synthetic", "env"])
def test_bench_tracking(source, tmp_path):
    stdout = run("benchmarks/bench_tracking.py", [*source, "--repeats", "1"], tmp_path)
    assert f"frames: {source[1]} " in stdout
    figure(r"MarkerTracker.track: median NUMBER ms wall, \S+ ms CPU", stdout)
    figure(r"full-frame search alone .*: median NUMBER ms wall", stdout)
    figure(r"max tissue error over the run: NUMBER px", stdout, positive=False)


def test_task_cards_quick(tmp_path):
    """The cards' cheap version on two tasks that exercise its paths: per-point targets with
    floors, and settled targets (no floor) seen through vision with occluding instruments."""
    tasks = ["unreachable", "occlusion"]
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "tasks.md").write_text("# Tasks\n\n<!-- cards -->\nold\n<!-- /cards -->\nafter\n")
    args = [*tasks, "--quick", "--out", str(tmp_path / "cards"), "--docs", str(docs)]
    stdout = run("benchmarks/task_cards.py", args, tmp_path, timeout=600)
    cards = json.loads((tmp_path / "cards" / "task_cards.json").read_text())["cards"]
    assert [c["task"] for c in cards] == tasks
    for c in cards:
        assert c["initial"]["initial_error_px2_quartiles"][1] > 0
        assert c["initial"]["travel_px_median"] > 0
        assert len(c["episode_seeds"]) == 2 and min(c["episode_seeds"]) >= 9000
        for method in ("jacobian", "lfd", "rl"):
            m = c[method]
            assert 0.0 <= m["success"] <= 1.0 and len(m["actions"]) == 2
            assert all(-1 <= a <= 8 for a in m["actions"])
        assert c["nonlinearity"]["r2_linear"] <= 1.0 and c["speed"]["x_real_time"] > 0
        figure(rf"^== {c['task']}: .*\n(?:.*\n)*?speed\s+NUMBER periods/s", stdout)
    unreachable = cards[0]["initial"]["floor_px2_quartiles"]
    assert unreachable[1] > 0 and cards[1]["initial"]["floor_px2_quartiles"] == [0.0] * 3
    text = (docs / "tasks.md").read_text()
    assert "old" not in text and text.endswith("<!-- /cards -->\nafter\n")
    assert "| `unreachable` |" in text
    for name in tasks:
        check_png(docs / "images" / "tasks" / f"{name}.png")


def test_uncertainty_mpc(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--budget", "60", "--explore-envs", "1", "--targets", "1", "--actions", "2"]
    args += ["--num-demos", "1", "--pretrain-steps", "20", "--members", "2", "--tasks", "paper"]
    args += [*TINY_MPC, "--out", str(out), "--study-dir", str(study), "--workers", "2"]
    stdout = run("examples/uncertainty_mpc.py", args, tmp_path)
    kinds = ["1 model", "mean of 2", "members", "members, risk 1"]
    labels = [f"{m}, {k}" for m in ("LfD", "RL 60") for k in kinds] + ["RL 60, seek, risk 1"]
    markdown = (out / "report.md").read_text()
    assert markdown.strip() in stdout
    for label in labels:
        assert f"| {label} |" in markdown, label
    with open(out / "report.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == labels
    for name in ("error_curves.png", "success_vs_budget.png"):
        check_png(out / name)
    assert len(cell_files(study)) == len(labels)


def test_camera_shift_lfd(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--targets", "1", "--actions", "2", "--num-demos", "1", "--pretrain-steps", "20"]
    args += ["--check-states", "2", *TINY_MPC, "--out", str(out), "--study-dir", str(study)]
    stdout = run("examples/camera_shift_lfd.py", [*args, "--workers", "2"], tmp_path)
    labels = ["LfD, as recorded", "LfD, through a homography", "LfD, recorded by this camera",
              "Jacobian servo"]  # fmt: skip
    markdown = (out / "report.md").read_text()
    assert markdown.strip() in stdout
    for label in labels:
        assert f"| {label} |" in markdown, label
    check = json.loads((out / "homography.json").read_text())
    assert check["states"] == 2 and 0 <= check["mean_px"] <= check["max_px"] < 1.0
    assert re.search(rf"homography over 2 settled states: mean {NUMBER} px", stdout)
    for name in ("error_curves.png", "success_vs_budget.png"):
        check_png(out / name)
    assert len(cell_files(study)) == len(labels)


def test_occlusion_mpc(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--targets", "1", "--actions", "3", "--num-demos", "1", "--pretrain-steps", "20"]
    args += ["--weights", "0.5", *TINY_MPC, "--out", str(out), "--study-dir", str(study)]
    stdout = run("examples/occlusion_mpc.py", [*args, "--workers", "2"], tmp_path)
    markdown = (out / "report.md").read_text()
    assert markdown.strip() in stdout
    assert "| hidden marker-frames (episodes) | swapped frames | worst tracking px |" in markdown
    for label in ("LfD, without the term", "LfD, occlusion term 0.5"):
        # a row per method, with the tracking audit's three columns filled
        assert re.search(
            rf"\| {label} \|(?: [^|]+ \|){{4}} \d+ \(\d\) \| \d+ \| {NUMBER} \|", markdown
        )
    cells = [json.loads(b) for b in cell_files(study).values()]
    assert sorted(c["cell"]["method"]["occlusion"] for c in cells) == [0.0, 0.5]
    for c in cells:  # one episode of up to 3 actions, audited from its reset on
        (episodes,) = c["evaluations"].values()
        (tracking,) = episodes["tracking"]
        assert 2 <= tracking["frames"] <= 4 and tracking["swapped"] == 0
    for name in ("error_curves.png", "success_vs_budget.png"):
        check_png(out / name)


def test_online_adaptation(tmp_path):
    out, study = tmp_path / "out", tmp_path / "study"
    args = ["--budget", "40", "--explore-envs", "2", "--targets", "1", "--actions", "3"]
    args += [*TINY_MPC, "--out", str(out), "--study-dir", str(study), "--workers", "2"]
    stdout = run("examples/online_adaptation.py", args, tmp_path)
    markdown = (out / "report.md").read_text()
    assert markdown.strip() in stdout
    for label in ("RL, fixed model", "RL, learning online", "Jacobian servo"):
        assert f"| `heterogeneous` | {label} |" in markdown, label
    cells = [json.loads(b) for b in cell_files(study).values()]
    assert sorted(str(c["cell"]["method"]["online"]) for c in cells) == ["None", "None", "True"]
    for name in ("error_curves.png", "success_vs_budget.png"):
        check_png(out / name)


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
