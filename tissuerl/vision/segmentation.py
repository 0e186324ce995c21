"""Colour segmentation of markers: coarse blobs on a shrunk frame, refined at full resolution.

The paper segments colour, cleans the mask with morphology and takes the mean of each
contour's points. Doing that on the whole 644 x 482 frame costs ~2.5 ms for two classes on
one core (HSV conversion 0.5 ms, connected components 0.6 ms per class), so blobs are first
found on a frame shrunk ``downscale`` times (one HSV conversion, then one ``inRange`` and
one contour pass per class) and each blob is then segmented again, with the full
morphology, in a small full-resolution window around it. After the first frame a tracker
passes its predictions and only those windows are searched.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from tissuerl.vision.config import ColorClass, TrackerConfig

__all__ = ["Blobs", "ImageFormatError", "Segmenter", "check_frame"]


class ImageFormatError(ValueError):
    """Raised for a frame that is not an HxWx3 uint8 RGB array."""


def check_frame(image: object) -> np.ndarray:
    """Returns ``image`` as a C-contiguous HxWx3 uint8 array, or raises :class:`ImageFormatError`.

    Args:
        image: The frame, normally a numpy array (a torch tensor is converted).
    """
    if hasattr(image, "detach") and hasattr(image, "numpy"):  # torch.Tensor without importing torch
        image = image.detach().cpu().numpy()
    if not isinstance(image, np.ndarray):
        raise ImageFormatError(
            f"expected an HxWx3 uint8 RGB numpy array, got {type(image).__name__}"
        )
    if image.dtype != np.uint8:
        raise ImageFormatError(
            f"expected an HxWx3 uint8 RGB image, got dtype {image.dtype}; convert floats in "
            "[0, 1] with (image * 255).round().astype(np.uint8)"
        )
    if image.ndim != 3 or image.shape[2] != 3:
        raise ImageFormatError(
            f"expected an HxWx3 uint8 RGB image, got shape {tuple(image.shape)}; grey or RGBA "
            "frames must be converted to RGB first (cv2.cvtColor)"
        )
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ImageFormatError(f"expected a non-empty HxWx3 image, got shape {image.shape}")
    return np.ascontiguousarray(image)


@dataclass(frozen=True)
class Blobs:
    """Detections of one colour class in one frame.

    Attributes:
        centroids: [K, 2] float64 blob centres ``(u, v)``, pixels.
        areas: [K] blob areas, pixels.
    """

    centroids: np.ndarray
    areas: np.ndarray

    def __len__(self) -> int:
        return len(self.areas)


_MIN_ROI_WIDTH = 64


def _kernel(side: int) -> np.ndarray | None:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (side, side)) if side > 1 else None


class Segmenter:
    """Finds the blobs of every colour class in an RGB frame.

    Args:
        config: Tracker configuration (classes, morphology, downscale, centroid method).

    Examples:
        >>> import numpy as np
        >>> from tissuerl.vision import Segmenter, TrackerConfig
        >>> from tissuerl.vision.synthetic import render_scene
        >>> frame = render_scene(np.array([[300.2, 200.7]]), np.array([[100.0, 100.0]]))
        >>> blobs = Segmenter(TrackerConfig.for_counts(1, 1)).detect(frame)
        >>> np.round(blobs["tissue"].centroids, 1)
        array([[300.2, 200.7]])
    """

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        self._open = _kernel(config.open_px)
        self._close = _kernel(config.close_px)
        self._coarse_open = np.ones((2, 2), np.uint8)
        self._ranges = {
            c.name: [(np.array(lo, np.uint8), np.array(hi, np.uint8)) for lo, hi in c.hsv_ranges]
            for c in config.classes
        }
        # The weighted centroid also counts the faint anti-aliased rim of a disc: same hue
        # (widened a little), any saturation and value above the noise floor.
        self._loose = {
            c.name: [
                (
                    np.array([max(0, lo[0] - 8), 25, 25], np.uint8),
                    np.array([min(179, hi[0] + 8), 255, 255], np.uint8),
                )
                for lo, hi in c.hsv_ranges
            ]
            for c in config.classes
        }
        self._ring = np.ones((3, 3), np.uint8)

    def _mask(self, hsv: np.ndarray, cls: ColorClass) -> np.ndarray:
        ranges = self._ranges[cls.name]
        mask = cv2.inRange(hsv, ranges[0][0], ranges[0][1])
        for lo, hi in ranges[1:]:
            mask |= cv2.inRange(hsv, lo, hi)
        return mask

    def _loose_mask(self, hsv: np.ndarray, cls: ColorClass) -> np.ndarray:
        ranges = self._loose[cls.name]
        mask = cv2.inRange(hsv, ranges[0][0], ranges[0][1])
        for lo, hi in ranges[1:]:
            mask |= cv2.inRange(hsv, lo, hi)
        return mask

    def detect(
        self, image: np.ndarray, near: Mapping[str, np.ndarray] | None = None
    ) -> dict[str, Blobs]:
        """Segments every class.

        Args:
            image: HxWx3 uint8 RGB frame.
            near: Optional per class [N, 2] positions (pixels) where its N markers are
                expected, e.g. a tracker's predictions, or [N, K, 2] with K candidate
                positions per marker (prediction first, then e.g. the last estimate). The
                class is then segmented only in small windows around them (covering all K),
                which is ~3x cheaper; if a window holds no valid blob, or its blob runs
                into the window's edge, the whole frame is searched.

        Returns:
            Per class name, the blobs whose area lies within the class's limits.
        """
        image = check_frame(image)
        h, w = image.shape[:2]
        near = near or {}
        hsv_small = None
        out: dict[str, Blobs] = {}
        for cls in self.config.classes:
            found = None
            pts = near.get(cls.name)
            if pts is not None and len(pts):
                found = self._search_near(image, cls, np.asarray(pts, np.float64), w, h)
            if found is None:
                if hsv_small is None:
                    hsv_small, f = self._shrink(image)
                found = []
                for box in self._coarse_boxes(hsv_small, cls, f, w, h):
                    blob = self._refine(image, cls, *box)
                    # Two coarse pieces of one disc refine to the same blob: keep it once.
                    if blob is not None and all(
                        abs(blob[0][0] - o[0][0]) + abs(blob[0][1] - o[0][1]) > 1.0 for o in found
                    ):
                        found.append(blob)
            out[cls.name] = Blobs(
                np.array([c for c, _, _ in found], np.float64).reshape(-1, 2),
                np.array([a for _, a, _ in found], np.float64),
            )
        return out

    def _shrink(self, image: np.ndarray) -> tuple[np.ndarray, int]:
        f = self.config.downscale
        h, w = image.shape[:2]
        if f > 1 and h >= 4 * f and w >= 4 * f:
            small = cv2.resize(image, (w // f, h // f), interpolation=cv2.INTER_AREA)
            return cv2.cvtColor(small, cv2.COLOR_RGB2HSV), f
        return cv2.cvtColor(image, cv2.COLOR_RGB2HSV), 1

    def _search_near(self, image, cls: ColorClass, pts: np.ndarray, w: int, h: int):
        """Blobs in windows around ``pts``, or None when the whole frame must be searched."""
        half = int(np.ceil(np.sqrt(cls.max_area_px / np.pi))) + self.config.near_margin_px
        if pts.ndim == 2:
            pts = pts[:, None, :]
        if not np.isfinite(pts).all():
            return None
        found = []
        for group in pts:
            lo, hi = group.min(axis=0), group.max(axis=0)
            x0, y0 = max(0, int(lo[0]) - half), max(0, int(lo[1]) - half)
            x1, y1 = min(w, int(hi[0]) + half + 1), min(h, int(hi[1]) + half + 1)
            if x1 - x0 < 3 or y1 - y0 < 3:
                return None
            blob = self._refine(image, cls, x0, y0, x1, y1, group[0])
            if blob is None or blob[2]:
                return None
            if any(abs(blob[0][0] - o[0][0]) + abs(blob[0][1] - o[0][1]) <= 1.0 for o in found):
                return None  # two markers on one blob: let the full search sort it out
            found.append(blob)
        return found

    def _coarse_boxes(self, hsv_small, cls: ColorClass, f: int, w: int, h: int):
        mask = self._mask(hsv_small, cls)
        if f > 1:
            # A 2x2 opening on the shrunk frame drops isolated noise pixels, which would
            # otherwise each cost a refinement window.
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._coarse_open)
        # findContours is ~5x cheaper than connectedComponentsWithStats on a whole frame
        # (OpenCV 5, one thread) and gives the boxes needed here.
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        m = self.config.roi_margin_px
        # Loose limits on the box area: the exact area test is made at full resolution.
        amin, amax = 0.25 * cls.min_area_px / f**2, 4.0 * cls.max_area_px / f**2
        boxes = []
        for cnt in contours:
            x, y, bw, bh = cv2.boundingRect(cnt)
            if not amin <= bw * bh <= amax:
                continue
            hint = ((x + 0.5 * bw) * f - 0.5, (y + 0.5 * bh) * f - 0.5)
            boxes.append(
                (
                    max(0, x * f - m),
                    max(0, y * f - m),
                    min(w, (x + bw) * f + m),
                    min(h, (y + bh) * f + m),
                    hint,
                )
            )
        return boxes

    def _refine(self, image, cls: ColorClass, x0: int, y0: int, x1: int, y1: int, hint):
        """Segments one window at full resolution.

        Returns:
            ``((u, v), area, touches_edge)`` of the valid blob nearest ``hint`` (frame
            pixels), or None. ``touches_edge`` is True when the blob reaches a window side
            that is not the frame's border, i.e. the window may have cut it.
        """
        w = image.shape[1]
        if x1 - x0 < _MIN_ROI_WIDTH <= w:
            # OpenCV's RGB->HSV runs its vector code only on rows of >= 64 pixels: a 44 px
            # wide window costs 27 us, a 64 px one 8 us (measured, OpenCV 5.1, one thread).
            grow = _MIN_ROI_WIDTH - (x1 - x0)
            x0 = max(0, min(x0 - grow // 2, w - _MIN_ROI_WIDTH))
            x1 = x0 + _MIN_ROI_WIDTH
        roi = image[y0:y1, x0:x1]
        hsv = cv2.cvtColor(roi, cv2.COLOR_RGB2HSV)
        mask = self._mask(hsv, cls)
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        best, best_d = -1, np.inf
        hu, hv = hint[0] - x0, hint[1] - y0
        for k in range(1, n):
            if cls.min_area_px <= stats[k, 4] <= cls.max_area_px:
                # The window may catch a neighbour's edge: keep the blob nearest the hint.
                d = abs(cents[k, 0] - hu) + abs(cents[k, 1] - hv)
                if d < best_d:
                    best, best_d = k, d
        if best < 0:
            return None
        k = best
        if self.config.centroid == "contour_mean":
            c = _contour_mean(labels, k, stats[k])
        elif self.config.centroid == "weighted":
            c = self._weighted(hsv, labels, k, stats[k], cls)
            if c is None:
                c = cents[k]
        else:
            c = cents[k]  # connectedComponentsWithStats gives the mask's area centroid
        bx, by, bw, bh = stats[k, :4]
        rh, rw = mask.shape
        touches = (
            (bx == 0 and x0 > 0)
            or (by == 0 and y0 > 0)
            or (bx + bw == rw and x1 < image.shape[1])
            or (by + bh == rh and y1 < image.shape[0])
        )
        return (float(c[0]) + x0, float(c[1]) + y0), float(stats[k, 4]), bool(touches)

    def _weighted(self, hsv: np.ndarray, labels: np.ndarray, k: int, stat, cls: ColorClass):
        """Chroma-weighted centroid over the blob grown by one pixel.

        Chroma (max - min of RGB, = S * V / 255) of a marker blended with a grey background
        is proportional to the marker's coverage of the pixel, so weighting by it recovers
        the coverage centroid of an anti-aliased disc; the binary mask instead moves its
        edge by up to half a pixel where the background's colour changes (pink lattice on
        one side, grey on the other). Measured on synthetic lattice frames: 0.03 px mean
        error against 0.10 px for the binary mask and 0.13 px for the contour mean.
        """
        h, w = labels.shape
        x0, y0 = max(0, int(stat[0]) - 1), max(0, int(stat[1]) - 1)
        x1, y1 = min(w, int(stat[0] + stat[2]) + 1), min(h, int(stat[1] + stat[3]) + 1)
        sub = hsv[y0:y1, x0:x1]
        blob = cv2.dilate((labels[y0:y1, x0:x1] == k).view(np.uint8), self._ring)
        blob &= self._loose_mask(sub, cls) >> 7  # 255 -> 1
        wgt = cv2.multiply(sub[..., 1], sub[..., 2], dtype=cv2.CV_32F)
        mo = cv2.moments(wgt * blob)
        if mo["m00"] <= 0:
            return None
        return (mo["m10"] / mo["m00"] + x0, mo["m01"] / mo["m00"] + y0)


def _contour_mean(labels: np.ndarray, k: int, stat: np.ndarray) -> np.ndarray:
    """The paper's estimate: the mean of the blob's outer contour points, pixels."""
    x, y, bw, bh = stat[:4]
    blob = (labels[y : y + bh, x : x + bw] == k).astype(np.uint8)
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = max(contours, key=len).reshape(-1, 2)
    return pts.mean(axis=0) + (x, y)
