"""Where the robot and its camera are: the ROS backend's one frozen configuration.

Scripts turn their command-line flags into a :class:`RosBackendConfig` (the examples do it in
``examples/ros_options.py``); :func:`~tissuerl.hardware.env.make_ros_env` and
:func:`~tissuerl.hardware.env.run_dry` take it.
"""

from __future__ import annotations

import dataclasses

from tissuerl.hardware.ros.link import RavenTopics
from tissuerl.hardware.ros.messages import STATE_VERSIONS

__all__ = ["Box", "RosBackendConfig", "parse_workspace"]

#: ``((u_min, v_min), (u_max, v_max))``, pixels: one wrist's image square.
Box = tuple[tuple[float, float], tuple[float, float]]


@dataclasses.dataclass(frozen=True)
class RosBackendConfig:
    """How to reach the robot and its camera over ROS 1.

    Args:
        master_uri: ROS master, e.g. ``"http://raven:11311"``; None: ``$ROS_MASTER_URI``.
        state_topic: ``raven_state`` topic of ``r2_control``.
        automove_topic: ``raven_automove`` topic.
        image_topic: ``sensor_msgs/Image`` topic of the camera.
        left_image_topic: the left view of a stereo camera, for a task in a camera frame (the
            3-D tissue); paired with the right view by stamp.
        right_image_topic: the right view of that stereo camera.
        stereo_calibration: a :class:`~tissuerl.vision.StereoCalibration` file
            (``StereoCalibration.save``: ``cv2.stereoCalibrate``'s result) for a task in a
            camera frame; None: the task's own stereo camera (a simulated 3-D task's, which
            the fake Raven renders).
        state_version: ``raven_state`` message version, a key of
            :data:`~tissuerl.hardware.ros.messages.STATE_VERSIONS` (``"current"``, or
            ``"2016"`` for robots on code before September 2016).
        marker_topic: ground-truth markers (the fake node's ``/fake_raven/markers``), used only
            to label the first frame; None: wrists left to right, tissue points in raster order.
        workspace_px: each wrist's image square ``((u_min, v_min), (u_max, v_max))``, pixels,
            one per arm; None: a square of ``workspace_half_px`` around each wrist's start. A
            task in a camera frame takes its 3-D boxes (mm) from the task's configuration,
            around where the wrists start (``Tissue3DConfig.workspace_around``).
        workspace_half_px: half-size of those default squares, pixels.
        connect_timeout_s: bound on each connection wait, seconds.
        from_pixels: the env also returns the camera frame (``pixels``).
    """

    master_uri: str | None = None
    state_topic: str = RavenTopics.state
    automove_topic: str = RavenTopics.automove
    image_topic: str = "/camera/image_raw"
    left_image_topic: str = "/camera/left/image_raw"
    right_image_topic: str = "/camera/right/image_raw"
    stereo_calibration: str | None = None
    state_version: str = "current"
    marker_topic: str | None = None
    workspace_px: tuple[Box, ...] | None = None
    workspace_half_px: float = 45.0
    connect_timeout_s: float = 10.0
    from_pixels: bool = True

    def __post_init__(self) -> None:
        if self.state_version not in STATE_VERSIONS:
            raise ValueError(
                f"RosBackendConfig.state_version {self.state_version!r} is unknown: choose one "
                f"of {sorted(STATE_VERSIONS)}"
            )
        if self.workspace_half_px <= 0 or self.connect_timeout_s <= 0:
            raise ValueError(
                "RosBackendConfig: workspace_half_px and connect_timeout_s must be positive"
            )
        if self.workspace_px is not None:
            boxes = tuple(
                ((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])))
                for lo, hi in self.workspace_px
            )
            for lo, hi in boxes:
                if not (lo[0] < hi[0] and lo[1] < hi[1]):
                    raise ValueError(
                        f"RosBackendConfig.workspace_px: each square needs min < max, got {lo, hi}"
                    )
            object.__setattr__(self, "workspace_px", boxes)  # a hashable, exact copy

    @property
    def topics(self) -> RavenTopics:
        """The robot's topic names."""
        return RavenTopics(state=self.state_topic, automove=self.automove_topic)


def parse_workspace(text: str, num_arms: int | None = None) -> tuple[Box, ...]:
    """The text form ``'u0,v0,u1,v1;...'`` of wrist squares -> per arm ``((u_min, v_min),
    (u_max, v_max))`` pixels (the command line's ``--workspace``).

    Args:
        text: one ``u_min,v_min,u_max,v_max`` per arm, separated by ``;``.
        num_arms: the number of squares required; None: any.

    Raises:
        ValueError: for a square without four numbers, or another number of squares.

    Examples:
        >>> parse_workspace("180,230,270,320; 372,231,462,321", 2)[1]
        ((372.0, 231.0), (462.0, 321.0))
    """
    boxes = []
    for part in (p for p in text.split(";") if p.strip()):
        vals = [float(x) for x in part.split(",")]
        if len(vals) != 4:
            raise ValueError(f"workspace: each arm needs 'u_min,v_min,u_max,v_max', got {part!r}")
        boxes.append(((vals[0], vals[1]), (vals[2], vals[3])))
    if num_arms is not None and len(boxes) != num_arms:
        raise ValueError(f"workspace: {num_arms} boxes needed (one per arm), got {len(boxes)}")
    return tuple(boxes)
