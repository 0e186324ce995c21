"""The mapping between two cameras' images of the tissue plane: a homography.

A flat sheet seen by two pinhole cameras appears in their images related by a 3 x 3
homography (Hartley and Zisserman, "Multiple View Geometry", 2004, section 13.1), whatever
the cameras' poses and focal lengths. Four or more points of the plane seen by both fix it;
the markers of one state of the tissue (its rest state, say) are such points, so
demonstrations recorded by one camera can be used through another (``load_demonstrations``'s
``homography``). OpenCV estimates it.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["map_px", "plane_homography"]


def plane_homography(src_px: np.ndarray, dst_px: np.ndarray) -> np.ndarray:
    """The homography taking points ``src_px`` of one image onto ``dst_px`` of another.

    A least-squares fit over every pair (OpenCV's ``findHomography``, no outlier rejection:
    the pairs are labelled markers, not matched features).

    Args:
        src_px: ``[N, 2]`` points in the first image, pixels (N >= 4, no three collinear
            among four of them).
        dst_px: ``[N, 2]`` the same points in the second image, pixels.

    Returns:
        ``[3, 3]`` float64 ``H`` with ``H[2, 2] = 1``: ``dst ~ H @ (u, v, 1)``.

    Raises:
        ValueError: the shapes differ or are not ``[N >= 4, 2]``, a point is not finite, or
            the points are degenerate (no homography fits them).

    Examples:
        >>> src = np.array([[0, 0], [100, 0], [100, 100], [0, 100]], float)
        >>> H = plane_homography(src, 2 * src + 5)
        >>> np.round(map_px(H, [[50, 50]]), 6)
        array([[105., 105.]])
    """
    src = np.asarray(src_px, np.float64)
    dst = np.asarray(dst_px, np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1:] != (2,) or len(src) < 4:
        raise ValueError(
            "plane_homography needs two [N, 2] point arrays of the same shape with N >= 4, "
            f"got {src.shape} and {dst.shape}"
        )
    if not (np.isfinite(src).all() and np.isfinite(dst).all()):
        raise ValueError("plane_homography: every point must be finite (a marker not seen?)")
    homography = None
    if _spans_the_plane(src) and _spans_the_plane(dst):
        homography, _ = cv2.findHomography(src, dst, 0)
    if homography is None or not np.isfinite(homography).all():
        raise ValueError(
            "plane_homography: the points are degenerate (collinear or repeated); "
            "no homography fits them"
        )
    return homography


def _spans_the_plane(pts: np.ndarray) -> bool:
    """Whether ``pts`` are not all on one line (OpenCV returns some matrix for those)."""
    spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    return bool(spread[1] > 1e-6 * max(spread[0], 1e-12))


def map_px(homography: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Points ``px`` ``[..., 2]`` (pixels) mapped through ``homography``; NaN stays NaN.

    Raises:
        ValueError: ``homography`` is not ``[3, 3]`` or ``px``'s last axis is not 2.
    """
    h = np.asarray(homography, np.float64)
    pts = np.asarray(px, np.float64)
    if h.shape != (3, 3) or pts.shape[-1:] != (2,):
        raise ValueError(f"map_px needs a [3, 3] homography and [..., 2] points, got "
                         f"{h.shape} and {pts.shape}")  # fmt: skip
    # By hand, not cv2.perspectiveTransform: that maps NaN to 0, a marker seen where none was.
    hom = pts @ h[:, :2].T + h[:, 2]
    return hom[..., :2] / hom[..., 2:]
