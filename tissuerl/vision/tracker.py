"""Marker tracking: segmentation, label assignment and Kalman smoothing, frame after frame."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

from tissuerl.vision.config import ColorClass, TrackerConfig
from tissuerl.vision.filtering import PointFilter
from tissuerl.vision.segmentation import Blobs, Segmenter, check_frame

__all__ = ["MarkerTracker", "TrackResult"]

_BIG = 1e9  # cost of a gated-out pair; any real pixel distance is far below it


@dataclass(frozen=True)
class TrackResult:
    """What the tracker saw in one frame, per colour class name.

    Attributes:
        positions: [N, 2] float32 filtered ``(u, v)`` per point in the configured order,
            pixels. A missed point carries the filter's prediction; a lost one its last
            estimate; a point never seen (no expected layout) NaN.
        found: [N] bool, the point was detected in this frame.
        lost: [N] bool, the point has not been detected for ``max_misses`` frames or more.
        measured: [N, 2] float32 raw blob centroids, NaN where not found, pixels.
        tracking_ok: No point of any class is lost.
    """

    positions: dict[str, np.ndarray]
    found: dict[str, np.ndarray]
    lost: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]
    tracking_ok: bool


class _ClassTrack:
    """Label and filter state of the points of one colour class."""

    def __init__(self, cls: ColorClass, expected: np.ndarray | None, max_misses: int):
        n = cls.num_points
        self.cls = cls
        self.expected = expected
        self.filters: list[PointFilter | None] = [None] * n
        self.misses = np.zeros(n, np.int64)
        self.started = False
        self.max_misses = max_misses
        self.active = np.zeros(n, bool)  # tracked (not lost) at this frame's prediction
        self.pred = np.full((n, 2), np.nan)
        self.last = np.full((n, 2), np.nan)  # estimates before this frame's prediction

    def position(self, i: int) -> np.ndarray:
        f = self.filters[i]
        return f.position if f is not None else np.full(2, np.nan)


class MarkerTracker:
    """Finds coloured markers in RGB frames and keeps each one's label over time.

    Per frame: colour segmentation with morphology (:class:`Segmenter`), a sub-pixel
    centroid per blob, area limits against specks and distractors; then labelling: the
    first frame after :meth:`reset` against the expected layout, later frames by optimal
    assignment (``scipy.optimize.linear_sum_assignment``) to the predictions of a filterpy
    constant-velocity Kalman filter per point, with a gating distance. A missed point is
    advanced by prediction only; after ``max_misses`` consecutive misses it is reported
    lost and ``tracking_ok`` turns False until it is seen again.

    Args:
        config: Tracker settings; ``None`` uses the paper's green tissue points (4) and
            blue wrists (2).

    Examples:
        >>> import numpy as np
        >>> from tissuerl.vision import MarkerTracker, TrackerConfig
        >>> from tissuerl.vision.synthetic import render_scene
        >>> tissue = np.array([[250.0, 200.0], [350.0, 210.0]])
        >>> robot = np.array([[150.0, 120.0]])
        >>> tracker = MarkerTracker(TrackerConfig.for_counts(num_points=2, num_arms=1))
        >>> tracker.reset(expected={"tissue": tissue, "robot": robot})
        >>> result = tracker.track(render_scene(tissue + 0.4, robot))
        >>> err = np.abs(result.positions["tissue"] - (tissue + 0.4)).max()  # pixels
        >>> bool(err < 0.2), result.found["tissue"].tolist(), result.tracking_ok
        (True, [True, True], True)
    """

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config if config is not None else TrackerConfig()
        self.segmenter = Segmenter(self.config)
        self.reset()

    @property
    def class_names(self) -> tuple[str, ...]:
        """Colour class names, in reporting order."""
        return tuple(c.name for c in self.config.classes)

    def reset(self, expected: Mapping[str, ArrayLike] | None = None) -> None:
        """Forgets all tracks; the next frame is labelled against ``expected``.

        Args:
            expected: Per class name, the [N, 2] expected ``(u, v)`` of its points in the
                order they must be reported, pixels (e.g. the task's initial projection).
                Classes left out are labelled in raster order (by ``v``, then ``u``) of
                their blobs on the first frame where they are seen.
        """
        expected = dict(expected or {})
        unknown = set(expected) - set(self.class_names)
        if unknown:
            raise KeyError(
                f"expected layout names unknown classes {sorted(unknown)}; "
                f"classes are {list(self.class_names)}"
            )
        self._tracks: dict[str, _ClassTrack] = {}
        for cls in self.config.classes:
            ref = expected.get(cls.name)
            if ref is not None:
                ref = np.asarray(ref, np.float64)
                if ref.shape != (cls.num_points, 2) or not np.isfinite(ref).all():
                    raise ValueError(
                        f"expected[{cls.name!r}] must be a finite [{cls.num_points}, 2] array of "
                        f"(u, v) pixels, got shape {ref.shape}"
                    )
            self._tracks[cls.name] = _ClassTrack(cls, ref, self.config.max_misses)

    def detect(self, image: np.ndarray) -> dict[str, Blobs]:
        """Unlabelled blobs per class in ``image`` (no tracking state is touched)."""
        return self.segmenter.detect(image)

    def track(self, image: np.ndarray) -> TrackResult:
        """Tracks one frame.

        Args:
            image: HxWx3 uint8 RGB frame.

        Returns:
            Filtered positions, found and lost flags per class.

        Raises:
            ImageFormatError: ``image`` is not a non-empty HxWx3 uint8 array.
        """
        image = check_frame(image)
        near = {}
        for name, tr in self._tracks.items():
            pred = self._predict(tr)
            # Every point seen last frame: look for each one next to its prediction first.
            if pred is not None and self.config.near_margin_px is not None and not tr.misses.any():
                # Windows span prediction and last estimate: under random actions the
                # velocity is a poor guess and the marker may land near either.
                near[name] = np.stack([pred, tr.last], axis=1)
        blobs = self.segmenter.detect(image, near)
        positions, found, lost, measured = {}, {}, {}, {}
        for name, tr in self._tracks.items():
            dets = blobs[name].centroids
            assigned = self._step(tr, dets)
            n = tr.cls.num_points
            meas = np.full((n, 2), np.nan, np.float32)
            is_found = assigned >= 0
            meas[is_found] = dets[assigned[is_found]]
            positions[name] = np.array([tr.position(i) for i in range(n)], np.float32)
            found[name] = is_found
            lost[name] = tr.misses >= tr.max_misses
            measured[name] = meas
        ok = not any(v.any() for v in lost.values())
        return TrackResult(positions, found, lost, measured, ok)

    @staticmethod
    def _predict(tr: _ClassTrack) -> np.ndarray | None:
        """Advances the filters of tracked (not lost) points one frame.

        Returns:
            [N, 2] predictions (NaN for points not tracked), or None before the first frame.
        """
        if not tr.started:
            tr.active = np.zeros(tr.cls.num_points, bool)
            return None
        tr.active = np.array([f is not None for f in tr.filters]) & (tr.misses < tr.max_misses)
        tr.pred = np.full((tr.cls.num_points, 2), np.nan)
        tr.last = tr.pred.copy()
        for i in np.flatnonzero(tr.active):
            tr.last[i] = tr.filters[i].position
            tr.pred[i] = tr.filters[i].predict()
        return tr.pred

    def _step(self, tr: _ClassTrack, dets: np.ndarray) -> np.ndarray:
        """Labels ``dets`` [K, 2] for one class and updates its filters.

        Returns:
            [N] index of the detection given to each point, -1 where none.
        """
        n, cfg = tr.cls.num_points, self.config
        assigned = np.full(n, -1, np.int64)
        free = np.ones(len(dets), bool)
        if not tr.started:
            tr.started = True
            if tr.expected is not None:
                gate = np.inf if cfg.first_frame_gate_px is None else cfg.first_frame_gate_px
                _assign(tr.expected, np.full(n, gate), dets, np.arange(n), free, assigned)
                for i in range(n):
                    if assigned[i] < 0:
                        # Unseen at start: believe the layout for now, and count a miss.
                        tr.filters[i] = PointFilter(cfg.kalman, tr.expected[i])
                        tr.misses[i] = 1
            else:
                _assign_raster(dets, np.arange(n), free, assigned)
                tr.misses[:] = tr.max_misses  # unseen points stay lost until found
            for i in np.flatnonzero(assigned >= 0):
                tr.filters[i] = PointFilter(cfg.kalman, dets[assigned[i]])
                tr.misses[i] = 0
            return assigned

        active = tr.active
        idx = np.flatnonzero(active)
        if len(idx):
            gates = cfg.gate_px * np.sqrt(1.0 + tr.misses[idx])
            # Costs are distances to the predictions (what keeps crossing markers apart);
            # the gate also accepts detections near the last estimate, so that a sudden
            # stop or reversal, which the constant-velocity prediction overshoots, is
            # still caught.
            _assign(tr.pred[idx], gates, dets, idx, free, assigned, also_near=tr.last[idx])
        # Lost points may be picked up again anywhere: nearest to where they were last
        # believed to be (or expected), else in raster order.
        lost_idx = np.flatnonzero(~active)
        if len(lost_idx) and free.any():
            refs = [
                tr.filters[i].position
                if tr.filters[i] is not None
                else (tr.expected[i] if tr.expected is not None else None)
                for i in lost_idx
            ]
            with_ref = np.array([r is not None for r in refs], bool)
            if with_ref.any():
                ref_pts = np.array([r for r in refs if r is not None])
                _assign(
                    ref_pts, np.full(len(ref_pts), np.inf), dets, lost_idx[with_ref], free, assigned
                )
            if (~with_ref).any():
                _assign_raster(dets, lost_idx[~with_ref], free, assigned)

        for i in range(n):
            j = assigned[i]
            f = tr.filters[i]
            if j >= 0:
                if f is None:
                    tr.filters[i] = PointFilter(cfg.kalman, dets[j])
                elif active[i]:
                    f.update(dets[j])
                else:
                    f.reinit(dets[j])  # a lost track's velocity is stale
                tr.misses[i] = 0
            else:
                tr.misses[i] += 1
                if f is not None and tr.misses[i] >= tr.max_misses:
                    f.freeze()
        return assigned


def _assign(
    refs: np.ndarray,
    gates: np.ndarray,
    dets: np.ndarray,
    slots: np.ndarray,
    free: np.ndarray,
    assigned: np.ndarray,
    also_near: np.ndarray | None = None,
) -> None:
    """Optimal assignment of free detections to reference points within their gates.

    A pair passes the gate when the detection is within the gate of the reference point or
    of ``also_near`` (same shape as ``refs``). Writes into ``assigned[slots]`` and clears
    ``free`` for taken detections.
    """
    cand = np.flatnonzero(free)
    if len(cand) == 0 or len(refs) == 0:
        return
    dist = np.linalg.norm(refs[:, None, :] - dets[cand][None, :, :], axis=-1)
    gated = dist > gates[:, None]
    if also_near is not None:
        near = np.linalg.norm(also_near[:, None, :] - dets[cand][None, :, :], axis=-1)
        gated &= near > gates[:, None]
    rows, cols = linear_sum_assignment(np.where(gated, _BIG, dist))
    for r, c in zip(rows, cols, strict=True):
        if not gated[r, c]:
            assigned[slots[r]] = cand[c]
            free[cand[c]] = False


def _assign_raster(dets: np.ndarray, slots: np.ndarray, free: np.ndarray, assigned: np.ndarray):
    """Gives free detections to ``slots`` in raster order (by v, then u)."""
    cand = np.flatnonzero(free)
    order = cand[np.lexsort((dets[cand, 0], dets[cand, 1]))] if len(cand) else cand
    for s, j in zip(slots, order, strict=False):
        assigned[s] = j
        free[j] = False
