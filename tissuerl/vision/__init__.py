"""Marker tracking: the camera side of the loop.

Colour segmentation, sub-pixel centroids, label assignment and Kalman smoothing of the
tissue points and robot wrists (the paper's "Computer Vision Algorithm"), a TorchRL
transform that observes any rendering env through them, frame sources, overlays, the
homography between two cameras' views of the tissue plane, and an audit of tracking against
a simulator's ground truth (hidden markers, swapped labels).
Names load from their modules on first use.
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports

__all__ = [
    "Blobs",
    "CameraDeviceSource",
    "ColorClass",
    "FrameSource",
    "FrameSourceError",
    "ImageEncodingError",
    "ImageFormatError",
    "KalmanConfig",
    "MarkerTracker",
    "PointFilter",
    "Segmenter",
    "SimCameraSource",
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
    "plane_homography",
    "swapped_labels",
    "tracking_specs",
    "write_png",
    "write_video",
]

_WHERE = {
    "Blobs": "segmentation",
    "CameraDeviceSource": "sources",
    "ColorClass": "config",
    "FrameSource": "sources",
    "FrameSourceError": "sources",
    "ImageEncodingError": "images",
    "ImageFormatError": "segmentation",
    "KalmanConfig": "config",
    "MarkerTracker": "tracker",
    "PointFilter": "filtering",
    "Segmenter": "segmentation",
    "SimCameraSource": "sources",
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
    "plane_homography": "homography",
    "swapped_labels": "audit",
    "tracking_specs": "transform",
    "write_png": "overlay",
    "write_video": "overlay",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
