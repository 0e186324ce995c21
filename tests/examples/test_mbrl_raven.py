"""examples/mbrl_raven.py as a user runs it: a subprocess with a tiny budget."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from tissuerl.data import MixedReplayBuffer, make_buffer

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "mbrl_raven.py"
TINY = [
    "--candidates", "200", "--horizon", "3", "--max-actions", "4", "--no-progress",
    "--threads", "1", "--seed", "1",
]  # fmt: skip
RL = ["--mode", "rl", "--budget", "120", "--checkpoint-every", "60"]


def run(args: list[str], timeout: float = 420) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run(
        [sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout,
        env=env,
    )  # fmt: skip


def in_process():
    """The script as a module, so that a test calls its ``main`` in this process."""
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        import mbrl_raven
    finally:
        sys.path.remove(str(SCRIPT.parent))
    return mbrl_raven


def buffers(state: dict) -> MixedReplayBuffer:
    out = MixedReplayBuffer(make_buffer(1000), make_buffer(1000))
    out.load_state_dict(state)
    return out


def check_summary(out: Path, max_actions: int) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    assert isinstance(summary["success"], bool)
    assert isinstance(summary["actions"], int) and 0 <= summary["actions"] <= max_actions
    assert math.isfinite(summary["final_error_px2"]) and summary["final_error_px2"] >= 0
    assert summary["wall_s"] > 0
    assert summary["success"] == (summary["final_error_px2"] < 50.0)
    assert (out / "error.png").read_bytes()[:4] == b"\x89PNG"
    table = (out / "logs" / "control.csv").read_text().splitlines()
    assert table[0].startswith("action,") and len(table) == summary["actions"] + 1
    return summary


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rl_full")
    proc = run([*RL, *TINY, "--out", str(out)])
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_rl_run_writes_summary_logs_plot_and_video(uninterrupted):
    summary = check_summary(uninterrupted, 4)
    assert summary["mode"] == "rl" and summary["exploration_actions"] == 120
    assert (uninterrupted / "run.mp4").stat().st_size > 1000
    scalars = uninterrupted / "logs" / "explore" / "scalars"
    assert {p.stem for p in scalars.glob("*.csv")} >= {"error_px2", "epsilon", "h_star", "loss"}
    assert len((scalars / "epsilon.csv").read_text().splitlines()) == 120


def test_killed_and_resumed_run_continues_the_same_counters_and_buffers(uninterrupted, tmp_path):
    out = tmp_path / "rl_killed"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.Popen(
        [sys.executable, str(SCRIPT), *RL, *TINY, "--no-video", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300
        while not (out / "checkpoint.pt").exists():
            assert proc.poll() is None, "the run ended before its first checkpoint"
            assert time.monotonic() < deadline, "no checkpoint within 300 s"
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert not (out / "summary.json").exists(), "killed too late: the run had finished"
    at_kill = torch.load(out / "checkpoint.pt", weights_only=False)
    assert at_kill["actions"] == 60
    proc = run([*RL, *TINY, "--no-video", "--out", str(out), "--resume"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resumed at action 60" in proc.stderr
    check_summary(out, 4)
    full = torch.load(uninterrupted / "checkpoint.pt", weights_only=False)["state"]["learner"]
    resumed = torch.load(out / "checkpoint.pt", weights_only=False)["state"]["learner"]
    assert resumed["actions"] == full["actions"] == 120
    assert resumed["train_steps"] == full["train_steps"]
    a, b = buffers(full["buffers"]).explore, buffers(resumed["buffers"]).explore
    assert len(a) == len(b) == 120
    assert (a[:60] == b[:60]).all()  # identical up to the checkpoint
    steps = [
        int(x.split(",")[0])
        for x in (out / "logs" / "explore" / "scalars" / "error_px2.csv").read_text().split()
    ]
    assert steps == list(range(1, 121))  # the log continues without gaps or repeats


@pytest.mark.slow
def test_default_lfd_mode_with_given_demonstrations(scripted_demos, tmp_path):
    out = tmp_path / "lfd"
    demos = scripted_demos[0].parent
    proc = run(["--demos", str(demos), "--pretrain-steps", "300", *TINY, "--out", str(out)])
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = check_summary(out, 4)
    assert summary["mode"] == "lfd" and summary["demo_transitions"] > 50


@pytest.mark.parametrize("planner", ["cem", "jacobian"])
def test_other_planners_run_in_process(planner, tmp_path):
    mbrl_raven = in_process()
    out = tmp_path / planner
    summary = mbrl_raven.main(
        [*RL, "--budget", "30", *TINY, "--planner", planner, "--no-video", "--out", str(out)]
    )
    assert summary["planner"] == planner
    assert ("exploration_actions" in summary) == (planner != "jacobian")  # jacobian: model-free
    check_summary(out, 4)


def test_pets_explores_seeking_disagreement_and_plans_risk_averse(tmp_path):
    """``--planner pets``: an ensemble of ``--members`` models is learnt, explored with
    ``--explore-risk`` and planned over with ``--risk``; the summary says which."""
    mbrl_raven = in_process()
    out = tmp_path / "pets"
    args = [*RL, "--budget", "30", *TINY, "--planner", "pets", "--members", "3", "--risk", "1"]
    summary = mbrl_raven.main([*args, "--explore-risk", "-1", "--no-video", "--out", str(out)])
    assert (summary["planner"], summary["members"], summary["risk"]) == ("pets", 3, 1.0)
    assert summary["explore_risk"] == -1.0 and summary["exploration_actions"] == 30
    state = torch.load(out / "checkpoint.pt", weights_only=False)
    assert any(k.startswith("members.2.") for k in state["state"]["learner"]["model"])
    check_summary(out, 4)
    with pytest.raises(ValueError, match="no risk term"):
        mbrl_raven.main([*RL, *TINY, "--risk", "1", "--no-video", "--out", str(tmp_path / "r")])


@pytest.mark.parametrize(
    ("task", "mode"),
    [("unreachable", "lfd"), ("surface", "rl")],
    ids=["unreachable-lfd", "surface-rl"],
)
def test_a_named_task_in_both_modes(task, mode, tmp_path):
    """``--task``: the summary judges success against the task's own (floor-raised) threshold,
    and LfD records its demonstrations on the task's tissue."""
    mbrl_raven = in_process()
    out = tmp_path / task
    extra = ["--num-demos", "1", "--pretrain-steps", "30"] if mode == "lfd" else RL[2:]
    summary = mbrl_raven.main(
        ["--task", task, "--mode", mode, *extra, *TINY, "--obs", "state", "--no-video",
         "--budget", "30", "--out", str(out)]
    )  # fmt: skip
    assert summary["task"] == task and summary["mode"] == mode
    floor = summary["target_floor_px2"]
    assert (floor > 0) == (task == "unreachable")
    assert summary["success_px2"] == pytest.approx(50.0 + floor)
    assert summary["success"] == (summary["final_error_px2"] < summary["success_px2"])


