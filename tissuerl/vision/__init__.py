"""Marker tracking: the camera side of the loop.

Colour segmentation, sub-pixel centroids, label assignment and Kalman smoothing of the
tissue points and robot wrists (the paper's "Computer Vision Algorithm"), a TorchRL
transform that observes any rendering env through them, frame sources and overlays.
"""

from __future__ import annotations

from tissuerl.vision.config import ColorClass, KalmanConfig, TrackerConfig, default_color_classes
from tissuerl.vision.filtering import PointFilter
from tissuerl.vision.images import ImageEncodingError, decode_image
from tissuerl.vision.overlay import VideoWriter, draw_overlay, write_png, write_video
from tissuerl.vision.segmentation import Blobs, ImageFormatError, Segmenter, check_frame
from tissuerl.vision.sources import (
    CameraDeviceSource,
    FrameSource,
    FrameSourceError,
    SimCameraSource,
    VideoFileSource,
)
from tissuerl.vision.tracker import MarkerTracker, TrackResult
from tissuerl.vision.transform import VisionTransform, tracking_specs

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
    "VideoFileSource",
    "VideoWriter",
    "VisionTransform",
    "check_frame",
    "decode_image",
    "default_color_classes",
    "draw_overlay",
    "tracking_specs",
    "write_png",
    "write_video",
]
