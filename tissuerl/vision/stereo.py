"""Stereo marker tracking: each view tracked in 2-D, labels matched across views, 3-D smoothing.

Frames and units: pixels ``(u, v)`` = (column, row) with pixel centres at integers; 3-D
positions in **millimetres in the left camera's OpenCV frame** (x right, y down, z forward),
time in frames (one left/right pair per frame). See :mod:`tissuerl.vision.calibration`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from tissuerl.vision.calibration import StereoCalibration, project, triangulate
from tissuerl.vision.config import StereoConfig, TrackerConfig
from tissuerl.vision.filtering import PointFilter3D
from tissuerl.vision.segmentation import ImageFormatError, check_frame
from tissuerl.vision.tracker import MarkerTracker, TrackResult

__all__ = ["StereoObservation", "StereoTracker"]

_BIG = 1e9  # cost of a gated-out pair
_JAC_STEP_PX = 0.1  # pixel step of the numerical Jacobian of triangulation


@dataclass(frozen=True)
class StereoObservation:
    """What the stereo tracker saw in one pair, per colour class name (``"tissue"``, ...).

    Labels are the left view's (the order of the configured classes' points, or of the
    expected layout given to :meth:`StereoTracker.reset`).

    Attributes:
        mm: [N, 3] float64 filtered positions, millimetres in the left camera's frame. A
            marker missing in a view carries the 3-D filter's prediction, a lost one its last
            estimate, one never seen NaN.
        px_left: [N, 2] projections of ``mm`` into the left image, pixels.
        px_right: [N, 2] projections of ``mm`` into the right image, pixels.
        found_left: [N] bool, detected in the left image this frame.
        found_right: [N] bool, detected in the right image (and matched to its left label).
        triangulated: [N] bool, seen in both views and triangulated this frame.
        measured_mm: [N, 3] raw triangulations, NaN where not triangulated, mm.
        lost: [N] bool, not triangulated for ``max_misses`` pairs or more.
        tracking_ok: No marker of any class is lost.
        left: The left view's 2-D tracking result (its own labels and 2-D filters).
        right: The right view's 2-D result, in the right tracker's labels.
        timings_ms: Wall time of the stages of this update (``"left"``, ``"right"``,
            ``"stereo"``: matching, triangulation and 3-D filtering; ``"total"``), ms.
    """

    mm: dict[str, np.ndarray]
    px_left: dict[str, np.ndarray]
    px_right: dict[str, np.ndarray]
    found_left: dict[str, np.ndarray]
    found_right: dict[str, np.ndarray]
    triangulated: dict[str, np.ndarray]
    measured_mm: dict[str, np.ndarray]
    lost: dict[str, np.ndarray]
    tracking_ok: bool
    left: TrackResult
    right: TrackResult
    timings_ms: dict[str, float] = field(default_factory=dict)

    # The names of a single view's TrackResult, so that code written against one (a robot
    # env's tracked camera) reads a stereo observation too: positions are millimetres.
    @property
    def positions(self) -> dict[str, np.ndarray]:
        """``mm``: [N, 3] filtered positions per class, mm."""
        return self.mm

    @property
    def measured(self) -> dict[str, np.ndarray]:
        """``measured_mm``: [N, 3] raw triangulations per class, NaN where not triangulated."""
        return self.measured_mm

    @property
    def found(self) -> dict[str, np.ndarray]:
        """``triangulated``: [N] seen in both views this pair, per class."""
        return self.triangulated

    # The paper's two classes by name, as the envs observe them.
    @property
    def tissue_mm(self) -> np.ndarray:
        """[P, 3] tissue points, mm."""
        return self.mm["tissue"]

    @property
    def robot_mm(self) -> np.ndarray:
        """[A, 3] wrists, mm."""
        return self.mm["robot"]

    @property
    def tissue_px_left(self) -> np.ndarray:
        """[P, 2] tissue points in the left image, pixels."""
        return self.px_left["tissue"]

    @property
    def tissue_px_right(self) -> np.ndarray:
        """[P, 2] tissue points in the right image, pixels."""
        return self.px_right["tissue"]

    @property
    def robot_px_left(self) -> np.ndarray:
        """[A, 2] wrists in the left image, pixels."""
        return self.px_left["robot"]

    @property
    def robot_px_right(self) -> np.ndarray:
        """[A, 2] wrists in the right image, pixels."""
        return self.px_right["robot"]


class _Track3D:
    """Cross-view match and 3-D filter state of the markers of one colour class."""

    def __init__(self, n: int, max_misses: int) -> None:
        self.partner = np.full(n, -1, np.int64)  # right label of each left label, -1 unknown
        self.filters: list[PointFilter3D | None] = [None] * n
        self.misses = np.full(n, max_misses, np.int64)  # never seen: lost until found
        self.max_misses = max_misses

    def positions(self) -> np.ndarray:
        return np.array(
            [f.position if f is not None else np.full(3, np.nan) for f in self.filters]
        ).reshape(-1, 3)


class StereoTracker:
    """Tracks coloured markers in a calibrated stereo pair, in 3-D.

    Per pair: each view is tracked by its own :class:`MarkerTracker` (segmentation, labels
    kept over time by gated assignment to 2-D Kalman predictions); each left label is matched
    to a right label under the epipolar constraint (a right detection within
    ``epipolar_tol_px`` of the left one's epipolar line, its triangulation within
    ``depth_range_mm`` of both cameras) by optimal assignment, near the projection of the 3-D
    prediction when there is one, and the match is kept while it holds; matched pairs are
    triangulated (:func:`~tissuerl.vision.triangulate`) and smoothed by a filterpy
    constant-velocity Kalman filter in 3-D per marker
    (:class:`~tissuerl.vision.filtering.PointFilter3D`), whose measurement covariance is the
    centroid noise carried through the triangulation. A marker missing in either view is
    advanced by the 3-D prediction alone; after ``max_misses`` pairs it is reported lost.

    Args:
        calibration: The stereo pair; images must be its ``image_size``.
        config: Stereo settings, or just the per-view :class:`TrackerConfig` (other stereo
            settings default); ``None`` uses the paper's 4 tissue points and 2 wrists.

    Examples:
        >>> import numpy as np
        >>> from tissuerl.vision import StereoCalibration, StereoTracker, project
        >>> from tissuerl.vision.synthetic import render_scene
        >>> K = np.array([[580.0, 0, 321.5], [0, 580.0, 240.5], [0, 0, 1]])
        >>> cal = StereoCalibration(K, None, K, None, np.eye(3), (-8.0, 0, 0), (644, 482))
        >>> tissue = np.array([[-10.0, 5.0, 120.0], [10.0, 5.0, 120.0]])  # mm, left frame
        >>> robot = np.array([[0.0, -15.0, 100.0]])
        >>> tracker = StereoTracker(cal, TrackerConfig.for_counts(num_points=2, num_arms=1))
        >>> tracker.reset(expected_mm={"tissue": tissue, "robot": robot})
        >>> frames = [
        ...     render_scene(project(cal, tissue, v), project(cal, robot, v), lattice=False)
        ...     for v in ("left", "right")
        ... ]
        >>> obs = tracker.update(*frames)
        >>> bool(np.abs(obs.tissue_mm - tissue).max() < 0.5), obs.triangulated["tissue"].tolist()
        (True, [True, True])
    """

    def __init__(
        self, calibration: StereoCalibration, config: StereoConfig | TrackerConfig | None = None
    ) -> None:
        if not isinstance(calibration, StereoCalibration):
            raise TypeError(
                f"calibration must be a StereoCalibration, got {type(calibration).__name__}"
            )
        if config is None:
            config = StereoConfig()
        elif isinstance(config, TrackerConfig):
            config = StereoConfig(tracker=config)
        self.calibration = calibration
        self.config = config
        self.left_tracker = MarkerTracker(config.tracker)
        self.right_tracker = MarkerTracker(config.tracker)
        self.reset()

    @property
    def class_names(self) -> tuple[str, ...]:
        """Colour class names, in reporting order."""
        return self.left_tracker.class_names

    def reset(self, expected_mm: Mapping[str, ArrayLike] | None = None) -> None:
        """Forgets all tracks, e.g. at an episode's start.

        Args:
            expected_mm: Per class name, the [N, 3] positions where its markers start, in the
                order they must be reported, mm in the left camera's frame (e.g. the task's
                initial state). Both views' trackers then label their first frame against
                its projections, the left and right labels start matched, and the 3-D
                filters start there. Classes left out are labelled in raster order in each
                view and matched across views on the first pair where they are seen.

        Raises:
            KeyError: a class name is unknown.
            ValueError: a layout is not a finite [N, 3] array in front of both cameras.
        """
        expected = dict(expected_mm or {})
        unknown = set(expected) - set(self.class_names)
        if unknown:
            raise KeyError(
                f"expected_mm names unknown classes {sorted(unknown)}; "
                f"classes are {list(self.class_names)}"
            )
        cfg, cal = self.config, self.calibration
        layouts: dict[str, np.ndarray] = {}
        for cls in cfg.tracker.classes:
            if cls.name not in expected:
                continue
            ref = np.asarray(expected[cls.name], np.float64)
            if ref.shape != (cls.num_points, 3) or not np.isfinite(ref).all():
                raise ValueError(
                    f"expected_mm[{cls.name!r}] must be a finite [{cls.num_points}, 3] array of "
                    f"positions in mm, got shape {ref.shape}"
                )
            layouts[cls.name] = ref
        px = {v: {k: project(cal, ref, v) for k, ref in layouts.items()} for v in ("left", "right")}
        for view, layout in px.items():
            for name, p in layout.items():
                if not np.isfinite(p).all():
                    raise ValueError(
                        f"expected_mm[{name!r}] has a point behind the {view} camera (z <= 0 "
                        "in its frame): positions are mm in the left camera's OpenCV frame"
                    )
        self.left_tracker.reset(expected=px["left"])
        self.right_tracker.reset(expected=px["right"])
        self._tracks: dict[str, _Track3D] = {}
        for cls in cfg.tracker.classes:
            tr = _Track3D(cls.num_points, cfg.max_misses)
            if cls.name in layouts:
                tr.partner = np.arange(cls.num_points)
                _, covs = self._measure(px["left"][cls.name], px["right"][cls.name])
                for i, (p, c) in enumerate(zip(layouts[cls.name], covs, strict=True)):
                    tr.filters[i] = self._new_filter(p, c)
                tr.misses[:] = 0
            self._tracks[cls.name] = tr

    def update(self, left_image: np.ndarray, right_image: np.ndarray) -> StereoObservation:
        """Tracks one stereo pair.

        Args:
            left_image: HxWx3 uint8 RGB frame of the left camera, the calibration's size.
            right_image: The right camera's frame taken at the same time.

        Returns:
            Filtered 3-D positions, their projections, and per-view detection flags.

        Raises:
            ImageFormatError: a frame is not HxWx3 uint8 or not of the calibration's size.
        """
        t0 = time.perf_counter()
        w, h = self.calibration.image_size
        frames = []
        for view, image in (("left", left_image), ("right", right_image)):
            image = check_frame(image)
            if image.shape[:2] != (h, w):
                raise ImageFormatError(
                    f"the {view} image is {image.shape[1]} x {image.shape[0]} pixels but the "
                    f"calibration's image_size is {w} x {h}: pass frames of the calibrated "
                    "cameras (or a calibration for this size)"
                )
            frames.append(image)
        res_l = self.left_tracker.track(frames[0])
        t1 = time.perf_counter()
        res_r = self.right_tracker.track(frames[1])
        t2 = time.perf_counter()
        cfg = self.config
        tracks = self._tracks
        ml = {k: res_l.measured[k].astype(np.float64) for k in tracks}
        mr = {k: res_r.measured[k].astype(np.float64) for k in tracks}
        pred = {k: self._predict(tr) for k, tr in tracks.items()}
        pair = {k: np.full(len(tr.filters), -1, np.int64) for k, tr in tracks.items()}
        meas = {k: np.full((len(tr.filters), 3), np.nan) for k, tr in tracks.items()}
        covs = {k: np.zeros((len(tr.filters), 3, 3)) for k, tr in tracks.items()}

        # Standing matches of every class, checked and triangulated in one batch: a pair
        # whose views disagree (off its epipolar line, or out of the depth range) breaks
        # and its left label is matched afresh below.
        keep = {}
        for k, tr in tracks.items():
            idx = np.flatnonzero(_seen(ml[k]) & (tr.partner >= 0))
            keep[k] = idx[_seen(mr[k])[tr.partner[idx]]]
        left = np.concatenate([ml[k][keep[k]] for k in tracks])
        right = np.concatenate([mr[k][tracks[k].partner[keep[k]]] for k in tracks])
        X, C = self._measure(left, right)
        ok = (self.calibration.epipolar_distance(left, right) <= cfg.epipolar_tol_px) & (
            self._in_range(X)
        )
        start = 0
        for k, tr in tracks.items():
            idx, sl = keep[k], slice(start, start + len(keep[k]))
            start += len(idx)
            good, bad = idx[ok[sl]], idx[~ok[sl]]
            pair[k][good] = tr.partner[good]
            meas[k][good], covs[k][good] = X[sl][ok[sl]], C[sl][ok[sl]]
            tr.partner[bad] = -1
            rows, cols = self._rematch(tr, ml[k], mr[k], pred[k])
            if len(rows):
                pair[k][rows] = cols
                meas[k][rows], covs[k][rows] = self._measure(ml[k][rows], mr[k][cols])

        out: dict[str, dict[str, np.ndarray]] = {k: {} for k in ("mm", "fl", "fr", "lost")}
        for k, tr in tracks.items():
            seen = pair[k] >= 0
            for i in np.flatnonzero(seen):
                f = tr.filters[i]
                if f is None:
                    tr.filters[i] = self._new_filter(meas[k][i], covs[k][i])
                elif tr.misses[i] >= tr.max_misses:
                    f.reinit(meas[k][i], covs[k][i])  # a lost track's velocity is stale
                else:
                    f.update(meas[k][i], covs[k][i])
            tr.misses[seen] = 0
            tr.misses[~seen] += 1
            for i in np.flatnonzero(tr.misses == tr.max_misses):
                if tr.filters[i] is not None:
                    tr.filters[i].freeze()
            has = tr.partner >= 0
            found_r = np.zeros(len(has), bool)
            found_r[has] = res_r.found[k][tr.partner[has]]
            out["mm"][k] = tr.positions()
            out["fl"][k] = res_l.found[k].copy()
            out["fr"][k] = found_r
            out["lost"][k] = tr.misses >= tr.max_misses
        # Projections of every class in one call per view.
        every = np.concatenate(list(out["mm"].values()))
        cuts = np.cumsum([len(v) for v in out["mm"].values()])[:-1]
        px = {
            v: dict(zip(tracks, np.split(project(self.calibration, every, v), cuts), strict=True))
            for v in ("left", "right")
        }
        t3 = time.perf_counter()
        timings = {
            "left": (t1 - t0) * 1e3,
            "right": (t2 - t1) * 1e3,
            "stereo": (t3 - t2) * 1e3,
            "total": (t3 - t0) * 1e3,
        }
        return StereoObservation(
            mm=out["mm"],
            px_left=px["left"],
            px_right=px["right"],
            found_left=out["fl"],
            found_right=out["fr"],
            triangulated={k: v >= 0 for k, v in pair.items()},
            measured_mm=meas,
            lost=out["lost"],
            tracking_ok=not any(v.any() for v in out["lost"].values()),
            left=res_l,
            right=res_r,
            timings_ms=timings,
        )

    # -- internals -----------------------------------------------------------------------
    def _new_filter(self, position: np.ndarray, cov: np.ndarray) -> PointFilter3D:
        c = self.config
        return PointFilter3D(c.accel_std_mm, c.initial_velocity_std_mm, position, cov)

    @staticmethod
    def _predict(tr: _Track3D) -> np.ndarray:
        """Advances the 3-D filters of tracked (not lost) markers; [N, 3] predictions, mm
        (NaN for markers not tracked)."""
        pred = np.full((len(tr.filters), 3), np.nan)
        for i, f in enumerate(tr.filters):
            if f is not None and tr.misses[i] < tr.max_misses:
                pred[i] = f.predict()
        return pred

    def _in_range(self, X: np.ndarray) -> np.ndarray:
        near, far = self.config.depth_range_mm
        zr = X @ self.calibration.R[2] + self.calibration.T[2]
        with np.errstate(invalid="ignore"):
            return (near <= X[:, 2]) & (X[:, 2] <= far) & (near <= zr) & (zr <= far)

    def _rematch(
        self, tr: _Track3D, ml: np.ndarray, mr: np.ndarray, pred: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Matches the seen left labels without a standing partner (first sight, or a match
        just broken) to the seen right labels that are nobody's partner, by optimal
        assignment under the epipolar and depth constraints, near the projection of the
        3-D prediction where there is one. Records the new partners.

        Returns:
            ``(rows, cols)``: left labels and the right labels now paired with them.
        """
        cfg, cal = self.config, self.calibration
        n = len(ml)
        rows = np.flatnonzero(_seen(ml) & (tr.partner < 0))
        taken = np.zeros(n, bool)
        taken[tr.partner[tr.partner >= 0]] = True
        cols = np.flatnonzero(_seen(mr) & ~taken)
        if len(rows) == 0 or len(cols) == 0:
            return rows[:0], cols[:0]
        epi = cal.epipolar_distance(ml[rows], mr[cols], all_pairs=True)
        li, rj = np.meshgrid(rows, cols, indexing="ij")
        X = triangulate(cal, ml[li.ravel()], mr[rj.ravel()])
        gated = (epi > cfg.epipolar_tol_px) | ~self._in_range(X).reshape(epi.shape)
        # Both views' trackers label a first frame in the same (layout or raster) order, so
        # equal labels are preferred among pairs that fit about equally well.
        cost = epi + cfg.epipolar_tol_px * (li != rj)
        guess = project(cal, pred[rows], "right")
        has_pred = _seen(guess)
        if has_pred.any():
            reproj = np.linalg.norm(guess[:, None, :] - mr[cols][None], axis=-1)
            gated |= has_pred[:, None] & (reproj > cfg.reprojection_gate_px)
            cost = cost + np.where(has_pred[:, None], reproj, 0.0)
        r, c = linear_sum_assignment(np.where(gated, _BIG, cost))
        ok = ~gated[r, c]
        rows, cols = rows[r[ok]], cols[c[ok]]
        tr.partner[rows] = cols
        return rows, cols

    def _measure(self, ml: np.ndarray, mr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Triangulations [K, 3] (mm) of K pixel pairs and their covariances [K, 3, 3]
        (mm^2) for independent centroid noise of ``measurement_std_px`` per coordinate
        (first-order propagation; the Jacobian from four shifted triangulations, all in one
        ``cv2.triangulatePoints`` call)."""
        k = len(ml)
        if k == 0:
            return np.zeros((0, 3)), np.zeros((0, 3, 3))
        h = _JAC_STEP_PX
        left = np.repeat(ml[None], 5, axis=0)
        right = np.repeat(mr[None], 5, axis=0)
        left[1, :, 0] += h
        left[2, :, 1] += h
        right[3, :, 0] += h
        right[4, :, 1] += h
        X = triangulate(self.calibration, left.reshape(-1, 2), right.reshape(-1, 2))
        X = X.reshape(5, k, 3)
        J = (X[1:] - X[0]).transpose(1, 2, 0) / h  # [K, 3, 4]
        cov = self.config.measurement_std_px**2 * J @ J.transpose(0, 2, 1)
        return X[0], cov + np.eye(3) * 1e-9  # the floor keeps a degenerate pair invertible


def _seen(px: np.ndarray) -> np.ndarray:
    """[N] rows of an [N, D] array that are finite (NaN marks a point not seen)."""
    return np.isfinite(px).all(axis=1)
