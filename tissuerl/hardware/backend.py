"""The ROS backend of the examples: command-line options, the robot env, the dry run.

``examples/mbrl_raven.py --backend ros`` builds its env here: a :class:`RavenEnv` over a
connected :class:`~tissuerl.hardware.robot.RavenLink`, the camera image topic and a
:class:`tissuerl.vision.MarkerTracker`, with the same TorchRL contract as the simulated
``TissueEnv``. Demonstrations on the same robot are recorded by
:mod:`tissuerl.hardware.robot_demos`.

Examples:
    >>> parser = argparse.ArgumentParser()
    >>> add_ros_arguments(parser)
    >>> parser.parse_args(["--state-version", "2016"]).state_version
    '2016'
"""

from __future__ import annotations

import argparse
import atexit
import logging
import os
import time
from typing import Any

import numpy as np
import torch

from tissuerl.hardware.messages import STATE_VERSIONS
from tissuerl.hardware.raven_env import RavenEnv, RavenEnvConfig
from tissuerl.hardware.robot import RavenConnectionError, RavenTopics
from tissuerl.hardware.robot_demos import drive_to

__all__ = [
    "RosTaskEnv",
    "add_ros_arguments",
    "initial_layout",
    "make_ros_env",
    "parse_workspace",
    "run_dry",
]

log = logging.getLogger(__name__)