@pytest.mark.parametrize("mode", ["lfd", "rl"])
def test_the_3d_task_runs_end_to_end_in_millimetres(mode, tmp_path):
    """``--task tissue3d``: LfD records a stereo demonstration video and learns from it, RL
    explores with the seven moves; the summary is in mm², the video shows both views."""
    mbrl_raven = in_process()
    out = tmp_path / mode
    extra = ["--num-demos", "1", "--pretrain-steps", "30"] if mode == "lfd" else RL[2:]
    summary = mbrl_raven.main(
        ["--task", "tissue3d", "--mode", mode, *extra, *TINY, "--obs", "state",
         "--budget", "30", "--max-actions", "2", "--out", str(out)]
    )  # fmt: skip
    assert summary["success_mm2"] == 4.0 and "final_error_px2" not in summary
    assert summary["planner"] == "gaussian-cem"  # the 3-D task's planner by default
    assert summary["success"] == (summary["final_error_mm2"] < 4.0)
    assert len(summary["target_mm"]) == 4 and len(summary["target_mm"][0]) == 3
    if mode == "lfd":
        assert summary["demo_transitions"] > 10 and list((out / "demos").glob("*.mkv"))
    else:
        assert summary["exploration_actions"] == 30
    frame = cv2.VideoCapture(str(out / "run.mp4")).read()[1]
    assert frame.shape == (482, 2 * 644, 3)  # left | right


