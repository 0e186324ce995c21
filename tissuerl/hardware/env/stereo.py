"""The ROS backend's stereo camera, for a task in a camera frame (the 3-D tissue).

:func:`stereo_parts` connects the two image topics (:class:`RosStereoSource`, pairs matched by
stamp), makes the :class:`tissuerl.vision.StereoTracker` with the task's calibration, labels
the first pair and places each wrist's 3-D workspace box around where it starts;
:func:`~tissuerl.hardware.env.make_ros_env` builds the env on them.

Where the calibration comes from: ``RosBackendConfig.stereo_calibration``, a
:class:`~tissuerl.vision.StereoCalibration` file (``cv2.stereoCalibrate``'s result, saved by
``StereoCalibration.save``) for a real stereo camera; without one, the task's own stereo
camera (:func:`tissuerl.envs.stereo_env.task_stereo_calibration`: the simulated 3-D task's
cameras, which the fake Raven's 3-D world renders with).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tissuerl.hardware.env.config import RosBackendConfig
from tissuerl.hardware.ros.link import RavenConnectionError

__all__ = ["stereo_calibration_for", "stereo_parts"]


def stereo_calibration_for(ros: RosBackendConfig, task: Any) -> Any:
    """The stereo calibration to track with: the configured file, else the task's camera.

    Raises:
        ValueError: no file and the task has no stereo camera of its own.
    """
    from tissuerl.envs.task3d import Tissue3DConfig
    from tissuerl.vision import StereoCalibration

    if ros.stereo_calibration is not None:
        return StereoCalibration.load(ros.stereo_calibration)
    if isinstance(task, Tissue3DConfig):
        from tissuerl.envs.stereo_env import task_stereo_calibration

        return task_stereo_calibration(task)
    raise ValueError(
        f"a task in a camera frame needs the stereo camera's calibration: set "
        f"RosBackendConfig.stereo_calibration (--stereo-calibration FILE, a StereoCalibration "
        f"saved as JSON) or pass the task's Tissue3DConfig, not a {type(task).__name__}"
    )


def _tracker(task: Any, calibration: Any) -> Any:
    from tissuerl.envs.task3d import Tissue3DConfig
    from tissuerl.vision import StereoConfig, StereoTracker, TrackerConfig

    if isinstance(task, Tissue3DConfig):  # blob sizes for the task's camera and depths
        from tissuerl.envs.stereo_env import task_stereo_config

        return StereoTracker(calibration, task_stereo_config(task))
    counts = TrackerConfig.for_counts(task.num_points, task.num_arms)
    return StereoTracker(calibration, StereoConfig(tracker=counts))


def _label(camera: Any, tracker: Any, ros: RosBackendConfig, num_arms: int) -> np.ndarray:
    """Reset the tracker on the first pair; returns the wrists, mm ``[A, 3]``.

    With a marker topic (the fake Raven's ground truth, mm) the labels are its; without,
    each view labels in raster order, the views are matched along the epipolar lines, and
    the wrists are ordered left to right (arm 0, the gold arm, on the left).
    """
    from tissuerl.hardware.ros.camera import MarkerTopicSource

    pair = camera.read(timeout_s=ros.connect_timeout_s)
    if pair is None:
        raise RavenConnectionError(
            f"no stereo pair on {camera.topic} within {ros.connect_timeout_s:.1f} s: are both "
            "views published (sensor_msgs/Image), stamped alike?"
        )
    if ros.marker_topic:
        with MarkerTopicSource(ros.marker_topic, num_arms=num_arms, dim=3) as truth:
            markers = truth.markers(timeout_s=ros.connect_timeout_s)
        if markers is None:
            raise RavenConnectionError(f"no message on the marker topic {ros.marker_topic}")
        tracker.reset(expected_mm={"robot": markers[:num_arms], "tissue": markers[num_arms:]})
    else:
        tracker.reset()
        first = tracker.update(pair.image, pair.right)
        seen = {name: bool(first.triangulated[name].all()) for name in tracker.class_names}
        if not all(seen.values()):
            raise RavenConnectionError(
                f"the first stereo pair does not show every marker in both views ({seen}): "
                "check the cameras' view, the lighting and that no marker is covered"
            )
        robot = first.mm["robot"]
        layout = {
            "robot": robot[np.argsort(robot[:, 0], kind="stable")],
            "tissue": first.mm["tissue"],
        }
        tracker.reset(expected_mm=layout)
    result = tracker.update(pair.image, pair.right)
    if not result.tracking_ok:
        raise RavenConnectionError(
            f"stereo tracking failed on the first pair (lost {result.lost}): check the markers"
        )
    return np.asarray(result.mm["robot"], dtype=np.float64)


def _boxes(task: Any, wrist_mm: np.ndarray) -> tuple:
    """The task's wrist boxes around where the wrists start, mm, per arm (lo, hi)."""
    around = getattr(task, "workspace_around", None)
    if around is None:
        raise ValueError(
            f"a task in a camera frame needs 3-D wrist boxes: pass a task configuration with "
            f"workspace_around(wrist_mm) (e.g. Tissue3DConfig), not a {type(task).__name__}"
        )
    boxes = np.asarray(around(wrist_mm), dtype=np.float64)
    return tuple((tuple(lo), tuple(hi)) for lo, hi in boxes.tolist())


def stereo_parts(ros: RosBackendConfig, task: Any, num_arms: int) -> tuple[Any, Any, tuple]:
    """The stereo pair source, its labelled tracker and the wrists' 3-D boxes (mm).

    Args:
        ros: where the camera topics (``left_image_topic``, ``right_image_topic``) and the
            calibration are.
        task: the task's configuration (its calibration, tracker sizes and boxes).
        num_arms: ``A``.

    Returns:
        ``(camera, tracker, workspace_mm)``; the caller owns (closes) the camera.

    Raises:
        RavenConnectionError: no pair, or the first pair cannot be tracked.
        ValueError: no calibration or boxes for the task.
    """
    from tissuerl.hardware.ros.camera import RosStereoSource

    if ros.workspace_px is not None:
        raise ValueError(
            "RosBackendConfig.workspace_px holds image squares: a task in a camera frame takes "
            "its 3-D wrist boxes (mm) from the task, around where the wrists start"
        )
    calibration = stereo_calibration_for(ros, task)
    camera = RosStereoSource(ros.left_image_topic, ros.right_image_topic)
    try:
        tracker = _tracker(task, calibration)
        boxes = _boxes(task, _label(camera, tracker, ros, num_arms))
    except BaseException:
        camera.close()
        raise
    return camera, tracker, boxes