def add_ros_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``--backend ros`` options (master, topics, message version, safety, dry run)."""
    g = parser.add_argument_group("ROS backend (--backend ros: a Raven II/IV or the fake node)")
    g.add_argument(
        "--ros-master-uri",
        default=None,
        help="ROS master, e.g. http://raven:11311 (default: $ROS_MASTER_URI)",
    )
    g.add_argument("--state-topic", default=RavenTopics.state, help="raven_state topic")
    g.add_argument("--automove-topic", default=RavenTopics.automove, help="raven_automove topic")
    g.add_argument("--image-topic", default="/camera/image_raw", help="sensor_msgs/Image topic")
    g.add_argument(
        "--state-version",
        choices=sorted(STATE_VERSIONS),
        default="current",
        help="raven_state message: 'current', or '2016' for robots on code before Sept. 2016",
    )
    g.add_argument(
        "--marker-topic",
        default=None,
        help="ground-truth markers (the fake node's /fake_raven/markers), used only to label "
        "the first frame; default: wrists left to right, tissue points in raster order",
    )
    g.add_argument(
        "--workspace",
        default=None,
        help="wrist squares 'u0,v0,u1,v1;...' in pixels, one per arm (default: a square of "
        "--workspace-half-px around each wrist's start)",
    )
    g.add_argument("--workspace-half-px", type=float, default=45.0, help="pixels")
    g.add_argument(
        "--demo-steps",
        type=int,
        default=70,
        help="control periods per robot demonstration (3 x 70 transitions pass the 200 of "
        "warm-up, so the model also learns online from the first MPC action)",
    )
    g.add_argument(
        "--connect-timeout", type=float, default=10.0, help="bound on each connection wait, s"
    )
    g.add_argument(
        "--dry-run",
        action="store_true",
        help="connect, check message md5s, run level and tracking; move nothing, then exit",
    )
    return parser


def parse_workspace(text: str, num_arms: int) -> tuple[tuple[tuple[float, float], ...], ...]:
    """``'u0,v0,u1,v1;...'`` -> per arm ``((u_min, v_min), (u_max, v_max))`` pixels."""
    boxes = []
    for part in (p for p in text.split(";") if p.strip()):
        vals = [float(x) for x in part.split(",")]
        if len(vals) != 4:
            raise ValueError(f"--workspace: each arm needs 'u_min,v_min,u_max,v_max', got {part!r}")
        boxes.append(((vals[0], vals[1]), (vals[2], vals[3])))
    if len(boxes) != num_arms:
        raise ValueError(f"--workspace: {num_arms} boxes needed (one per arm), got {len(boxes)}")
    return tuple(boxes)


def _use_master(args: argparse.Namespace) -> None:
    # rospy reads the master URI from the environment when the node starts
    if getattr(args, "ros_master_uri", None):
        os.environ["ROS_MASTER_URI"] = args.ros_master_uri
    if "ROS_MASTER_URI" not in os.environ:
        raise RavenConnectionError(
            "no ROS master given: pass --ros-master-uri http://HOST:11311 or set ROS_MASTER_URI"
        )


def _topics(args: argparse.Namespace) -> RavenTopics:
    return RavenTopics(state=args.state_topic, automove=args.automove_topic)


def initial_layout(
    image: np.ndarray,
    tracker: Any,
    *,
    markers: np.ndarray | None = None,
    num_arms: int = 2,
) -> dict[str, np.ndarray]:
    """Labels for the first frame: per class, ``[N, 2]`` pixels in reporting order.

    Args:
        image: RGB uint8 frame.
        tracker: the :class:`tissuerl.vision.MarkerTracker` to label for.
        markers: ground truth, wrists then tissue points ``[A + P, 2]`` (the fake node's).
        num_arms: ``A``.

    Raises:
        RavenConnectionError: when the frame does not show every marker once.
    """
    if markers is not None:
        return {"robot": markers[:num_arms], "tissue": markers[num_arms:]}
    blobs = tracker.detect(image)
    want = {c.name: c.num_points for c in tracker.config.classes}
    seen = {name: len(blobs[name]) for name in want}
    if seen != want:
        raise RavenConnectionError(
            f"the first camera frame shows {seen} markers, {want} expected: check the camera "
            "view, the lighting and that no marker is covered"
        )
    # Arm 0 (gold) is on the image's left; the tracker labels tissue points in raster order.
    robot = blobs["robot"].centroids
    return {"robot": robot[np.argsort(robot[:, 0], kind="stable")]}


class RosTaskEnv(RavenEnv):
    """:class:`RavenEnv` that owns its link and camera and frees them in :meth:`close`.

    Made by :func:`make_ros_env`; also draws reachable targets (:meth:`sample_target`).
    """

    def __init__(self, *args: Any, owned: tuple[Any, ...] = (), **kwargs: Any) -> None:
        self._owned = owned
        self._closing = False
        super().__init__(*args, **kwargs)

    def sample_target(
        self, seed: int, *, margin_px: float = 5.0, settle_steps: int = 3
    ) -> torch.Tensor:
        """A reachable target: the tissue seen with the wrists at a random placement.

        As :meth:`tissuerl.envs.TissueTask.sample_target` does in simulation: the wrists go to
        a seeded uniform placement in their workspace squares (``margin_px`` inside), the
        tissue is read after ``settle_steps`` still periods, and the wrists come back.

        Returns:
            Target pixels ``[P, 2]`` (a float32 tensor).
        """
        rng = np.random.default_rng(seed)
        obs = self.reset()
        start = obs["robot_px"].double().numpy()
        ws = self.workspace_px.double().numpy()
        goal = rng.uniform(ws[:, 0] + margin_px, ws[:, 1] - margin_px)
        self._drive_to(goal, settle_steps)
        target = self.camera.result.positions["tissue"].astype(np.float32).copy()
        self._drive_to(start, settle_steps)
        return torch.as_tensor(target)

    def _drive_to(self, goal_px: np.ndarray, settle_steps: int) -> None:
        drive_to(self, goal_px, settle_steps, "sampling a target")

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Stop the robot (the link's last message: zero increments), close the topics."""
        if self._closing:
            return
        self._closing = True
        try:
            for part in self._owned:
                try:
                    part.close()
                except Exception as exc:  # noqa: BLE001 - free the rest whatever happens
                    log.warning("closing %s failed: %s", type(part).__name__, exc)
        finally:
            super().close(raise_if_closed=False)


def _tracker(config: RavenEnvConfig) -> Any:
    from tissuerl.vision import MarkerTracker, TrackerConfig, default_color_classes

    classes = default_color_classes(config.num_points, config.num_arms)
    return MarkerTracker(TrackerConfig(classes=classes))


def _first_frame(camera: Any, args: argparse.Namespace) -> Any:
    frame = camera.read(timeout_s=args.connect_timeout)
    if frame is None:
        raise RavenConnectionError(
            f"no image on {args.image_topic} within {args.connect_timeout:.1f} s: is the camera "
            "driver running and publishing sensor_msgs/Image?"
        )
    return frame


def _label(camera: Any, tracker: Any, args: argparse.Namespace, num_arms: int) -> np.ndarray:
    """Reset the tracker on the first frame; returns the wrists' pixels ``[A, 2]``."""
    from tissuerl.hardware.camera import MarkerTopicSource

    frame = _first_frame(camera, args)
    markers = None
    if args.marker_topic:
        with MarkerTopicSource(args.marker_topic, num_arms=num_arms) as truth:
            markers = truth.markers(timeout_s=args.connect_timeout)
        if markers is None:
            raise RavenConnectionError(f"no message on --marker-topic {args.marker_topic}")
    layout = initial_layout(frame.image, tracker, markers=markers, num_arms=num_arms)
    tracker.reset(expected=layout)
    result = tracker.track(frame.image)
    if not result.tracking_ok:
        raise RavenConnectionError(
            f"tracking failed on the first frame (lost {result.lost}): check the markers"
        )
    return np.asarray(result.positions["robot"], dtype=np.float64)


def make_ros_env(args: argparse.Namespace, config: RavenEnvConfig | None = None) -> RosTaskEnv:
    """Connect to the robot and the camera and return the calibrated env.

    The link, camera and node are freed by ``env.close()`` (also registered with ``atexit``,
    so an exception or Ctrl-C still leaves the robot holding, not drifting).

    Args:
        args: parsed options of :func:`add_ros_arguments` (plus ``no_video``, optional).
        config: task settings.

    Raises:
        RavenConnectionError: no master, robot, camera or markers in time.
        RavenVersionError: the robot's ``raven_state`` is another version.
        RavenFault: a fault stopped the calibration (see :mod:`tissuerl.hardware.faults`).
    """
    from tissuerl.hardware.camera import RosImageSource
    from tissuerl.hardware.robot import RavenLink, ensure_node
    from tissuerl.hardware.safety import SafetyLimits

    config = config if config is not None else RavenEnvConfig()
    _use_master(args)
    ensure_node("tissuerl_mbrl")
    camera = RosImageSource(args.image_topic)
    owned: list[Any] = [camera]
    try:
        tracker = _tracker(config)
        wrist = _label(camera, tracker, args, config.num_arms)
        if args.workspace:
            workspace = parse_workspace(args.workspace, config.num_arms)
        else:
            h = args.workspace_half_px
            workspace = tuple(((u - h, v - h), (u + h, v + h)) for u, v in wrist.tolist())
        # A loaded machine delays frames and state messages: limits as in the fake-robot tests.
        limits = SafetyLimits(workspace_px=workspace, state_timeout_s=0.25, tracking_timeout_s=0.5)
        link = RavenLink(
            state_version=args.state_version,
            topics=_topics(args),
            limits=limits,
            connect_timeout_s=args.connect_timeout,
            num_arms=config.num_arms,
        )
        link.connect()
        owned.insert(0, link)  # the link stops first (its last message holds the robot)
        _wait_pedal_down(link, args.connect_timeout)
        env = RosTaskEnv(
            link,
            camera,
            tracker,
            config=config,
            from_pixels=not getattr(args, "no_video", False),
            owned=tuple(owned),
            fault_limits=_fault_limits(args),
        )
    except BaseException:
        for part in owned:
            part.close()
        raise
    atexit.register(env.close)
    return env


def _fault_limits(args: argparse.Namespace) -> Any:
    """The env's fault limits, with ``--pause-timeout`` (seconds) where the parser has it."""
    from tissuerl.hardware.faults import FaultLimits

    timeout_s = getattr(args, "pause_timeout", None)
    return FaultLimits() if timeout_s is None else FaultLimits(pause_timeout_s=timeout_s)


def _wait_pedal_down(link: Any, timeout_s: float) -> None:
    """Increments are applied only in PEDAL_DN: wait for it, else say what to do."""
    from tissuerl.hardware.messages import RunLevel

    deadline = time.monotonic() + timeout_s
    while link.state is None or link.state.runlevel != RunLevel.PEDAL_DN:
        if time.monotonic() > deadline:
            level = "none" if link.state is None else RunLevel(link.state.runlevel).name
            raise RavenConnectionError(
                f"run level is {level} after {timeout_s:.1f} s: home the robot (Cartesian mode "
                "6) and press the pedal; every increment is discarded until PEDAL_DN"
            )
        time.sleep(0.05)


def run_dry(args: argparse.Namespace, config: RavenEnvConfig | None = None) -> int:
    """``--dry-run``: check the master, message md5s, run level and wrist tracking; move nothing.

    Prints the report. Nothing is published on the automove topic.

    Returns:
        0 when a real run may start, 1 otherwise (the problems are printed).
    """
    from tissuerl.hardware.camera import RosImageSource
    from tissuerl.hardware.dry_run import dry_run
    from tissuerl.hardware.raven_env import TrackedCamera
    from tissuerl.hardware.robot import ensure_node

    config = config if config is not None else RavenEnvConfig()
    _use_master(args)
    ensure_node("tissuerl_dry_run")
    extra: list[str] = []
    with RosImageSource(args.image_topic) as camera:
        tracker = _tracker(config)
        measure = None
        try:
            _label(camera, tracker, args, config.num_arms)
            measure = TrackedCamera(camera, tracker)
        except RavenConnectionError as exc:
            extra.append(str(exc))
        report = dry_run(
            state_version=args.state_version,
            topics=_topics(args),
            measure=measure,
            timeout_s=args.connect_timeout,
        )
    report.problems.extend(extra)
    print(report.summary())
    _shutdown()
    return 0 if report.ok else 1


def _shutdown() -> None:
    import rospy

    if rospy.core.is_initialized():
        rospy.signal_shutdown("tissuerl done")
