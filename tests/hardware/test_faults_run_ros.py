"""Robot faults stop ``examples/mbrl_raven.py --backend ros`` with their cause; a pedal-up pauses.

Each test runs the example against the fake Raven (a real rosmaster, real topics), injects one
fault at a seeded random moment of one phase (calibration, target sampling, demonstration
recording, MPC) and checks what a user sees: the exit status, the cause in ``summary.json``,
one line on stderr, what was kept, and, from the fake's ``--log``, that nothing but zero
increments reached the robot once the run had noticed. Phases are recognised from the run's
own traces (the robot's first motion, the demonstration being written, the MPC table's rows),
never from sleeps.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "mbrl_raven.py"
EXIT_ROBOT_FAULT = 3  # examples/mbrl_raven.py's documented status
# The operator's pedal stays down while a loaded machine starts the example (the fake's 5 s
# heartbeat timeout would lift it).
PEDAL_HELD = ("--heartbeat-timeout", "600")
# One demonstration of 8 periods (4 s): the MPC faults need a learner, not a good one, and
# the demonstration faults land in its first quarter.
DEMO_STEPS = 8
BUDGET = (
    "--marker-topic", "/fake_raven/markers",
    "--num-demos", "1", "--demo-steps", str(DEMO_STEPS),
    "--candidates", "200", "--horizon", "3", "--pretrain-steps", "300",
    "--max-actions", "40", "--threads", "1", "--no-progress",
    "--target-seed", "1001", "--seed", "0",
    # A loaded machine can starve the fake Raven's loop past the 2 s defaults (beside a busy
    # loop the state was seen up to 0.8 s late); the faults injected below stop the state or
    # the camera for 30 s, well past these, and each stale fault is noticed after this long.
    "--state-stale", "4", "--camera-stale", "4",
)  # fmt: skip


class Run:
    """The example as a subprocess; its phase is read from its files and the fake's log."""

    def __init__(self, fake, master: str, out: Path, *extra: str) -> None:  # noqa: ANN001
        self.fake, self.out = fake, out
        env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
        env.pop("ROS_MASTER_URI", None)  # the option names the master
        out.mkdir(parents=True, exist_ok=True)
        self.stderr_path = out.parent / f"{out.name}.stderr"
        cmd = [sys.executable, str(SCRIPT), "--backend", "ros", "--ros-master-uri", master]
        self.proc = subprocess.Popen(
            [*cmd, *BUDGET, "--out", str(out), *extra],
            stdout=subprocess.DEVNULL,
            stderr=open(self.stderr_path, "w"),  # noqa: SIM115 - closed with the process
            env=env,
        )

    def wait_for(self, what: str, ready: Callable[[], bool], timeout_s: float = 240.0) -> None:
        """Poll ``ready`` until it holds; fail if the run ends or ``timeout_s`` passes first."""
        deadline = time.monotonic() + timeout_s
        while not ready():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"the run never reached {what} (rc {self.proc.poll()}):\n{self.tail()}")
            time.sleep(0.02)

    def robot_moved(self) -> bool:
        return any(np.any(c["incr"]) for c in self.fake.commands(("applied",)))

    def recording(self) -> bool:
        return (self.out / "demos" / ".recording" / "robot_demo_000.mkv").exists()

    def mpc_actions(self) -> int:
        table = self.out / "logs" / "control" / "scalars" / "error_px2.csv"
        return len(table.read_text().splitlines()) if table.exists() else 0

    def finish(self, timeout_s: float = 240.0) -> int:
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10.0)
            pytest.fail(f"the run did not end:\n{self.tail()}")

    def tail(self) -> str:
        return self.stderr_path.read_text()[-4000:] if self.stderr_path.exists() else ""

    def summary(self) -> dict:
        return json.loads((self.out / "summary.json").read_text())

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10.0)


