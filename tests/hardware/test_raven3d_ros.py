"""The 3-D task on the fake Raven: the sheet in MuJoCo behind the node, both views published,
stereo tracking and a [3, 3] servo on the robot side, in millimetres."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from test_mbrl_raven_ros import PEDAL_HELD, run_example
from waiting import wait_for

pytestmark = pytest.mark.ros

TASK = "tissue3d"
# The 3-D servo's bar: each wrist within this distance of where it was sent, mm, as the
# simulator has it (the fake's ground truth), once tracked there (the tracker's own error is
# 0.1-0.2 mm, most of it in depth: 3.1 mm per pixel of disparity).
REACH_MM = 0.5


def connect(ros_master: str):  # noqa: ANN201 - a RavenEnv
    envs = pytest.importorskip("tissuerl.envs")
    from tissuerl.hardware.env import RosBackendConfig, make_ros_env

    ros = RosBackendConfig(
        master_uri=ros_master, marker_topic="/fake_raven/markers", connect_timeout_s=30.0
    )
    return make_ros_env(ros, envs.task_entry(TASK).config)


def test_3d_servo_on_the_fake_raven_reaches_a_lifted_wrist_position(
    start_fake_raven, ros_node
) -> None:
    """Calibrated from x, y and z moves, the env's steps (actions in mm) bring each wrist to
    a commanded 3-D position 2.5 mm nearer the camera (lifted): judged by the simulator's
    own marker positions, which the fake publishes, and by the stereo tracker."""
    envs = pytest.importorskip("tissuerl.envs")
    from tissuerl.envs.stereo_env import StereoTissueEnv
    from tissuerl.hardware.ros.camera import MarkerTopicSource

    fake = start_fake_raven("--world", "sim", "--task", TASK, *PEDAL_HELD, timeout_s=120.0)
    env = connect(ros_node)
    try:
        sim = StereoTissueEnv(envs.task_entry(TASK).config, obs_source="vision", from_pixels=True)
        try:  # one contract: the robot's specs are the simulator's seen through its cameras
            assert env.observation_spec == sim.observation_spec
            assert env.action_spec == sim.action_spec
        finally:
            sim.close()
        jac = env.servo.jacobian.matrix  # mm per micron, calibrated on x, y and z moves
        expected = np.array([np.diag([1, -1, -1]), np.diag([-1, 1, -1])]) * 1e-3
        np.testing.assert_allclose(jac, expected, atol=1e-4)  # the fake's map, within 10 %
        td = env.reset()
        start = td["robot_mm"].double().numpy()
        desired = start + np.array([[1.5, -1.0, -2.5], [-1.0, 1.5, -2.5]])
        for _ in range(8):  # steps of a period each; a loaded box tracks few pairs in one
            action = np.clip(desired - env.camera.result.measured["robot"], -2.0, 2.0)
            td = env.checked_step(action, "reaching the test's goal")["next"]
            if np.all(np.linalg.norm(td["robot_mm"].double().numpy() - desired, axis=1) < 0.2):
                break
        time.sleep(0.3)  # at rest
        with MarkerTopicSource(num_arms=2, dim=3) as truth:
            seen = truth.markers(time.monotonic(), 5.0)
        assert seen is not None
        env.camera.update(time.monotonic(), 5.0)
        tracked = np.asarray(env.camera.result.measured["robot"])
        error = np.linalg.norm(seen[:2] - desired, axis=1)
        print(
            f"3-D servo on the fake Raven: wrists {error.round(3).tolist()} mm from the goal "
            f"(z {np.abs(seen[:2, 2] - desired[:, 2]).round(3).tolist()} mm); tracked "
            f"{np.linalg.norm(tracked - seen[:2], axis=1).round(3).tolist()} mm from the truth; "
            f"residuals {td['servo_residual_mm'].numpy().round(3).tolist()} mm"
        )
        assert np.all(error < REACH_MM), (seen[:2], desired)
        assert np.all(seen[:2, 2] < start[:, 2] - 2.0)  # lifted towards the camera
        np.testing.assert_allclose(tracked, seen[:2], atol=REACH_MM)
        assert td["pixels_right"].shape == (482, 644, 3)
    finally:
        env.close()
    applied = fake.commands(("applied",))
    assert any(c["incr"][0][2] != 0 for c in applied)  # the robot's z increments did it
    wait_for(lambda: "wrist_mm" in fake.commands(("applied",))[-1], "a 3-D log line")


@pytest.mark.slow
def test_mbrl_raven_explores_and_plans_on_the_3d_fake_raven(
    start_fake_raven, ros_master, tmp_path
) -> None:
    """``examples/mbrl_raven.py --backend ros --task tissue3d --mode rl``, tiny budgets: the
    run completes on the robot's stereo camera, its summary in mm²."""
    pytest.importorskip("tissuerl.training")
    start_fake_raven("--world", "sim", "--task", TASK, *PEDAL_HELD, timeout_s=120.0)
    out = tmp_path / "run"
    proc = run_example(
        [
            "--task", TASK, "--mode", "rl", "--budget", "4", "--max-actions", "2",
            "--candidates", "200", "--horizon", "3", "--threads", "1", "--no-progress",
            "--marker-topic", "/fake_raven/markers", "--connect-timeout", "30",
            "--out", str(out),
        ],
        ros_master,
        timeout=480,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    summary = json.loads((out / "summary.json").read_text())
    print(f"mbrl_raven.py rl on the 3-D fake Raven: {summary}")
    assert summary["backend"] == "ros" and summary["task"] == TASK
    assert summary["exploration_actions"] == 4 and summary["actions"] <= 2
    assert len(summary["target_mm"]) == 4 and len(summary["target_mm"][0]) == 3
    assert "final_error_mm2" in summary and (out / "run.mp4").stat().st_size > 1000
