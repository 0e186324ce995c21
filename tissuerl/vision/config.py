"""Configuration of the marker trackers: colour classes, segmentation and filter settings, and
the stereo tracker's matching and 3-D filter settings."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

__all__ = [
    "ColorClass",
    "KalmanConfig",
    "StereoConfig",
    "TrackerConfig",
    "default_color_classes",
]

HSVBound = tuple[int, int, int]
HSVRange = tuple[HSVBound, HSVBound]

# OpenCV's 8-bit HSV: hue in [0, 180), saturation and value in [0, 255].
_HUE_MAX = 180


@dataclass(frozen=True)
class ColorClass:
    """One kind of coloured marker, e.g. the green tissue points.

    Args:
        name: Class name; observation keys are ``f"{name}_px"`` and ``f"{name}_found"``.
        num_points: How many markers of this class the scene holds (the point order is the
            order of the expected layout given to :meth:`MarkerTracker.reset`).
        hsv_ranges: One or more ``((h_lo, s_lo, v_lo), (h_hi, s_hi, v_hi))`` boxes in OpenCV's
            8-bit HSV (hue 0-179); a pixel belongs to the class if it lies in any box (two boxes
            let a red class wrap around hue 0).
        min_area_px: Blobs with fewer pixels (after morphology, full resolution) are specks
            and are ignored.
        max_area_px: Blobs with more pixels are distractors (or two markers merged into one)
            and are ignored, so that a merge cannot hand one marker's label to the other.
    """

    name: str
    num_points: int
    hsv_ranges: tuple[HSVRange, ...]
    min_area_px: float = 30.0
    max_area_px: float = 400.0

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"ColorClass.name must be an identifier, got {self.name!r}")
        if self.num_points < 1:
            raise ValueError(f"ColorClass {self.name!r}: num_points must be >= 1")
        if not self.hsv_ranges:
            raise ValueError(f"ColorClass {self.name!r}: give at least one HSV range")
        ranges = self.hsv_ranges
        if len(ranges) == 2 and all(isinstance(x, int) for x in ranges[0]):
            ranges = (ranges,)  # a single ((lo), (hi)) box given without the outer tuple
        try:
            ranges = tuple(
                (tuple(int(x) for x in lo), tuple(int(x) for x in hi)) for lo, hi in ranges
            )
        except (TypeError, ValueError):
            ranges = ()
        if not ranges or any(len(lo) != 3 or len(hi) != 3 for lo, hi in ranges):
            raise ValueError(
                f"ColorClass {self.name!r}: hsv_ranges must be ((h, s, v), (h, s, v)) boxes, "
                f"got {self.hsv_ranges!r}"
            )
        object.__setattr__(self, "hsv_ranges", ranges)
        for lo, hi in ranges:
            if not (0 <= lo[0] <= hi[0] < _HUE_MAX):
                raise ValueError(
                    f"ColorClass {self.name!r}: hue bounds must satisfy 0 <= lo <= hi < 180 "
                    f"(OpenCV 8-bit hue), got {lo[0]}..{hi[0]}; split a wrapping range in two"
                )
            if not all(0 <= a <= b <= 255 for a, b in zip(lo[1:], hi[1:], strict=True)):
                raise ValueError(f"ColorClass {self.name!r}: S and V bounds must be in 0..255")
        if not 0 <= self.min_area_px < self.max_area_px:
            raise ValueError(f"ColorClass {self.name!r}: need 0 <= min_area_px < max_area_px")


def default_color_classes(
    num_points: int = 4, num_arms: int = 2, *, area_scale: float = 1.0
) -> tuple[ColorClass, ...]:
    """The paper's markers: green tissue points and blue robot wrists.

    Thresholds were tuned on rendered and synthetic frames with Gaussian pixel noise
    (sigma 10), brightness scaled by 0.7 and 1.3, and a 5x5 blur: saturation >= 110 and
    value >= 70 keep anti-aliased disc edges while the grey background and the pink tissue
    stay out (grey has low saturation, pink's hue is near 170). Area limits bracket the
    discs' areas (~113 px for a 6 px tissue disc, ~154 px for a 7 px wrist disc, up to
    ~1.3 times more when blurred): a blob of two touching markers is rejected rather than
    taken for one of them.

    Args:
        num_points: Number of tissue points (green markers).
        num_arms: Number of robot wrists (blue markers).
        area_scale: How much larger the discs appear than in the paper's camera (area
            ratio); the area limits scale with it (e.g. 2.25 for a camera 1.5x closer).
    """
    if not area_scale > 0:
        raise ValueError(f"area_scale must be positive, got {area_scale}")
    tissue = ColorClass(
        name="tissue",
        num_points=num_points,
        hsv_ranges=(((42, 110, 70), (78, 255, 255)),),
        min_area_px=30.0 * area_scale,
        max_area_px=200.0 * area_scale,
    )
    robot = ColorClass(
        name="robot",
        num_points=num_arms,
        hsv_ranges=(((105, 110, 70), (135, 255, 255)),),
        min_area_px=40.0 * area_scale,
        max_area_px=260.0 * area_scale,
    )
    return (tissue, robot)


@dataclass(frozen=True)
class KalmanConfig:
    """Noise settings of the constant-velocity Kalman filter run per marker.

    Time is counted in frames, so velocities are pixels per frame.

    Args:
        measurement_std_px: Standard deviation of one centroid measurement, pixels. Centroids
            of clean anti-aliased discs are good to ~0.05 px, noisy ones to ~0.3 px.
        accel_std_px: Standard deviation of the unmodelled acceleration, pixels per frame^2.
            A wrist driven by random actions of +-10 px per step changes its displacement by
            ~8 px (std) from one step to the next, so 8 keeps the filter from lagging such
            moves (the lag would be ~0.3 px at 4); with precise centroids the filter then
            mostly predicts (for gating and bridging misses) rather than smooths. Lower it,
            or raise ``measurement_std_px``, for slow markers or noisy real frames.
        initial_velocity_std_px: Standard deviation of the velocity at first sight, pixels
            per frame.
    """

    measurement_std_px: float = 0.2
    accel_std_px: float = 8.0
    initial_velocity_std_px: float = 10.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if getattr(self, f.name) <= 0:
                raise ValueError(f"KalmanConfig.{f.name} must be > 0")


@dataclass(frozen=True)
class TrackerConfig:
    """Everything :class:`~tissuerl.vision.MarkerTracker` needs.

    Args:
        classes: Marker colour classes, in the order the tracker reports them.
        open_px: Side of the square kernel of the morphological opening (removes specks
            and noise), full-resolution pixels; 0 disables it.
        close_px: Side of the kernel of the closing (fills holes in a disc); 0 disables it.
        downscale: Blobs are found on the frame shrunk by this integer factor and then
            refined at full resolution in a small window around each; 1 works on the full
            frame (slower).
        roi_margin_px: Margin added around a coarse blob's box for the refinement window.
        near_margin_px: After the first frame each marker is first looked for in a window
            spanning its prediction and its last estimate, grown by (blob radius at
            ``max_area_px`` + this) pixels; a miss there falls back to searching the whole
            frame. ``None`` always searches the whole frame.
        centroid: How a blob's sub-pixel centre is computed. ``"weighted"`` (default):
            chroma-weighted centroid over the blob grown by one pixel, i.e. the coverage
            centroid of an anti-aliased disc; ``"moments"``: area centroid of the binary
            mask (``cv2.moments``); ``"contour_mean"``: the paper's mean of contour points.
            Measured on rendered TissueEnv frames: mean error 0.04 / 0.15 / 0.15 px
            (tissue points), 0.03 / 0.09 / 0.10 px (wrists); on synthetic lattice frames
            0.03 / 0.10 / 0.13 px.
        kalman: Filter noise settings.
        gate_px: A detection farther than this from a point's prediction cannot take its
            label; the gate grows with ``sqrt(1 + misses)`` while a point is bridged.
        first_frame_gate_px: Gate against the expected layout on the first frame after
            :meth:`MarkerTracker.reset`; ``None`` accepts any distance.
        max_misses: After this many consecutive frames without a detection a point is
            reported lost (and ``tracking_ok`` is False) until it is seen again.
    """

    classes: tuple[ColorClass, ...] = field(default_factory=default_color_classes)
    open_px: int = 3
    close_px: int = 3
    downscale: int = 2
    roi_margin_px: int = 4
    near_margin_px: int | None = 12
    centroid: Literal["weighted", "moments", "contour_mean"] = "weighted"
    kalman: KalmanConfig = field(default_factory=KalmanConfig)
    gate_px: float = 30.0
    first_frame_gate_px: float | None = None
    max_misses: int = 5

    def __post_init__(self) -> None:
        names = [c.name for c in self.classes]
        if not names:
            raise ValueError("TrackerConfig.classes must hold at least one ColorClass")
        if len(set(names)) != len(names):
            raise ValueError(f"TrackerConfig.classes have duplicate names: {names}")
        if self.open_px < 0 or self.close_px < 0:
            raise ValueError("TrackerConfig.open_px and close_px must be >= 0")
        if self.downscale < 1:
            raise ValueError("TrackerConfig.downscale must be an integer >= 1")
        if self.centroid not in ("moments", "contour_mean", "weighted"):
            raise ValueError(
                f"TrackerConfig.centroid must be 'moments' or 'contour_mean', got {self.centroid!r}"
            )
        if self.gate_px <= 0 or self.max_misses < 1:
            raise ValueError("TrackerConfig needs gate_px > 0 and max_misses >= 1")

    @classmethod
    def for_counts(
        cls, num_points: int = 4, num_arms: int = 2, *, area_scale: float = 1.0, **kwargs
    ) -> TrackerConfig:
        """Default green/blue classes for a task with ``num_points`` tissue points and
        ``num_arms`` wrists, their area limits scaled by ``area_scale`` (a closer or zoomed
        camera); other fields as keyword arguments."""
        classes = default_color_classes(num_points, num_arms, area_scale=area_scale)
        return cls(classes=classes, **kwargs)

    def class_named(self, name: str) -> ColorClass:
        """The class called ``name``; raises ``KeyError`` listing the known names."""
        for c in self.classes:
            if c.name == name:
                return c
        raise KeyError(f"no colour class {name!r}; known: {[c.name for c in self.classes]}")


@dataclass(frozen=True)
class StereoConfig:
    """Everything :class:`~tissuerl.vision.StereoTracker` needs beyond the calibration.

    Time is counted in frames (pairs), positions in millimetres in the left camera's frame.

    Args:
        tracker: Per-view tracker settings (the marker classes, segmentation, 2-D filters);
            both views use them. Size the classes' area limits for the stereo camera (e.g.
            ``TrackerConfig.for_counts(area_scale=...)``).
        epipolar_tol_px: A left and a right detection can be one marker only if the right one
            lies within this distance of the left one's epipolar line (for a rectified pair:
            their rows differ by at most this), undistorted pixels. Clean centroids are good
            to ~0.1 px; 2 px leaves room for noise, blur and a calibration slightly off.
        depth_range_mm: ``(near, far)`` distances along both optical axes between which a
            triangulated marker may lie, mm; pairs outside are not the same marker.
        reprojection_gate_px: When a marker's left and right labels are (re)matched, a right
            detection farther than this from the projection of the 3-D prediction cannot be
            its partner, pixels.
        measurement_std_px: Standard deviation of one centroid in one view, pixels; with the
            calibration it gives each triangulated point's covariance (its depth ~10x less
            certain than its lateral position for an 8 mm baseline at 120 mm).
        accel_std_mm: Standard deviation of the unmodelled acceleration of the 3-D
            constant-velocity filter, mm per frame^2.
        initial_velocity_std_mm: Standard deviation of the velocity at first sight, mm per
            frame.
        max_misses: After this many consecutive pairs without a triangulation a marker is
            reported lost (``tracking_ok`` False) and its filter stops extrapolating.
    """

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    epipolar_tol_px: float = 2.0
    depth_range_mm: tuple[float, float] = (10.0, 1000.0)
    reprojection_gate_px: float = 30.0
    measurement_std_px: float = 0.15
    accel_std_mm: float = 2.0
    initial_velocity_std_mm: float = 5.0
    max_misses: int = 5

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, TrackerConfig):
            raise TypeError(
                f"StereoConfig.tracker must be a TrackerConfig, got {type(self.tracker).__name__}"
            )
        for name in (
            "epipolar_tol_px",
            "reprojection_gate_px",
            "measurement_std_px",
            "accel_std_mm",
            "initial_velocity_std_mm",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"StereoConfig.{name} must be > 0, got {getattr(self, name)}")
        near, far = self.depth_range_mm
        if not 0 < near < far:
            raise ValueError(
                f"StereoConfig.depth_range_mm must be (near, far) with 0 < near < far mm, "
                f"got {self.depth_range_mm}"
            )
        if self.max_misses < 1:
            raise ValueError("StereoConfig.max_misses must be >= 1")