@pytest.fixture
def run_example(start_fake_raven, ros_master, tmp_path):
    """Factory ``(seed_name, *extra) -> (run, fake, rng)``: a fresh fake Raven and the example."""
    pytest.importorskip("tissuerl.vision")
    pytest.importorskip("tissuerl.training")
    runs: list[Run] = []

    def start(name: str, *extra: str) -> tuple[Run, object, random.Random]:
        fake = start_fake_raven(*PEDAL_HELD)
        run = Run(fake, ros_master, tmp_path / name, *extra)
        runs.append(run)
        return run, fake, random.Random(name)  # the moment of the fault, seeded by the test

    try:
        yield start
    finally:
        for run in runs:
            run.kill()


def check_aborted(run: Run, fake, cause: str, phase: str) -> dict:  # noqa: ANN001
    """Exit status, cause, phase, one line, and silence once the fault was noticed."""
    rc = run.finish()
    stderr = run.tail()
    assert rc == EXIT_ROBOT_FAULT, f"rc {rc}:\n{stderr}"
    summary = run.summary()
    assert summary["aborted"] == cause and summary["aborted_phase"] == phase, summary
    lines = [line for line in run.stderr_path.read_text().splitlines() if "ABORTED" in line]
    assert len(lines) == 1 and f"ABORTED ({cause})" in lines[0] and "check" in lines[0], lines
    after = [
        c
        for c in fake.commands(("applied", "discarded", "dropped", "lost"))
        if c["t"] > summary["fault_wall_s"] and np.any(c["incr"])
    ]
    assert not after, f"{len(after)} moving commands after the fault was noticed: {after[:3]}"
    return summary


def inject_in_mpc(run: Run, fake, rng: random.Random, fault: dict) -> int:  # noqa: ANN001
    """Inject ``fault`` after a seeded number of MPC actions; returns that number."""
    k = rng.randint(1, 4)
    run.wait_for(f"MPC action {k}", lambda: run.mpc_actions() >= k)
    fake.fault(**fault)
    return run.mpc_actions()


def test_estop_in_mpc_stops_the_run_and_keeps_what_it_recorded(run_example) -> None:
    run, fake, rng = run_example("estop_mpc")
    k = inject_in_mpc(run, fake, rng, {"estop": True})
    summary = check_aborted(run, fake, "estop", "mpc")
    assert k <= summary["actions"] <= k + 1  # at once: the step under way at most
    assert summary["aborted_at_action"] > summary["actions"]  # target sampling and demos count
    assert (run.out / "logs" / "control.csv").exists()  # the MPC table up to the fault
    assert (run.out / "run.mp4").stat().st_size > 1000  # the video so far
    assert (run.out / "learner.pt").exists()  # model, optimiser and buffers
    assert len(list((run.out / "demos").glob("robot_demo_*.mkv"))) == 1


@pytest.mark.slow
def test_killed_robot_node_in_mpc_is_robot_state_stale(run_example) -> None:
    run, fake, rng = run_example("kill_mpc")
    k = rng.randint(1, 4)
    run.wait_for(f"MPC action {k}", lambda: run.mpc_actions() >= k)
    os.killpg(fake.proc.pid, signal.SIGKILL)  # the node dies with its camera
    summary = check_aborted(run, fake, "robot_state_stale", "mpc")
    assert k <= summary["actions"] <= k + 1


def test_estop_during_calibration(run_example) -> None:
    run, fake, rng = run_example("estop_calibration")
    run.wait_for("the calibration's first move", run.robot_moved)
    time.sleep(rng.uniform(0.0, 0.3))  # the calibration takes seconds: a moment within it
    fake.fault(estop=True)
    summary = check_aborted(run, fake, "estop", "calibration")
    assert summary["aborted_at_action"] == 0 and summary["actions"] == 0


@pytest.mark.slow
def test_stale_robot_state_while_recording_a_demonstration(run_example) -> None:
    run, fake, rng = run_example("stale_demo", "--no-video")
    run.wait_for("demonstration recording", run.recording)
    time.sleep(rng.uniform(0.0, 0.25 * DEMO_STEPS * 0.5))  # within its first quarter
    fake.fault(stale_s=30.0)  # the robot's state stops; nothing else does
    check_aborted(run, fake, "robot_state_stale", "demonstrations")


