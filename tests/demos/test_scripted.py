"""The scripted demonstrator: operator-like, seeded, covering the workspace, reducing the error."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from tissuerl.demos import (
    Demonstration,
    ScriptedConfig,
    ScriptedOperator,
    load_demonstrations,
    spread_goals,
)
from tissuerl.demos.inspect import error_over_time
from tissuerl.envs import TissueConfig, TissueTask


@pytest.fixture(scope="module")
def task():
    return TissueTask(TissueConfig())


def test_spread_goals_are_seeded_inside_the_workspace_and_spread(task):
    a = spread_goals(task, 3, np.random.default_rng(0))
    b = spread_goals(task, 3, np.random.default_rng(0))
    c = spread_goals(task, 3, np.random.default_rng(1))
    for (s1, g1), (s2, g2) in zip(a, b, strict=True):
        assert np.array_equal(s1, s2) and np.array_equal(g1, g2)
    assert not np.allclose(a[0][1], c[0][1])
    ws = task.workspace_px
    centre = ws.mean(axis=1)
    directions = []
    for start, goal in a:
        assert np.all(goal >= ws[:, 0]) and np.all(goal <= ws[:, 1])
        assert np.all(start >= ws[:, 0]) and np.all(start <= ws[:, 1])
        # Each arm travels across its square, through the centre region.
        assert np.all(np.linalg.norm(goal - start, axis=1) > 40)
        d = goal[0] - centre[0]
        directions.append(np.arctan2(d[1], d[0]))
    gaps = np.diff(np.sort(np.mod(directions, 2 * np.pi)))
    assert gaps.min() > np.pi / 3  # three demonstrations in three different directions


def test_spread_goals_take_a_workspace_array(task):
    from_task = spread_goals(task, 3, np.random.default_rng(4))
    from_array = spread_goals(np.asarray(task.workspace_px), 3, np.random.default_rng(4))
    for (s1, g1), (s2, g2) in zip(from_task, from_array, strict=True):
        assert np.array_equal(s1, s2) and np.array_equal(g1, g2)


def _legacy_operator(cfg, rng, wanted):
    """The demonstrator's loop before ScriptedOperator: the published demos depend on its draws."""
    speed, pause, out = rng.uniform(*cfg.speed_px), 0, []
    for w in wanted:
        if pause == 0 and rng.random() < cfg.hesitate_prob:
            pause = int(rng.integers(cfg.hesitate_steps[0], cfg.hesitate_steps[1] + 1))
        if pause > 0:
            move = np.zeros((len(w), 2))
            pause -= 1
        else:
            lo, hi = cfg.speed_px
            speed = float(np.clip(speed + rng.normal(0, cfg.speed_drift * (hi - lo)), lo, hi))
            norm = np.linalg.norm(w, axis=1, keepdims=True)
            move = w * np.minimum(1.0, speed / np.maximum(norm, 1e-9))
            move = move + rng.normal(0.0, cfg.tremor_px, move.shape)
        out.append(move)
    return np.stack(out)


def test_operator_draws_exactly_as_the_demonstrator_did():
    cfg = ScriptedConfig(hesitate_prob=0.3)
    wanted = np.random.default_rng(9).normal(0, 6, (60, 2, 2))
    operator = ScriptedOperator(cfg, np.random.default_rng(3))
    operator.start()
    moves = np.stack([operator.move(w) for w in wanted])
    np.testing.assert_array_equal(moves, _legacy_operator(cfg, np.random.default_rng(3), wanted))
    still = (moves == 0).all(axis=(1, 2))
    assert 0 < still.sum() < len(moves)  # hesitations, and moves
    # each move is at most the fastest preferred speed plus tremor
    assert np.linalg.norm(moves, axis=-1).max() < cfg.speed_px[1] + 5 * cfg.tremor_px


