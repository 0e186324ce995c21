"""The ROS backend of the examples: the robot env made from one config, and the dry run.

``examples/mbrl_raven.py --backend ros`` builds its env here: a :class:`RavenEnv` over a
connected :class:`~tissuerl.hardware.ros.RavenLink`, the camera image topic and a
:class:`tissuerl.vision.MarkerTracker`, with the same TorchRL contract as the simulated
``TissueEnv``; for a task in a camera frame (the 3-D tissue), the two views of a stereo camera
and a :class:`tissuerl.vision.StereoTracker` (:mod:`~tissuerl.hardware.env.stereo`), in mm.
Everything it needs to know is one frozen :class:`RosBackendConfig`; the examples turn their
command-line flags into it (``examples/ros_options.py``). Demonstrations on the same robot are
recorded by :mod:`tissuerl.hardware.env.demos`.

Examples:
    >>> config = RosBackendConfig(master_uri="http://raven:11311", state_version="2016")
    >>> config.topics.state
    '/ravenstate'
    >>> env = make_ros_env(config)  # doctest: +SKIP
"""

from __future__ import annotations

import atexit
import logging
import os
import time
from typing import Any

import numpy as np

from tissuerl.hardware.control.faults import FaultLimits
from tissuerl.hardware.env.config import Box, RosBackendConfig, parse_workspace
from tissuerl.hardware.env.raven_env import RavenEnv, RavenEnvConfig
from tissuerl.hardware.ros.link import RavenConnectionError

__all__ = [
    "RosBackendConfig",
    "RosTaskEnv",
    "initial_layout",
    "make_ros_env",
    "parse_workspace",
    "run_dry",
]

log = logging.getLogger(__name__)


def _as_config(config: Any) -> RosBackendConfig:
    if isinstance(config, RosBackendConfig):
        return config
    from tissuerl.hardware.env._cli import config_from_namespace  # deprecated, one release

    return config_from_namespace(config)


def _use_master(config: RosBackendConfig) -> None:
    # rospy reads the master URI from the environment when the node starts
    if config.master_uri:
        os.environ["ROS_MASTER_URI"] = config.master_uri
    if "ROS_MASTER_URI" not in os.environ:
        raise RavenConnectionError(
            "no ROS master given: set RosBackendConfig.master_uri (--ros-master-uri "
            "http://HOST:11311) or ROS_MASTER_URI"
        )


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


# Deprecated: RavenEnv itself owns its parts (``owned=``), samples reachable targets and stops
# the robot in ``close()`` now; the name stays for one release.
RosTaskEnv = RavenEnv


def _tracker(config: RavenEnvConfig) -> Any:
    from tissuerl.vision import MarkerTracker, TrackerConfig, default_color_classes

    classes = default_color_classes(config.num_points, config.num_arms)
    return MarkerTracker(TrackerConfig(classes=classes))


def _first_frame(camera: Any, config: RosBackendConfig) -> Any:
    frame = camera.read(timeout_s=config.connect_timeout_s)
    if frame is None:
        raise RavenConnectionError(
            f"no image on {config.image_topic} within {config.connect_timeout_s:.1f} s: is the "
            "camera driver running and publishing sensor_msgs/Image?"
        )
    return frame


def _label(camera: Any, tracker: Any, config: RosBackendConfig, num_arms: int) -> np.ndarray:
    """Reset the tracker on the first frame; returns the wrists' pixels ``[A, 2]``."""
    from tissuerl.hardware.ros.camera import MarkerTopicSource

    frame = _first_frame(camera, config)
    markers = None
    if config.marker_topic:
        with MarkerTopicSource(config.marker_topic, num_arms=num_arms) as truth:
            markers = truth.markers(timeout_s=config.connect_timeout_s)
        if markers is None:
            raise RavenConnectionError(f"no message on the marker topic {config.marker_topic}")
    layout = initial_layout(frame.image, tracker, markers=markers, num_arms=num_arms)
    tracker.reset(expected=layout)
    result = tracker.track(frame.image)
    if not result.tracking_ok:
        raise RavenConnectionError(
            f"tracking failed on the first frame (lost {result.lost}): check the markers"
        )
    return np.asarray(result.positions["robot"], dtype=np.float64)


def _workspace(config: RosBackendConfig, wrist_px: np.ndarray) -> tuple[Box, ...]:
    """The configured squares, or squares of ``workspace_half_px`` around the wrists."""
    if config.workspace_px is not None:
        if len(config.workspace_px) != len(wrist_px):
            raise ValueError(
                f"RosBackendConfig.workspace_px has {len(config.workspace_px)} squares for "
                f"{len(wrist_px)} arms: give one per arm"
            )
        return config.workspace_px
    h = config.workspace_half_px
    return tuple(((u - h, v - h), (u + h, v + h)) for u, v in wrist_px.tolist())