def test_occluded_wrist_while_recording_a_demonstration(run_example) -> None:
    run, fake, rng = run_example("occlude_demo", "--no-video")
    run.wait_for("demonstration recording", run.recording)
    time.sleep(rng.uniform(0.0, 0.25 * DEMO_STEPS * 0.5))
    fake.fault(occlude=[rng.choice(["wrist0", "wrist1", "tissue2"])])
    check_aborted(run, fake, "tracking_lost", "demonstrations")


@pytest.mark.slow
def test_stalled_camera_in_mpc(run_example) -> None:
    run, fake, rng = run_example("camera_mpc")
    k = inject_in_mpc(run, fake, rng, {"camera_stale_s": 30.0})
    summary = check_aborted(run, fake, "camera_stale", "mpc")
    assert k <= summary["actions"] <= k + 1


@pytest.mark.slow
def test_pedal_up_past_the_pause_timeout_stops_the_run(run_example) -> None:
    run, fake, rng = run_example("pedal_timeout", "--pause-timeout", "2")
    inject_in_mpc(run, fake, rng, {"pedal": "up"})
    check_aborted(run, fake, "pedal_timeout", "mpc")
    assert run.tail().count("pedal up: paused") == 1


def test_pedal_up_then_down_pauses_and_the_run_finishes_the_task(run_example) -> None:
    # enough demonstrations and planning to finish the task (the options' last value counts).
    # The example's own 150 actions: learning from two short demonstrations tracked in real
    # time varies with the machine's load, and one loaded run was still converging at 60
    # (58 px² and falling); the run stops at success, so a quick one stays quick.
    learn = ("--num-demos", "2", "--demo-steps", "24", "--pretrain-steps", "1000",
             "--horizon", "5", "--candidates", "1000", "--max-actions", "150")  # fmt: skip
    run, fake, rng = run_example("pedal_resume", *learn, "--pause-timeout", "120", "--no-video")
    k = inject_in_mpc(run, fake, rng, {"pedal": "up"})
    run.wait_for("the pause", lambda: "pedal up: paused" in run.tail())
    # Long enough for several periods' actions had the run not paused: none may be counted.
    pause_s = rng.uniform(2.0, 3.0)
    time.sleep(pause_s)
    during = run.mpc_actions()
    fake.fault(pedal="down")
    rc = run.finish()
    assert rc == 0, run.tail()
    summary = run.summary()
    assert "aborted" not in summary
    assert during <= k + 1, f"{during - k} actions counted while paused for {pause_s:.1f} s"
    assert summary["success"] and summary["final_error_px2"] < summary["success_px2"], summary
    assert run.tail().count("pedal up: paused") == 1 and "pedal down after" in run.tail()


@pytest.mark.slow
def test_occluded_marker_in_rl_exploration_keeps_a_resumable_checkpoint(run_example) -> None:
    import torch

    run, fake, rng = run_example("occlude_rl", "--mode", "rl", "--budget", "60", "--no-video")
    table = run.out / "logs" / "explore" / "scalars" / "error_px2.csv"
    k = rng.randint(1, 4)
    run.wait_for(f"exploration action {k}", lambda: table.exists() and len(
        table.read_text().splitlines()) >= k)  # fmt: skip
    fake.fault(occlude=[rng.choice(["wrist0", "wrist1", "tissue0"])])
    summary = check_aborted(run, fake, "tracking_lost", "exploration")
    blob = torch.load(run.out / "checkpoint.pt", weights_only=False)  # what --resume reads
    assert blob["actions"] == summary["exploration_actions"] >= k
    assert blob["state"]["learner"]["actions"] == blob["actions"]  # every transition kept
    assert (run.out / "logs" / "explore.csv").exists()