def test_scripted_config_validates():
    with pytest.raises(ValueError, match="speed_px"):
        ScriptedConfig(speed_px=(3.0, 1.0))
    with pytest.raises(ValueError, match="min_steps"):
        ScriptedConfig(min_steps=50, max_steps=10)


def test_the_short_demonstration_reduces_the_error(scripted):
    truth = scripted.truth
    error = ((truth["next", "tissue_px"] - truth["target_px"]) ** 2).sum((-2, -1))
    start = ((truth["tissue_px"][0] - truth["target_px"][0]) ** 2).sum()
    assert error[-1] < 0.5 * start
    # Hesitations: some commanded moves are exactly zero, the others are not.
    still = (scripted.commanded.abs().sum((-2, -1)) == 0).sum().item()
    assert 0 < still < len(scripted.commanded)
    curve = error_over_time(scripted.demonstration.path)
    np.testing.assert_allclose(curve.error_px2[1:], error.numpy(), rtol=0.05, atol=2.0)


@pytest.mark.slow
def test_three_demonstrations_with_one_command(tmp_path):
    """The command a user runs: three demonstrations of 40-120 steps reaching near success."""
    out = tmp_path / "demos"
    proc = subprocess.run(
        [sys.executable, "-m", "tissuerl.demos.cli", "record", str(out), "--seed", "0"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    print(proc.stdout)
    paths = sorted(out.glob("*.mkv"))
    assert [p.name for p in paths] == ["demo_000.mkv", "demo_001.mkv", "demo_002.mkv"]
    success = TissueConfig().success_px2
    targets = []
    for p in paths:
        demo = Demonstration(p)
        steps = demo.metadata.num_frames - 1
        assert 40 <= steps <= 120
        curve = error_over_time(p)
        assert curve.error_px2[0] > 5 * success
        assert curve.error_px2[-1] < 2 * success
        targets.append(np.asarray(demo.metadata.targets))
    for a, b in [(0, 1), (1, 2), (0, 2)]:
        assert np.abs(targets[a] - targets[b]).max() > 5
    summary = load_demonstrations(paths, progress=False, verbose=False)
    assert summary.kept == sum(Demonstration(p).metadata.num_frames - 1 for p in paths)


def test_explicit_target_sets_are_recorded_in_the_sidecars(tmp_path, task):
    from tissuerl.demos import record_scripted_demos

    target = task.rest_tissue_px + np.array([[4.0, -3.0]] * task.config.num_points)
    paths = record_scripted_demos(
        tmp_path,
        seed=5,
        targets=[target],
        scripted=ScriptedConfig(min_steps=3, max_steps=3),
        prefix="given",
    )
    assert [p.name for p in paths] == ["given_000.mkv"]
    meta = Demonstration(paths[0]).metadata
    np.testing.assert_allclose(meta.targets, target)
    assert meta.num_frames == 4 and meta.source == "scripted-sim"
    assert meta.extra["seed"] == 5 and meta.extra["demonstrator"]["max_steps"] == 3
    assert set(meta.layout) == {"tissue", "robot"}


@pytest.mark.slow
def test_record_takes_a_task_and_its_demonstration_camera(tmp_path):
    """``--task large`` records the close-up camera's view; ``--task camera`` records with
    the paper's camera (its default demonstrations come from another pose than its own)."""
    layouts = {}
    for task in ("paper", "large", "camera"):
        out = tmp_path / task
        cmd = [sys.executable, "-m", "tissuerl.demos.cli", "record", str(out), "--num", "1",
               "--task", task]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr
        layouts[task] = np.asarray(Demonstration(out / "demo_000.mkv").metadata.layout["tissue"])
        # the closer camera's larger discs are still tracked (the sidecar's area limits scale)
        summary = load_demonstrations([out / "demo_000.mkv"], progress=False, verbose=False)
        assert summary.kept > 30, (task, summary)
    assert np.abs(layouts["large"] - layouts["paper"]).max() > 20.0
    np.testing.assert_allclose(layouts["camera"], layouts["paper"], atol=0.5)
