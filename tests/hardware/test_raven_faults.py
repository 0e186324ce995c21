"""RavenEnv's faults without ROS: each cause raises its RavenFault, pedal up pauses the step.

The env runs over a real (unconnected) RavenLink fed with ``raven_state`` messages by a thread,
a camera that renders the kinematic fake world on demand, the real marker tracker and a servo
that moves the world's arms to the desired wrist pixels while the robot is engaged.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tissuerl.hardware.camera import Frame
from tissuerl.hardware.fake_world import FakeWorld
from tissuerl.hardware.messages import RunLevel
from tissuerl.hardware.safety import SafetyLimits
from tissuerl.hardware.servo import ServoResult

from tissuerl.hardware.control.faults import (
    FAULT_CAUSES,
    FaultLimits,
    RavenCameraStale,
    RavenEStopped,
    RavenFault,
    RavenPedalTimeout,
    RavenStateStale,
    RavenTrackingLost,
    robot_fault,
)

vision = pytest.importorskip("tissuerl.vision")
pytest.importorskip("genpy")  # the link builds its message classes with genpy

from tissuerl.hardware.raven_env import RavenEnv, RavenEnvConfig  # noqa: E402
from tissuerl.hardware.robot import RavenLink  # noqa: E402

PERIOD_S = 0.05
LIMITS = FaultLimits(state_stale_s=0.2, camera_stale_s=0.2, pause_timeout_s=0.6)
WORKSPACE_PX = (((182.0, 260.0), (262.0, 340.0)), ((382.0, 260.0), (462.0, 340.0)))


class Robot(threading.Thread):
    """Feeds the link a ``raven_state`` every 2 ms (the robot's 1 kHz, halved), until stopped."""

    def __init__(self, link: RavenLink, world: FakeWorld) -> None:
        super().__init__(daemon=True)
        self.link, self.world = link, world
        self.pos_um = world.home_um.copy()
        self.runlevel = RunLevel.PEDAL_DN
        self.dead = threading.Event()
        self.first = threading.Event()

    def run(self) -> None:
        msg = self.link.messages.state()
        while not self.dead.is_set():
            msg.runlevel = int(self.runlevel)
            msg.pos = [int(round(x)) for x in self.pos_um.ravel()]
            self.link._on_state(msg)  # what rospy's subscriber thread calls
            self.first.set()
            time.sleep(0.002)


class WorldCamera:
    """Renders the world when read, like a camera at the reader's pace; ``stalled`` sends nothing,
    ``occluded`` hides markers."""

    def __init__(self, robot: Robot) -> None:
        self.robot, self.world = robot, robot.world
        self.stalled = False
        self.occluded: set[str] = set()
        self.last: Frame | None = None

    def read(self, after_s: float, timeout_s: float) -> Frame | None:
        if self.stalled:
            if self.last is not None and self.last.captured_s > after_s:
                return self.last
            time.sleep(timeout_s)
            return None
        time.sleep(0.002)  # the next frame is taken after the request
        now = time.monotonic()
        image = self.world.render(self.robot.pos_um, self.occluded)
        seq = 1 if self.last is None else self.last.seq + 1
        self.last = Frame(image, stamp_s=0.0, received_s=now, seq=seq, captured_s=now)
        return self.last


class WorldServo:
    """Moves each arm so that its wrist lands on the desired pixel, if the robot is engaged;
    ``before(k)`` runs before the k-th call (1-based) to inject a fault mid-step."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.calls: list[tuple[np.ndarray, bool]] = []
        self.before = lambda k: None
        self.before_calibration = lambda: None

    def servo_to(self, desired_px: np.ndarray, period_s: float) -> ServoResult:
        self.before(len(self.calls) + 1)
        engaged = self.robot.runlevel == RunLevel.PEDAL_DN and not self.robot.dead.is_set()
        self.calls.append((np.array(desired_px), engaged))
        world = self.robot.world
        if engaged:
            wrist = world.wrist_px(self.robot.pos_um)
            for a in range(len(wrist)):
                move = np.linalg.pinv(world.px_per_um[a]) @ (desired_px[a] - wrist[a])
                self.robot.pos_um[a] += move
        # as the real servo leaves it: tracking reported, motion pending (no sender thread here)
        self.robot.link.set_tracking(world.wrist_px(self.robot.pos_um), time.monotonic())
        self.robot.link.command(np.full((2, 3), 50.0))
        time.sleep(period_s)
        residual = np.linalg.norm(world.wrist_px(self.robot.pos_um) - desired_px, axis=1)
        return ServoResult(residual, world.wrist_px(self.robot.pos_um), frames=1)

    def calibrate(self) -> np.ndarray:
        self.before_calibration()
        if self.robot.runlevel != RunLevel.PEDAL_DN:
            raise RuntimeError("calibration move of 1000 um was not carried out")
        self.calls.append((np.full((2, 2), np.nan), True))
        return np.zeros((2, 2, 3))


@pytest.fixture
def rig():
    """``(env, robot, camera, servo)``; the robot thread is stopped at teardown."""
    world = FakeWorld()
    link = RavenLink(limits=SafetyLimits(workspace_px=WORKSPACE_PX))
    robot = Robot(link, world)
    robot.start()
    assert robot.first.wait(5.0)
    camera = WorldCamera(robot)
    start = world.markers(world.home_um)
    tracker = vision.MarkerTracker()
    tracker.reset(expected={"robot": start[:2], "tissue": start[2:]})
    env = RavenEnv(
        link,
        camera,
        tracker,
        target_px=start[2:] + 3.0,
        config=RavenEnvConfig(control_period=PERIOD_S),
        calibrate=False,
        fault_limits=LIMITS,
    )
    servo = WorldServo(robot)
    env.servo = servo
    link.set_tracking(world.wrist_px(robot.pos_um), time.monotonic())
    link.command(np.full((2, 3), 50.0))  # motion left to send, as after a servo period
    try:
        yield env, robot, camera, servo
    finally:
        robot.dead.set()
        robot.join(2.0)


def step(env: RavenEnv, action: tuple[float, float] = (2.0, -1.0)) -> TensorDict:
    td = TensorDict({"action": torch.tensor([action, action], dtype=torch.float32)}, [])
    return env.step(td)


def assert_holds(env: RavenEnv) -> None:
    """After a fault nothing is left to send and the link refuses motion until re-tracked."""
    assert not np.any(np.trunc(env.link.pending_um()))  # the rig leaves 50 um per axis
    assert env.link.safety_inputs().wrist_px is None  # the monitor holds for "tracking lost"


def test_a_normal_step_moves_and_counts(rig) -> None:
    env, robot, _, servo = rig
    before = env.reset()["robot_px"].clone()
    out = step(env)
    assert len(servo.calls) == 1 and servo.calls[0][1]
    np.testing.assert_allclose(out["next", "robot_px"] - before, [[2.0, -1.0]] * 2, atol=0.3)
    assert int(env._steps[0]) == 1


def test_estop_raises_and_holds(rig) -> None:
    env, robot, _, _ = rig
    env.reset()
    robot.runlevel = RunLevel.E_STOP
    with pytest.raises(RavenEStopped) as info:
        step(env)
    fault = info.value
    assert fault.cause == "estop" and "E-stop" in str(fault) and "re-home" in str(fault)
    assert abs(fault.wall_s - time.time()) < 60.0  # a wall time, for other processes' logs
    assert_holds(env)


def test_estop_during_the_step_raises_after_it(rig) -> None:
    env, robot, _, servo = rig
    env.reset()
    servo.before = lambda k: setattr(robot, "runlevel", RunLevel.E_STOP)
    with pytest.raises(RavenEStopped):
        step(env)
    assert len(servo.calls) == 1  # not carried out again: an E-stop is no pause


def test_dead_robot_node_raises_state_stale(rig) -> None:
    env, robot, _, _ = rig
    env.reset()
    robot.dead.set()
    robot.join(2.0)
    t0 = time.monotonic()
    with pytest.raises(RavenStateStale, match=r"no /ravenstate for .* \(limit 0.2 s\)") as info:
        step(env)
    assert time.monotonic() - t0 >= LIMITS.state_stale_s - 0.05  # a stall below it is waited out
    assert info.value.cause == "robot_state_stale" and "r2_control" in str(info.value)
    assert_holds(env)


def test_stalled_robot_state_that_comes_back_is_no_fault(rig) -> None:
    env, robot, _, servo = rig
    env.reset()
    robot.dead.set()  # the thread stops; a new one takes over after a stall below the limit
    robot.join(2.0)
    again = Robot(env.link, robot.world)
    again.pos_um = robot.pos_um
    threading.Timer(0.1, again.start).start()
    try:
        step(env)  # waited for the state, no fault
    finally:
        again.dead.set()
    assert int(env._steps[0]) == 1


def test_stalled_camera_raises_camera_stale(rig) -> None:
    env, _, camera, _ = rig
    env.reset()
    camera.stalled = True
    with pytest.raises(RavenCameraStale, match="no camera frame for") as info:
        step(env)
    assert info.value.cause == "camera_stale"
    assert_holds(env)


def test_marker_lost_beyond_the_bridge_raises_tracking_lost(rig) -> None:
    env, _, camera, _ = rig
    env.reset()
    camera.occluded = {"wrist1"}
    with pytest.raises(RavenTrackingLost, match=r"robot \[1\] unseen") as info:
        for _ in range(env.tracker_config.max_misses + 1):  # within the bridge: steps go on
            step(env, (0.0, 0.0))
    assert info.value.cause == "tracking_lost"
    assert_holds(env)


def test_reset_raises_on_a_fault_but_not_on_the_pedal(rig) -> None:
    env, robot, camera, _ = rig
    robot.runlevel = RunLevel.PEDAL_UP
    env.reset()  # a reset moves nothing: no pause
    camera.stalled = True
    with pytest.raises(RavenCameraStale):
        env.reset()


def test_pedal_up_pauses_the_step_and_counts_it_once(rig, caplog) -> None:
    env, robot, _, servo = rig
    env.reset()
    step(env)
    robot.runlevel = RunLevel.PEDAL_UP
    down = threading.Timer(0.3, lambda: setattr(robot, "runlevel", RunLevel.PEDAL_DN))
    t0 = time.monotonic()
    down.start()
    with caplog.at_level("WARNING", logger="tissuerl.hardware.raven_env"):
        out = step(env)
    assert time.monotonic() - t0 >= 0.3  # waited for the pedal
    assert [engaged for _, engaged in servo.calls] == [True, True]  # nothing sent while up
    assert int(env._steps[0]) == 2
    assert sum("pedal up: paused" in r.message for r in caplog.records) == 1  # said once
    assert not bool(out["next", "truncated"])


def test_pedal_up_during_the_step_carries_it_out_again(rig) -> None:
    env, robot, _, servo = rig
    start = env.reset()["robot_px"].clone()

    def let_go(k: int) -> None:
        if k == 1:
            robot.runlevel = RunLevel.PEDAL_UP
            threading.Timer(0.3, lambda: setattr(robot, "runlevel", RunLevel.PEDAL_DN)).start()

    servo.before = let_go
    out = step(env)
    assert [engaged for _, engaged in servo.calls] == [False, True]
    np.testing.assert_array_equal(servo.calls[0][0], servo.calls[1][0])  # the same goal
    np.testing.assert_allclose(out["next", "robot_px"] - start, [[2.0, -1.0]] * 2, atol=0.3)
    assert int(env._steps[0]) == 1


def test_pedal_up_past_the_pause_timeout_raises(rig) -> None:
    env, robot, _, servo = rig
    env.reset()
    robot.runlevel = RunLevel.PEDAL_UP
    t0 = time.monotonic()
    with pytest.raises(RavenPedalTimeout, match=r"pause timeout 1 s") as info:
        step(env)
    assert time.monotonic() - t0 >= LIMITS.pause_timeout_s
    assert info.value.cause == "pedal_timeout" and "--pause-timeout" in str(info.value)
    assert servo.calls == []
    assert_holds(env)


def test_estop_while_paused_raises_estop(rig) -> None:
    env, robot, _, _ = rig
    env.reset()
    robot.runlevel = RunLevel.PEDAL_UP
    threading.Timer(0.2, lambda: setattr(robot, "runlevel", RunLevel.E_STOP)).start()
    with pytest.raises(RavenEStopped):
        step(env)


def test_calibration_maps_its_failure_to_the_fault_and_waits_for_the_pedal(rig) -> None:
    env, robot, _, servo = rig

    def press(level: RunLevel) -> None:
        robot.runlevel = level
        time.sleep(0.01)  # the link hears of it

    servo.before_calibration = lambda: press(RunLevel.E_STOP)
    with pytest.raises(RavenEStopped) as info:
        env._calibrate()
    assert isinstance(info.value.__cause__, RuntimeError)  # the servo's own words are kept
    press(RunLevel.PEDAL_DN)  # the E-stop reset and the robot re-homed
    calls = []

    def let_go_once() -> None:
        calls.append(1)
        if len(calls) == 1:
            press(RunLevel.PEDAL_UP)
            threading.Timer(0.2, lambda: setattr(robot, "runlevel", RunLevel.PEDAL_DN)).start()

    servo.before_calibration = let_go_once
    env._calibrate()  # paused, then calibrated again
    assert len(calls) == 2 and servo.calls[-1][1]


def test_link_reports_whether_it_stayed_engaged(rig) -> None:
    env, robot, _, _ = rig
    link = env.link
    t0 = time.monotonic()
    time.sleep(0.02)
    assert link.engaged_since(t0)
    robot.runlevel = RunLevel.PEDAL_UP
    time.sleep(0.02)
    robot.runlevel = RunLevel.PEDAL_DN
    time.sleep(0.02)
    assert not link.engaged_since(t0)  # it was up in between
    assert link.engaged_since(time.monotonic())


def test_robot_fault_order_and_limits() -> None:
    lim = FaultLimits(state_stale_s=0.5)
    assert robot_fault(RunLevel.PEDAL_DN, 0.4, lim) is None
    assert robot_fault(RunLevel.PEDAL_UP, 0.4, lim) is None  # a pause, not a fault
    assert isinstance(robot_fault(RunLevel.PEDAL_DN, 0.6, lim), RavenStateStale)
    assert isinstance(robot_fault(RunLevel.E_STOP, 9.0, lim), RavenEStopped)  # E-stop first
    assert isinstance(robot_fault(None, np.inf, lim), RavenStateStale)
    with pytest.raises(ValueError, match="pause_timeout_s must be positive"):
        FaultLimits(pause_timeout_s=0.0)


def test_every_cause_is_distinct_and_a_runtime_error() -> None:
    assert len(set(FAULT_CAUSES)) == len(FAULT_CAUSES) == 5
    assert issubclass(RavenFault, RuntimeError)
    from tissuerl import hardware

    assert hardware.RavenTrackingLost is RavenTrackingLost  # the old name is the fault
    for name in ("RavenFault", "RavenEStopped", "RavenPedalTimeout", "FaultLimits"):
        assert getattr(hardware, name) is not None


def test_calibration_refused_by_a_passing_hold_is_tried_again_a_few_times(rig) -> None:
    env, _, _, servo = rig
    failures = [1]

    def refused_once() -> None:
        if failures:
            failures.pop()
            env.link._note("robot state stale: last /ravenstate 400 ms ago", time.monotonic())
            raise RuntimeError("calibration move was not carried out: robot state stale")

    servo.before_calibration = refused_once
    env._calibrate()  # the hold has passed: calibrated on the second attempt
    assert servo.calls

    def always() -> None:
        env.link._note("robot state stale: last /ravenstate 400 ms ago", time.monotonic())
        raise RuntimeError("calibration move was not carried out: robot state stale")

    servo.before_calibration = always
    with pytest.raises(RuntimeError, match="not carried out"):
        env._calibrate(attempts=2)
    tries = []

    def not_following() -> None:  # no hold: the robot itself did not move
        tries.append(1)
        raise RuntimeError("the robot did not follow (is it in PEDAL_DN?)")

    servo.before_calibration = not_following
    with pytest.raises(RuntimeError, match="did not follow"):
        env._calibrate()
    assert len(tries) == 1  # raised at once
