"""Marker tracking: the camera side of the loop.

Colour segmentation, sub-pixel centroids, label assignment and Kalman smoothing of the
tissue points and robot wrists (the paper's "Computer Vision Algorithm"), a TorchRL
transform that observes any rendering env through them, frame sources, overlays, the
homography between two cameras' views of the tissue plane, stereo tracking (calibration,
triangulation, markers tracked in 3-D millimetres), and an audit of tracking against
a simulator's ground truth (hidden markers, swapped labels).
Names load from their modules on first use.
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports

__all__ = [
    "Blobs",
    "CalibrationError",
    "CameraDeviceSource",
    "ColorClass",
    "FrameSource",
    "FrameSourceError",
    "ImageEncodingError",
    "ImageFormatError",
    "KalmanConfig",
    "MarkerTracker",
    "PointFilter",
    "PointFilter3D",
    "Segmenter",
    "SimCameraSource",
    "StereoCalibration",
    "StereoConfig",
    "StereoObservation",
    "StereoTracker",
    "TrackResult",
    "TrackerConfig",
    "TrackingAudit",
    "VideoFileSource",
    "VideoWriter",
    "VisionTransform",
    "check_frame",
    "decode_image",
    "default_color_classes",
    "draw_overlay",
    "map_px",
    "opencv_pose_from_mujoco",
    "plane_homography",
    "project",
    "swapped_labels",
    "tracking_specs",
    "triangulate",
    "write_png",
    "write_video",
]

_WHERE = {
    "Blobs": "segmentation",
    "CalibrationError": "calibration",
    "CameraDeviceSource": "sources",
    "ColorClass": "config",
    "FrameSource": "sources",
    "FrameSourceError": "sources",
    "ImageEncodingError": "images",
    "ImageFormatError": "segmentation",
    "KalmanConfig": "config",
    "MarkerTracker": "tracker",
    "PointFilter": "filtering",
    "PointFilter3D": "filtering",
    "Segmenter": "segmentation",
    "SimCameraSource": "sources",
    "StereoCalibration": "calibration",
    "StereoConfig": "config",
    "StereoObservation": "stereo",
    "StereoTracker": "stereo",
    "TrackResult": "tracker",
    "TrackerConfig": "config",
    "TrackingAudit": "audit",
    "VideoFileSource": "sources",
    "VideoWriter": "overlay",
    "VisionTransform": "transform",
    "check_frame": "segmentation",
    "decode_image": "images",
    "default_color_classes": "config",
    "draw_overlay": "overlay",
    "map_px": "homography",
    "opencv_pose_from_mujoco": "calibration",
    "plane_homography": "homography",
    "project": "calibration",
    "swapped_labels": "audit",
    "tracking_specs": "transform",
    "triangulate": "calibration",
    "write_png": "overlay",
    "write_video": "overlay",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
