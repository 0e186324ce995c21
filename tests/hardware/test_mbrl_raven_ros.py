"""``examples/mbrl_raven.py --backend ros`` against the fake Raven, as a user runs it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "mbrl_raven.py"
# The example starts in seconds on an idle machine but can take longer than the robot's 5 s
# heartbeat timeout on a loaded one: the operator's pedal stays down meanwhile.
PEDAL_HELD = ("--heartbeat-timeout", "600")
# Two test workers on 2 cores can starve the fake Raven's loop past the 2 s stale defaults.
LOADED = ("--state-stale", "8", "--camera-stale", "8")


def run_example(args: list[str], master: str, timeout: float) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    env.pop("ROS_MASTER_URI", None)  # the option, not the environment, names the master
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--backend", "ros", "--ros-master-uri", master]
        + [*LOADED, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def sent(fake) -> list[dict]:  # noqa: ANN001 - the conftest's FakeRavenProcess
    return fake.commands(("applied", "discarded", "dropped", "lost"))


def test_workspace_option_parses_one_square_per_arm() -> None:
    from tissuerl.hardware.env import parse_workspace

    boxes = parse_workspace("180,230,270,320; 372,231,462,321", 2)
    assert boxes == (((180.0, 230.0), (270.0, 320.0)), ((372.0, 231.0), (462.0, 321.0)))
    with pytest.raises(ValueError, match="2 boxes needed"):
        parse_workspace("180,230,270,320", 2)
    with pytest.raises(ValueError, match="u_min,v_min,u_max,v_max"):
        parse_workspace("180,230,270;1,2,3,4", 2)


def test_first_frame_labels_wrists_left_to_right_and_refuses_missing_markers() -> None:
    import cv2

    vision = pytest.importorskip("tissuerl.vision")
    from tissuerl.hardware.env import initial_layout
    from tissuerl.hardware.ros.link import RavenConnectionError

    img = np.full((482, 644, 3), 60, np.uint8)
    wrists = [(418, 276), (225, 284)]  # right one higher: raster order would list it first
    for u, v in wrists:
        cv2.circle(img, (u, v), 7, (0, 0, 255), -1)
    tissue = [(181, 170), (462, 170), (321, 205), (321, 380)]
    for u, v in tissue:
        cv2.circle(img, (u, v), 6, (0, 255, 0), -1)
    tracker = vision.MarkerTracker()
    layout = initial_layout(img, tracker)
    np.testing.assert_allclose(layout["robot"], [wrists[1], wrists[0]], atol=0.1)
    tracker.reset(expected=layout)
    result = tracker.track(img)
    assert result.tracking_ok
    np.testing.assert_allclose(result.measured["tissue"], tissue, atol=0.1)  # raster order
    cv2.circle(img, tissue[0], 9, (60, 60, 60), -1)  # a covered tissue marker
    with pytest.raises(RavenConnectionError, match="no marker is covered"):
        initial_layout(img, tracker)


@pytest.mark.ros
def test_dry_run_checks_everything_and_sends_nothing(start_fake_raven, ros_master) -> None:
    pytest.importorskip("tissuerl.vision")
    fake = start_fake_raven(*PEDAL_HELD)
    proc = run_example(["--dry-run"], ros_master, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-3000:]
    assert "OK: ready to run" in proc.stdout
    assert "ce9e7f4969049d8bb365de3c98461a01" in proc.stdout
    assert "run level      PEDAL_DN" in proc.stdout
    time.sleep(0.2)
    assert sent(fake) == []  # not even a heartbeat


@pytest.mark.ros
@pytest.mark.slow
def test_dry_run_names_the_message_version_to_choose(start_fake_raven, ros_master) -> None:
    pytest.importorskip("tissuerl.vision")
    fake = start_fake_raven("--state-version", "2016", *PEDAL_HELD)
    proc = run_example(["--dry-run"], ros_master, timeout=180)
    assert proc.returncode == 1, proc.stdout + proc.stderr[-3000:]
    assert "PROBLEM" in proc.stdout and "state_version='2016'" in proc.stdout
    ok = run_example(["--dry-run", "--state-version", "2016"], ros_master, timeout=180)
    assert ok.returncode == 0, ok.stdout + ok.stderr[-3000:]
    assert sent(fake) == []


@pytest.mark.ros
@pytest.mark.slow
def test_dry_run_asks_for_the_pedal(start_fake_raven, ros_master) -> None:
    pytest.importorskip("tissuerl.vision")
    fake = start_fake_raven("--runlevel", "PEDAL_UP")
    proc = run_example(["--dry-run", "--image-topic", "/nowhere"], ros_master, timeout=180)
    assert proc.returncode == 1
    assert "press the pedal" in proc.stdout
    assert "no image on /nowhere" in proc.stdout  # the camera problem is reported too
    assert sent(fake) == []


@pytest.mark.ros
@pytest.mark.slow
def test_run_refuses_to_start_with_the_pedal_up(start_fake_raven, ros_master, tmp_path) -> None:
    pytest.importorskip("tissuerl.vision")
    fake = start_fake_raven("--runlevel", "PEDAL_UP")
    args = ["--connect-timeout", "3", "--no-video", "--out", str(tmp_path)]
    proc = run_example(args, ros_master, timeout=180)
    assert proc.returncode != 0
    assert "press the pedal" in proc.stderr
    assert fake.commands(("applied",)) == []


@pytest.mark.ros
@pytest.mark.slow
def test_lfd_mpc_on_the_fake_raven_from_demonstrations_recorded_over_ros(
    start_fake_raven, ros_master, tmp_path
) -> None:
    pytest.importorskip("tissuerl.envs")
    pytest.importorskip("tissuerl.training")
    from tissuerl.demos import Demonstration

    fake = start_fake_raven("--world", "sim", *PEDAL_HELD, timeout_s=180.0)
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = run_example(
        [
            "--marker-topic", "/fake_raven/markers",
            "--num-demos", "5", "--demo-steps", "40",
            "--horizon", "5", "--candidates", "2000", "--pretrain-steps", "1000",
            "--max-actions", "60", "--threads", "1", "--no-progress",
            "--target-seed", "1001", "--seed", "0",
            "--out", str(out),
        ],
        ros_master,
        timeout=480,
    )  # fmt: skip
    wall = time.monotonic() - t0
    assert proc.returncode == 0, proc.stderr[-4000:]
    summary = json.loads((out / "summary.json").read_text())
    print(f"e2e on the fake Raven: {wall:.0f} s, summary {summary}")
    assert summary["backend"] == "ros" and summary["mode"] == "lfd"
    # demonstrations recorded on the robot through the camera topic, then tracked from video
    videos = sorted((out / "demos").glob("robot_demo_*.mkv"))
    assert len(videos) == 5
    for video in videos:
        demo = Demonstration(video)
        demo.check()
        assert demo.metadata.source == "ros-camera" and demo.metadata.num_frames == 41
    # of 200, at most a few dropped by the tracker
    assert summary["demo_transitions"] >= 190
    assert summary["initial_error_px2"] > 200.0  # a target well away from the start
    assert summary["final_error_px2"] < 50.0, summary
    assert summary["success"] and summary["actions"] <= 60
    assert (out / "run.mp4").stat().st_size > 1000
    assert len(fake.commands(("applied",))) > 100  # the robot really moved
