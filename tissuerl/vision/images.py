"""Decoding raw camera images (ROS ``sensor_msgs/Image`` layout) into RGB arrays.

Pure NumPy, no ROS: a ``sensor_msgs/Image`` message, a message read from a bag by
:mod:`rosbags` or anything with the same fields decodes here (rgb8, bgr8, mono8 and their alpha
variants), without ``cv_bridge``, which is not packaged for this Python. Frames come out as RGB
uint8 ``[H, W, 3]``, like the simulator's ``pixels`` and the OpenCV sources of this package.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["ImageEncodingError", "decode_image"]

# encoding -> (channels, channel order to RGB)
_LAYOUTS = {
    "rgb8": (3, [0, 1, 2]),
    "bgr8": (3, [2, 1, 0]),
    "rgba8": (4, [0, 1, 2]),
    "bgra8": (4, [2, 1, 0]),
    "mono8": (1, [0, 0, 0]),
}


class ImageEncodingError(ValueError):
    """An image message this module cannot decode."""


def decode_image(msg: Any) -> np.ndarray:
    """Decode a ``sensor_msgs/Image`` into RGB uint8 ``[H, W, 3]``.

    Args:
        msg: the message (``height``, ``width``, ``encoding``, ``step``, ``data``).

    Raises:
        ImageEncodingError: for an unsupported encoding or an inconsistent size.

    Examples:
        >>> from types import SimpleNamespace
        >>> msg = SimpleNamespace(height=1, width=2, encoding="mono8", step=2, data=b"\\x00\\xff")
        >>> decode_image(msg)[0].tolist()
        [[0, 0, 0], [255, 255, 255]]
    """
    enc = msg.encoding.lower()
    if enc not in _LAYOUTS:
        raise ImageEncodingError(
            f"image encoding {msg.encoding!r} is not supported: publish one of {sorted(_LAYOUTS)} "
            "(most camera drivers have an rgb8/bgr8 option)"
        )
    channels, order = _LAYOUTS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.frombuffer(bytes(msg.data) if isinstance(msg.data, list) else msg.data, np.uint8)
    if step < w * channels or data.size < h * step:
        raise ImageEncodingError(
            f"image of {w}x{h} {enc} needs step >= {w * channels} and {h * step} bytes, "
            f"got step {step} and {data.size} bytes"
        )
    rows = data[: h * step].reshape(h, step)[:, : w * channels].reshape(h, w, channels)
    return np.ascontiguousarray(rows[:, :, order])
