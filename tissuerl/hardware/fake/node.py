"""A fake Raven ``r2_control``: a real ROS node with the robot's topics, messages and units.

Run it as ``python -m tissuerl.hardware.fake`` (see ``--help``). It publishes
``/ravenstate`` at 1 kHz, takes ``/raven_automove`` like the robot (queue 1: of the messages that
arrive within one loop pass only the last is used; translations truncated to whole microns; applied
only in PEDAL_DN; pedal up after the heartbeat timeout), moves the wrists of a
:class:`~tissuerl.hardware.fake.world.World` (by default the kinematic
:class:`~tissuerl.hardware.fake.FakeWorld`) and publishes its camera image at 30 Hz, with the
ground-truth marker pixels on a second topic (``geometry_msgs/PolygonStamped``, stamped like the
image; for tests and dry runs without a tracker).
With ``--world sim`` the arms drive the grippers of the simulated tissue (``tissuerl.envs``)
instead of the kinematic toy, and the camera shows the simulated state. With a 3-D task
(``--world sim --task tissue3d``) the arms' x, y and z move the grippers in 3-D (z lifts
them), the stereo camera's two views go out on ``--left-image-topic`` and
``--right-image-topic`` with the same stamp, and the ground-truth markers are millimetres
``(x, y, z)`` in the left camera's OpenCV frame.

Faults are injected by publishing JSON on ``/fake_raven/fault`` (``std_msgs/String``)::

    {"latency_ms": 30}        delay every command by 30 ms
    {"drop": 0.5}             lose each command with probability 0.5
    {"stale_s": 0.5}          stop publishing /ravenstate for 0.5 s
    {"camera_stale_s": 2}     stop publishing the camera image and markers for 2 s
    {"estop": true}           E-stop now; {"reset": true} re-initialises (INIT, then pedal state)
    {"pedal": "up"}           pedal up (or "down")
    {"occlude": ["wrist0"]}   hide markers in the image and the ground truth ([] shows all)
    {"clear": true}           no latency, drops or occlusion

With ``--log FILE`` every command taken from the queue, dropped or lost is written as one JSON
line (``kind`` = applied / discarded / dropped / lost, with the increments as truncated, the
quaternions, the run level and the wrist pixels after it), beside ``event`` lines for run-level
changes and faults, so that tests can assert what the robot received.
"""

from __future__ import annotations

import argparse
import collections
import json
import threading
import time
from typing import Any, TextIO

import numpy as np

from tissuerl.hardware.control.safety import RunLevel
from tissuerl.hardware.fake.kinematic_world import FakeWorld
from tissuerl.hardware.fake.world import StereoWorld, World
from tissuerl.hardware.ros.messages import STATE_VERSIONS, load_raven_messages

__all__ = ["FakeRaven", "main", "make_world", "parse_args"]

ENCODINGS = ("rgb8", "bgr8", "mono8")


def _increments(msg: Any) -> tuple[list[list[int]], list[list[float]]]:
    """Translations as the robot applies them, and the quaternions, per arm."""
    # r2_control adds int(translation): truncation toward zero, whole microns
    incr = [[int(t.translation.x), int(t.translation.y), int(t.translation.z)] for t in msg.tf_incr]
    quat = [[t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w] for t in msg.tf_incr]
    return incr, quat


