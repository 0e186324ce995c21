"""A camera and its marker tracker as one measurement: each frame tracked exactly once.

:class:`TrackedCamera` tracks one image (wrists in pixels); :class:`StereoTrackedCamera` a
stereo pair (wrists triangulated, millimetres in the left camera's frame). Either is the
servo's :data:`~tissuerl.hardware.control.servo.WristMeasure`; the stereo one also gives
:class:`~tissuerl.hardware.env.RavenEnv` the observation keys of the camera frame.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

__all__ = ["StereoTrackedCamera", "TrackedCamera"]


class TrackedCamera:
    """A camera plus a marker tracker; each frame is tracked exactly once.

    Args:
        camera: has ``read(after_s, timeout_s) -> Frame | None`` (e.g.
            :class:`~tissuerl.hardware.ros.camera.RosImageSource`).
        tracker: has ``track(image) -> TrackResult`` (e.g. :class:`tissuerl.vision.MarkerTracker`)
            with ``positions``/``tracking_ok`` and classes ``"tissue"`` and ``"robot"``.

    The instance is a servo :data:`~tissuerl.hardware.control.servo.WristMeasure`.
    """

    def __init__(self, camera: Any, tracker: Any) -> None:
        self.camera, self.tracker = camera, tracker
        self.result: Any = None
        self.frame: Any = None

    def update(self, after_s: float, timeout_s: float) -> bool:
        """Track the newest frame taken after ``after_s``; False if none came or tracking is lost.

        A frame already tracked is not tracked again (the filters would count it twice).
        """
        frame = self.camera.read(after_s, timeout_s)
        if frame is None:
            return False
        if self.frame is None or frame.seq != self.frame.seq:
            self.frame, self.result = frame, self._track(frame)
        return bool(self.result.tracking_ok)

    def _track(self, frame: Any) -> Any:
        return self.tracker.track(frame.image)

    def __call__(self, after_s: float, timeout_s: float) -> tuple[np.ndarray | None, float]:
        ok = self.update(after_s, timeout_s)
        when = self.frame.captured_s if self.frame is not None else time.monotonic()
        if not ok:
            return None, when
        # The servo closes its loop on the raw centroids: the Kalman estimate lags a moving
        # wrist, which slows the loop down; the filtered value fills in a missed detection.
        raw = np.asarray(self.result.measured["robot"], dtype=np.float64)
        filtered = np.asarray(self.result.positions["robot"], dtype=np.float64)
        return np.where(np.isfinite(raw), raw, filtered), when


class StereoTrackedCamera(TrackedCamera):
    """A stereo pair source plus a :class:`tissuerl.vision.StereoTracker`: wrists and tissue
    points in millimetres in the left camera's frame.

    Args:
        camera: has ``read(after_s, timeout_s) -> StereoFrame | None`` (e.g.
            :class:`~tissuerl.hardware.ros.camera.RosStereoSource`): frames with ``image``
            (left) and ``right``.
        tracker: a :class:`tissuerl.vision.StereoTracker` with the pair's calibration.
    """

    def _track(self, frame: Any) -> Any:
        return self.tracker.update(frame.image, frame.right)

    def observation(self) -> dict[str, np.ndarray]:
        """The stereo keys of the last pair, batch of one: ``c_mm`` ``[1, N, 3]``, ``c_found``
        ``[1, N]`` (triangulated this pair) and ``c_px_left``, ``c_px_right`` ``[1, N, 2]``
        (the estimates' projections) per class ``c``."""
        res, out = self.result, {}
        for name in self.tracker.class_names:
            out[f"{name}_mm"] = np.asarray(res.mm[name], dtype=np.float64)[None]
            out[f"{name}_found"] = np.asarray(res.triangulated[name], dtype=bool)[None]
            for view, px in (("left", res.px_left), ("right", res.px_right)):
                out[f"{name}_px_{view}"] = np.asarray(px[name], dtype=np.float32)[None]
        return out
