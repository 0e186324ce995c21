"""Every script in ``examples/`` and ``benchmarks/`` as a user runs it: a subprocess with a tiny
budget (``mbrl_raven.py`` has its own file, the studies beyond the paper theirs:
``test_study_scripts.py``). A test checks what the script leaves behind (the files it writes
parse; the benchmark prints its figures as positive numbers), never a timing."""

from __future__ import annotations

import json
import math

import pytest
from script_runs import (
    TINY_MPC,
    cell_files,
    check_png,
    figure,
    printed_json,
    read_table,
    run,
)

from tissuerl.training.experiments import FRACTIONS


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


def test_bench_env3d(tmp_path):
    stdout = run("benchmarks/bench_env3d.py", ["--periods", "2", "--pairs", "1"], tmp_path)
    figure(r"^period, no pixels\s+NUMBER\s", stdout)  # ms per period
    assert figure(r"^period, no pixels\s+\S+\s+NUMBER$", stdout)  # x real time
    for row in ("physics step", "stereo pair \\(2 renders\\)", "stereo pair, fast look"):
        figure(rf"^{row}\s+NUMBER", stdout)
    assert figure(r"displacement from rest: NUMBER mm", stdout) > 1.0  # the moves move it


def test_bench_stereo(tmp_path):
    stdout = run("benchmarks/bench_stereo.py", ["--pairs", "10", "--repeats", "1"], tmp_path)
    figure(r"StereoTracker.update: median NUMBER ms / p90 NUMBER ms wall", stdout)
    figure(r"MarkerTracker.track \(one view, baseline\): median NUMBER", stdout)
    assert figure(r"pair / single-view frame: NUMBERx", stdout) > 1.0  # two views cost more
    # the drawn pairs are tracked, not only timed: the 3-D error stays sub-millimetre
    assert figure(r"3-D error over the run: mean NUMBER mm", stdout) < 0.5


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
    floors, and settled targets (no floor) seen through vision with occluding instruments.
    RL explores 40 actions, not the quick cards' 100: its exploration's resets (each one
    searching the unreachable task's floors) were a third of the test's time, and the card's
    paths are the same."""
    tasks = ["unreachable", "occlusion"]
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "tasks.md").write_text("# Tasks\n\n<!-- cards -->\nold\n<!-- /cards -->\nafter\n")
    args = [*tasks, "--quick", "--budget", "40"]
    args += ["--out", str(tmp_path / "cards"), "--docs", str(docs)]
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


def test_task_cards_quick_3d(tmp_path):
    """The cards' cheapest version on a 3-D task, on its own (it would add ~30 s to the quick
    run above): the card in millimetres, its success episodes from the held-out seed 9,600
    on, and a picture of both stereo views side by side."""
    from PIL import Image

    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "tasks.md").write_text("# Tasks\n\n<!-- cards -->\n<!-- /cards -->\n")
    args = ["tissue3d", "--quick", "--targets", "1", "--init-targets", "1", "--actions", "3"]
    args += ["--budget", "20", "--fit-transitions", "40", "--fit-steps", "5"]
    args += ["--out", str(tmp_path / "cards"), "--docs", str(docs)]
    stdout = run("benchmarks/task_cards.py", args, tmp_path, timeout=600)
    (c,) = json.loads((tmp_path / "cards" / "task_cards.json").read_text())["cards"]
    assert c["unit"] == "mm" and c["episode_seeds"] == [9600]
    assert 0 < c["initial"]["initial_error_mm2_quartiles"][1] < 500  # mm², not px²
    assert c["initial"]["travel_mm_median"] > 0
    for method in ("jacobian", "lfd", "rl"):
        assert len(c[method]["actions"]) == 1 and "final_error_mm2" in c[method]
    assert c["lfd"]["demo_source"] == "stereo videos"
    figure(r"^initial error mm²\s+median NUMBER", stdout)
    figure(r"^speed\s+NUMBER periods/s", stdout)
    assert (
        "| task | initial error mm² (median, quartiles) | travel mm"
        in (docs / "tasks.md").read_text()
    )
    picture = docs / "images" / "tasks" / "tissue3d.png"
    check_png(picture)
    width, height = Image.open(picture).size
    assert width > 2 * height  # two views side by side