def test_demonstrations_from_another_camera_through_a_homography(tmp_path):
    """``--task camera --demo-map homography``: the demonstrations (recorded by the paper's
    camera) are mapped into this camera's images; the summary's homography is the camera
    change, turned 25 degrees and zoomed 13 % (tan 13 deg / tan 11.5 deg)."""
    mbrl_raven = in_process()
    out = tmp_path / "camera"
    summary = mbrl_raven.main(
        ["--task", "camera", "--num-demos", "1", "--pretrain-steps", "30", *TINY, "--obs",
         "state", "--no-video", "--demo-map", "homography", "--out", str(out)]
    )  # fmt: skip
    assert summary["demo_map"] == "homography" and summary["demo_transitions"] > 10
    h = np.array(summary["demo_homography"])
    turn = math.degrees(math.atan2(h[1, 0], h[0, 0]))
    zoom = math.hypot(h[0, 0], h[1, 0])
    assert abs(abs(turn) - 25.0) < 0.5, turn
    want = math.tan(math.radians(13.0)) / math.tan(math.radians(11.5))
    assert zoom == pytest.approx(want, rel=0.01)
    check_summary(out, 4)


def test_occlusion_aware_planning_through_vision_records_what_the_camera_lost(tmp_path):
    """``--task occlusion --occlusion W``: the planner carries the occlusion cost of the
    task's instruments, and the vision run's summary audits tracking against the truth."""
    mbrl_raven = in_process()
    out = tmp_path / "occlusion"
    summary = mbrl_raven.main(
        ["--task", "occlusion", "--num-demos", "1", "--pretrain-steps", "30", *TINY,
         "--no-video", "--occlusion", "0.5", "--out", str(out)]
    )  # fmt: skip
    assert summary["occlusion"] == 0.5 and summary["obs"] == "vision"
    tracking = summary["tracking"]
    assert tracking["frames"] == summary["actions"] + 1 and tracking["swapped"] == 0
    assert 0 <= tracking["worst_px"] < 5.0
    check_summary(out, 4)


def test_occlusion_needs_a_positive_weight():
    proc = run(["--occlusion", "-1", "--no-video", *TINY])
    assert proc.returncode != 0 and "--occlusion -1.0: needs a weight > 0" in proc.stderr


@pytest.mark.parametrize("mode", ["lfd", "rl"])
def test_a_fixed_model_plans_without_learning_on_the_task(mode, tmp_path):
    """``--fixed-model``: no online update after any action of the task (the log's loss is
    empty), where the default learns after every one."""
    mbrl_raven = in_process()
    extra = ["--num-demos", "1", "--pretrain-steps", "30"] if mode == "lfd" else RL[2:]
    losses = {}
    for fixed in (False, True):
        out = tmp_path / f"{mode}-{fixed}"
        flags = ["--fixed-model"] if fixed else []
        summary = mbrl_raven.main(
            ["--mode", mode, *extra, *TINY, "--obs", "state", "--no-video", "--budget", "250",
             "--target-seed", "3", "--out", str(out), *flags]
        )  # fmt: skip
        assert summary["online"] is not fixed and summary["actions"] >= 1
        rows = (out / "logs" / "control.csv").read_text().splitlines()
        col = rows[0].split(",").index("loss")
        losses[fixed] = [r.split(",")[col] for r in rows[1:]]
    assert all(math.isfinite(float(v)) for v in losses[False]), losses
    assert all(not math.isfinite(float(v)) for v in losses[True] if v), losses


def test_sac_mode_trains_a_policy_that_then_acts_on_the_target(tmp_path):
    """``--mode sac``: SAC trains on the simulated task (state observations, two tissues side
    by side), then its policy closes the loop through the camera like a planner would."""
    out = tmp_path / "sac"
    proc = run(["--mode", "sac", "--budget", "40", "--explore-envs", "2", *TINY, "--out", str(out)])
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = check_summary(out, 4)
    assert summary["mode"] == "sac" and summary["planner"] == "sac"
    assert summary["training_actions"] == 40 and summary["updates"] == 0  # within the warm-up
    assert summary["obs"] == "vision" and (out / "run.mp4").stat().st_size > 1000
    refused = run(["--mode", "sac", "--resume", *TINY, "--out", str(tmp_path / "again")])
    assert refused.returncode != 0 and "--mode sac trains in simulation" in refused.stderr