class FakeRaven:
    """The node's logic; :meth:`run` publishes until ROS shuts down.

    Args:
        args: parsed command-line arguments (see :func:`parse_args`).
    """

    def __init__(self, args: argparse.Namespace) -> None:
        import rospy
        from geometry_msgs.msg import Point32, PolygonStamped
        from sensor_msgs.msg import Image
        from std_msgs.msg import String

        self.args = args
        self.world = make_world(args.world, args.render, args.task)
        self.stereo = isinstance(self.world, StereoWorld)
        self.msgs = load_raven_messages(args.state_version)
        self.rng = np.random.default_rng(args.seed)
        self.lock = threading.Lock()
        self.pos_um = self.world.home_um.copy()
        self.inbox: collections.deque[tuple[float, Any]] = collections.deque()
        self.last_cmd_s = time.monotonic()
        self.estop = args.runlevel == "E_STOP"
        self.init_until = time.monotonic() + (0.2 if args.runlevel == "INIT" else 0.0)
        self.pedal_down = args.runlevel in ("PEDAL_DN", "INIT")
        self.latency_s = 0.0
        self.drop_p = 0.0
        self.stale_until = 0.0
        self.camera_stale_until = 0.0
        self.occluded: set[str] = set()
        self.runlevel = self._runlevel(time.monotonic())
        self.last_seq = 0
        self.logfile: TextIO | None = open(args.log, "a", buffering=1) if args.log else None  # noqa: SIM115
        self.state_pub = rospy.Publisher("/ravenstate", self.msgs.state, queue_size=1)
        topics = (
            (args.left_image_topic, args.right_image_topic) if self.stereo else (args.image_topic,)
        )
        self.image_pubs = [rospy.Publisher(t, Image, queue_size=1) for t in topics]
        self._last_frame_s: float | None = None
        self.marker_pub = rospy.Publisher(args.marker_topic, PolygonStamped, queue_size=1)
        # rospy's own queue would drop silently; take every message and apply the robot's
        # queue-1 rule in step(), where each dropped message is logged
        rospy.Subscriber("/raven_automove", self.msgs.automove, self._on_automove, queue_size=1000)
        rospy.Subscriber("/fake_raven/fault", String, self._on_fault, queue_size=10)
        self._Image, self._Markers, self._Point = Image, PolygonStamped, Point32
        self._log({"event": "start", "runlevel": self.runlevel.name, "version": args.state_version})

    # ----------------------------------------------------------------------------- callbacks
    def _log(self, record: dict) -> None:
        if self.logfile is not None:
            record.setdefault("t", time.time())
            self.logfile.write(json.dumps(record) + "\n")

    def _on_automove(self, msg: Any) -> None:
        now = time.monotonic()
        with self.lock:
            if self.drop_p > 0 and self.rng.random() < self.drop_p:
                self._log({"kind": "lost", "seq": msg.hdr.seq, "incr": _increments(msg)[0]})
                return
            self.inbox.append((now + self.latency_s, msg))

    def _on_fault(self, msg: Any) -> None:
        fault = json.loads(msg.data)
        now = time.monotonic()
        with self.lock:
            if fault.get("clear"):
                self.latency_s, self.drop_p, self.occluded = 0.0, 0.0, set()
            if "latency_ms" in fault:
                self.latency_s = float(fault["latency_ms"]) / 1e3
            if "drop" in fault:
                self.drop_p = float(fault["drop"])
            if "stale_s" in fault:
                self.stale_until = now + float(fault["stale_s"])
            if "camera_stale_s" in fault:
                self.camera_stale_until = now + float(fault["camera_stale_s"])
            if fault.get("estop"):
                self.estop = True
            if fault.get("reset"):
                self.estop, self.init_until = False, now + 0.2
                self.last_cmd_s = now
            if "pedal" in fault:
                self.pedal_down = fault["pedal"] == "down"
                self.last_cmd_s = now
            if "occlude" in fault:
                self.occluded = set(fault["occlude"])
            self._log({"event": "fault", "fault": fault})

    # ---------------------------------------------------------------------------------- loop
    def _runlevel(self, now: float) -> RunLevel:
        if self.estop:
            return RunLevel.E_STOP
        if now < self.init_until:
            return RunLevel.INIT
        return RunLevel.PEDAL_DN if self.pedal_down else RunLevel.PEDAL_UP

    def _apply(self, msg: Any) -> None:
        incr, quat = _increments(msg)
        applied = self.runlevel == RunLevel.PEDAL_DN
        if applied:
            self.pos_um += np.asarray(incr, dtype=np.float64)[: self.world.num_arms]
        self.last_seq = msg.hdr.seq
        self._log(
            {
                "kind": "applied" if applied else "discarded",
                "seq": msg.hdr.seq,
                "runlevel": int(self.runlevel),
                "incr": incr,
                "quat": quat,
                "pos": self.pos_um.tolist(),
                **self._wrists(self.pos_um),
            }
        )

    def step(self, now: float) -> None:
        """One pass of the robot's 1 ms loop: run level, queue, heartbeat."""
        with self.lock:
            level = self._runlevel(now)
            due = []
            while self.inbox and self.inbox[0][0] <= now:
                due.append(self.inbox.popleft()[1])
            for msg in due[:-1]:  # queue 1: a burst keeps only its last message
                self._log({"kind": "dropped", "seq": msg.hdr.seq, "incr": _increments(msg)[0]})
            if due:
                self.last_cmd_s = now
            if level == RunLevel.PEDAL_DN and now - self.last_cmd_s > self.args.heartbeat_timeout:
                self.pedal_down = False  # the robot disengages; the operator must press again
                self._log({"event": "heartbeat timeout"})
                level = self._runlevel(now)
            if level != self.runlevel:
                self._log({"event": "runlevel", "from": self.runlevel.name, "to": level.name})
                self.runlevel = level
            if due:
                self._apply(due[-1])

    def _wrists(self, pos_um: np.ndarray) -> dict[str, list]:
        """The wrists' positions for the log: ``wrist_px``, or ``wrist_mm`` in 3-D."""
        if self.stereo:
            return {"wrist_mm": self.world.wrist_mm(pos_um).tolist()}
        return {"wrist_px": self.world.wrist_px(pos_um).tolist()}

    def _state_msg(self, msg: Any, seq: int, stamp: Any) -> Any:
        msg.hdr.seq, msg.hdr.stamp = seq, stamp
        msg.runlevel = int(self.runlevel)
        msg.last_seq = self.last_seq
        pos = [int(round(x)) for x in self.pos_um.ravel()]
        msg.pos, msg.pos_d = pos, pos  # the fake tracks its desired position exactly
        return msg

    def _frame_dt(self, now: float) -> float:
        """Simulated seconds for this frame: one camera period, or for a world advanced by the
        clock the time since its last frame (at most 0.25 s: a stall is not caught up)."""
        period = 1.0 / max(self.args.camera_rate, 1.0)
        last, self._last_frame_s = self._last_frame_s, now
        if not getattr(self.world, "advance_by_clock", False) or last is None:
            return period
        return min(max(now - last, 1e-3), 0.25)

    def _image_msg(self, rgb: np.ndarray, stamp: Any, frame_id: str) -> Any:
        enc = self.args.image_encoding
        img = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "mono8": rgb.mean(axis=2).astype(np.uint8)}[enc]
        msg = self._Image()
        msg.header.stamp = stamp
        msg.header.frame_id = frame_id
        msg.height, msg.width = img.shape[:2]
        msg.encoding, msg.is_bigendian = enc, 0
        msg.step = img.shape[1] * (3 if img.ndim == 3 else 1)
        msg.data = np.ascontiguousarray(img).tobytes()
        return msg

    def camera_frame(self) -> tuple[list[Any], Any]:
        """The image messages (one, or the left and right views of a stereo world, stamped
        alike) and the ground-truth marker message for the current arm positions."""
        import rospy

        stamp = rospy.Time.now()  # the exposure: a camera driver stamps capture, not publish
        with self.lock:
            pos, occluded = self.pos_um.copy(), set(self.occluded)
        self.world.advance(pos, self._frame_dt(time.monotonic()))
        markers = self._Markers()
        markers.header.stamp = stamp
        if self.stereo:
            left, right = self.world.render_pair(pos, occluded)
            images = [
                self._image_msg(left, stamp, "camera_left"),
                self._image_msg(right, stamp, "camera_right"),
            ]
            markers.header.frame_id = "camera_left"  # mm in the left camera's OpenCV frame
            xyz = self.world.markers(pos, occluded).astype(float)
            markers.polygon.points = [self._Point(x=x, y=y, z=z) for x, y, z in xyz]
            return images, markers
        images = [self._image_msg(self.world.render(pos, occluded), stamp, "camera")]
        markers.header.frame_id = "camera"
        uv = self.world.markers(pos, occluded).astype(float)
        markers.polygon.points = [self._Point(x=u, y=v, z=0.0) for u, v in uv]
        return images, markers

    def _camera_loop(self) -> None:
        import rospy

        period = 1.0 / self.args.camera_rate
        next_t = time.monotonic()
        while not rospy.is_shutdown():
            if time.monotonic() >= self.camera_stale_until:  # a stalled camera sends nothing
                images, markers = self.camera_frame()
                for pub, image in zip(self.image_pubs, images, strict=True):
                    pub.publish(image)
                self.marker_pub.publish(markers)
            next_t = max(next_t + period, time.monotonic())
            time.sleep(max(0.0, next_t - time.monotonic()))

    def run(self) -> None:
        """Publish state at ``--rate`` Hz and the camera at ``--camera-rate`` Hz until shutdown."""
        import rospy

        state = self.msgs.state()
        state.type = [49, 22]  # gold arm (left), green arm (right)
        state.ori = state.ori_d = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0] * 2
        state.dt = rospy.Duration(0, int(1e9 / self.args.rate))
        if self.args.camera_rate > 0:
            threading.Thread(target=self._camera_loop, daemon=True).start()
        period, seq = 1.0 / self.args.rate, 0
        next_t = time.monotonic()
        try:
            while not rospy.is_shutdown():
                now = time.monotonic()
                self.step(now)
                if now >= self.stale_until:
                    seq += 1
                    self.state_pub.publish(self._state_msg(state, seq, rospy.Time.now()))
                next_t = max(next_t + period, time.monotonic() - 5 * period)
                time.sleep(max(0.0, next_t - time.monotonic()))
        finally:
            self._log({"event": "stop"})
            if self.logfile is not None:
                self.logfile.close()