def make_ros_env(
    config: RosBackendConfig | Any = None,
    task_config: RavenEnvConfig | Any = None,
    *,
    fault_limits: FaultLimits | None = None,
) -> RavenEnv:
    """Connect to the robot and the camera and return the calibrated env.

    The link, camera and node are freed by ``env.close()`` (also registered with ``atexit``,
    so an exception or Ctrl-C still leaves the robot holding, not drifting).

    Args:
        config: where the robot and camera are (default ``RosBackendConfig()``). An
            ``argparse.Namespace`` of the old ``add_ros_arguments`` is still accepted for one
            release (deprecated).
        task_config: task settings: a :class:`~tissuerl.envs.TaskSpec`, or a task's
            configuration (``task_entry(name).config``). A task in a camera frame needs the
            latter (a ``Tissue3DConfig``: its stereo calibration, unless
            ``config.stereo_calibration`` names one, its tracker's blob sizes and its wrist
            boxes, placed around where the wrists start).
        fault_limits: when a stalled robot, camera or pedal stops the run (the defaults of
            :class:`~tissuerl.hardware.control.faults.FaultLimits`).

    Raises:
        RavenConnectionError: no master, robot, camera or markers in time.
        ValueError: a task in a camera frame without a calibration or wrist boxes.
        RavenVersionError: the robot's ``raven_state`` is another version.
        RavenFault: a fault stopped the calibration.
    """
    from tissuerl.hardware.control.safety import SafetyLimits
    from tissuerl.hardware.ros.camera import RosImageSource
    from tissuerl.hardware.ros.link import RavenLink, ensure_node

    ros = _as_config(RosBackendConfig() if config is None else config)
    given = task_config if task_config is not None else RavenEnvConfig()
    task = RavenEnvConfig.of(given)
    _use_master(ros)
    ensure_node("tissuerl_mbrl")
    owned: list[Any] = []
    try:
        if task.frame.dim == 3:  # a stereo camera; boxes and the servo margin in mm
            from tissuerl.hardware.env.stereo import stereo_parts

            camera, tracker, workspace = stereo_parts(ros, given, task.num_arms)
            owned.append(camera)
            margin = {"margin_px": 0.5}
        else:
            camera = RosImageSource(ros.image_topic)
            owned.append(camera)
            tracker = _tracker(task)
            workspace = _workspace(ros, _label(camera, tracker, ros, task.num_arms))
            margin = {}
        # A loaded machine delays frames and state messages: limits as in the fake-robot tests.
        limits = SafetyLimits(
            workspace_px=workspace, state_timeout_s=0.25, tracking_timeout_s=0.5, **margin
        )
        link = RavenLink(
            state_version=ros.state_version,
            topics=ros.topics,
            limits=limits,
            connect_timeout_s=ros.connect_timeout_s,
            num_arms=task.num_arms,
        )
        link.connect()
        owned.insert(0, link)  # the link stops first (its last message holds the robot)
        _wait_pedal_down(link, ros.connect_timeout_s)
        env = RavenEnv(
            link,
            camera,
            tracker,
            config=task,
            from_pixels=ros.from_pixels,
            owned=tuple(owned),
            fault_limits=fault_limits,
        )
    except BaseException:
        for part in owned:
            part.close()
        raise
    atexit.register(env.close)
    return env


def _wait_pedal_down(link: Any, timeout_s: float) -> None:
    """Increments are applied only in PEDAL_DN: wait for it, else say what to do."""
    from tissuerl.hardware.control.safety import RunLevel

    deadline = time.monotonic() + timeout_s
    while link.state is None or link.state.runlevel != RunLevel.PEDAL_DN:
        if time.monotonic() > deadline:
            level = "none" if link.state is None else RunLevel(link.state.runlevel).name
            raise RavenConnectionError(
                f"run level is {level} after {timeout_s:.1f} s: home the robot (Cartesian mode "
                "6) and press the pedal; every increment is discarded until PEDAL_DN"
            )
        time.sleep(0.05)


def run_dry(
    config: RosBackendConfig | Any = None, task_config: RavenEnvConfig | None = None
) -> int:
    """Check the master, message md5s, run level and wrist tracking; move nothing.

    Prints the report. Nothing is published on the automove topic.

    Args:
        config: where the robot and camera are (an ``argparse.Namespace`` is deprecated).
        task_config: task settings (the marker counts).

    Returns:
        0 when a real run may start, 1 otherwise (the problems are printed).
    """
    from tissuerl.hardware.env.tracked import TrackedCamera
    from tissuerl.hardware.ros.camera import RosImageSource
    from tissuerl.hardware.ros.dry_run import dry_run
    from tissuerl.hardware.ros.link import ensure_node

    ros = _as_config(RosBackendConfig() if config is None else config)
    task = RavenEnvConfig.of(task_config if task_config is not None else RavenEnvConfig())
    if task.frame.dim != 2:
        raise ValueError(
            "the dry run checks one camera topic and pixel tracking; a task in a camera frame "
            "(a stereo camera) has no dry run yet: start the run itself, which stops with a "
            "message before the robot moves when the pair, the calibration or the tracking "
            "of the first pair is missing"
        )
    _use_master(ros)
    ensure_node("tissuerl_dry_run")
    extra: list[str] = []
    with RosImageSource(ros.image_topic) as camera:
        tracker = _tracker(task)
        measure = None
        try:
            _label(camera, tracker, ros, task.num_arms)
            measure = TrackedCamera(camera, tracker)
        except RavenConnectionError as exc:
            extra.append(str(exc))
        report = dry_run(
            state_version=ros.state_version,
            topics=ros.topics,
            measure=measure,
            timeout_s=ros.connect_timeout_s,
        )
    report.problems.extend(extra)
    print(report.summary())
    _shutdown()
    return 0 if report.ok else 1


def _shutdown() -> None:
    import rospy

    if rospy.core.is_initialized():
        rospy.signal_shutdown("tissuerl done")