def make_world(
    kind: str = "kinematic", render: str | None = None, task: str = "paper"
) -> World | StereoWorld:
    """The world the fake arms move.

    Args:
        kind: ``"kinematic"`` (:class:`FakeWorld`) or ``"sim"``
            (:class:`~tissuerl.hardware.fake.sim_world.SimWorld`, the MuJoCo tissue, or for a
            3-D task :class:`~tissuerl.hardware.fake.sim_world3d.SimWorld3D`).
        render: the planar sim world's camera, ``"raster"`` (default) or ``"mujoco"``; the
            3-D world renders with MuJoCo only.
        task: the registered task whose tissue the sim world simulates (``tissuerl.make``).

    Raises:
        ValueError: for another ``kind``, or a task or renderer the sim world cannot use.
    """
    if kind == "kinematic":
        return FakeWorld()
    if kind == "sim":
        from tissuerl.envs import TissueConfig, task_entry
        from tissuerl.envs.task3d import Tissue3DConfig

        config = task_entry(task).config
        if isinstance(config, Tissue3DConfig):
            if render not in (None, "mujoco"):
                raise ValueError(
                    f"the 3-D task {task!r} is rendered by MuJoCo in both stereo views: leave "
                    f"--render out (or pass --render mujoco), not {render!r}"
                )
            from tissuerl.hardware.fake.sim_world3d import SimWorld3D

            return SimWorld3D(config)
        if not isinstance(config, TissueConfig):
            raise ValueError(
                f"the fake Raven's sim world simulates the planar tissue tasks and the 3-D "
                f"tissue tasks; {task!r} is a {type(config).__name__}"
            )
        from tissuerl.hardware.fake.sim_world import SimWorld

        return SimWorld(config, render=render or "raster")
    raise ValueError(f"unknown world {kind!r}: choose 'kinematic' or 'sim'")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Command-line interface of the fake node."""
    p = argparse.ArgumentParser(
        prog="python -m tissuerl.hardware.fake", description=__doc__.split("\n")[0]
    )
    p.add_argument("--state-version", choices=sorted(STATE_VERSIONS), default="current")
    p.add_argument("--rate", type=float, default=1000.0, help="state rate, Hz (robot: 1000)")
    p.add_argument("--camera-rate", type=float, default=30.0, help="image rate, Hz (0: no camera)")
    p.add_argument("--image-topic", default="/camera/image_raw", help="camera of a planar world")
    p.add_argument(
        "--left-image-topic", default="/camera/left/image_raw", help="3-D world: left view"
    )
    p.add_argument(
        "--right-image-topic", default="/camera/right/image_raw", help="3-D world: right view"
    )
    p.add_argument("--image-encoding", choices=ENCODINGS, default="rgb8")
    p.add_argument("--marker-topic", default="/fake_raven/markers")
    p.add_argument("--heartbeat-timeout", type=float, default=5.0, help="seconds (robot: 5)")
    p.add_argument("--runlevel", choices=[r.name for r in RunLevel], default="PEDAL_DN")
    p.add_argument("--log", default=None, help="JSONL file of received commands and events")
    p.add_argument("--seed", type=int, default=0, help="seed of the message-drop fault")
    p.add_argument("--node-name", default="r2_control")
    p.add_argument(
        "--world",
        choices=["kinematic", "sim"],
        default="kinematic",
        help="kinematic toy, or the simulated tissue (tissuerl.envs) in the loop",
    )
    p.add_argument(
        "--task",
        default="paper",
        help="with --world sim: the registered task whose tissue is simulated (tissuerl.make)",
    )
    p.add_argument(
        "--render",
        choices=["raster", "mujoco"],
        default=None,
        help="planar sim world's camera: OpenCV drawing of the simulated state (default), or "
        "MuJoCo (slow on CPU); a 3-D task's two views are always MuJoCo's",
    )
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    """Entry point: start the node and run it until SIGINT/SIGTERM."""
    import rospy

    args = parse_args(argv)
    rospy.init_node(args.node_name)
    FakeRaven(args).run()


if __name__ == "__main__":
    main()
