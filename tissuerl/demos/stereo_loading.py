"""From stereo demonstration videos to camera-frame transitions, through vision alone.

A stereo demonstration holds both views side by side in each frame (sidecar format 3) or
one file per view (format 4, :class:`~tissuerl.demos.views.StereoInfo`); either is read as
verified ``(left, right)`` pairs (:class:`~tissuerl.demos.StereoDemonstration`), each pair
tracked by a :class:`~tissuerl.vision.StereoTracker` built from the sidecar's calibration and colour
classes and started from its first-frame layout (mm); positions are the raw triangulations
(the 3-D filter's estimate lags a moving marker), and actions the wrists' measured
displacement over each control period, millimetres in the left camera's frame
(:data:`~tissuerl.frames.CAMERA`). As in 2-D, a transition spanning a frame where a marker
was not triangulated (hidden in a view, or its views do not match under the calibration),
a lost track or a possible label swap is dropped and counted, never bridged.

Before tracking, the first pair is checked for swapped views: markers that triangulate
behind the cameras (negative disparity) when taken as ``(left, right)`` but in front of them
as ``(right, left)`` mean the views were recorded (or, in two files, named) the wrong way
round.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from tensordict import TensorDict

from tissuerl.demos.loading import DemoSummary, FileSummary, _periods_checked
from tissuerl.demos.metadata import DemoError, DemoMetadata
from tissuerl.vision.calibration import CalibrationError, StereoCalibration, triangulate
from tissuerl.vision.config import StereoConfig
from tissuerl.vision.stereo import StereoTracker

__all__ = [
    "check_view_order",
    "load_stereo_demonstrations",
    "open_stereo",
    "track_stereo_demonstration",
]

REASONS = ("lost", "untriangulated", "swap")


def open_stereo(
    path: str | Path, calibration: StereoCalibration | None = None
) -> tuple[DemoMetadata, StereoCalibration, Iterator[tuple[np.ndarray, np.ndarray]]]:
    """Opens a stereo demonstration: its sidecar, its calibration and its verified pairs.

    Args:
        path: The demonstration (``X.mkv`` with a ``X.mkv.json`` sidecar of format 3, both
            views side by side, or 4, the views in ``X.left.mkv`` and ``X.right.mkv``), or
            its sidecar.
        calibration: Use this calibration instead of the sidecar's (e.g. the camera was
            recalibrated); it must be for the views' size.

    Returns:
        The sidecar, the calibration and an iterator of ``(left, right)`` views.

    Raises:
        DemoError: a file or the sidecar is missing or malformed, the sidecar is a 2-D one,
            the calibration is missing, unreadable, altered or for another image size, or
            a video disagrees with the sidecar (or, in two files, with the other view's).
    """
    from tissuerl.demos.stereo_video import StereoDemonstration

    demo = StereoDemonstration(path)
    path, meta = demo.path, demo.metadata
    s = meta.stereo
    if calibration is None:
        from tissuerl.demos.metadata import sidecar_path

        try:
            calibration = s.resolve_calibration(sidecar_path(path))
        except CalibrationError as exc:
            raise DemoError(path, f"bad stereo calibration: {exc}") from exc
    elif not isinstance(calibration, StereoCalibration):
        raise TypeError(f"calibration must be a StereoCalibration, got {type(calibration)}")
    if tuple(calibration.image_size) != (s.view_width, s.view_height):
        w, h = calibration.image_size
        raise DemoError(
            path,
            f"the calibration is for {w}x{h} images but the demonstration's views are "
            f"{s.view_width}x{s.view_height}: pass the calibration of the camera that recorded it",
        )
    demo.check()  # sizes and frame rates against the sidecar, before anything else
    return meta, calibration, demo.pairs()


def _match_count(
    calibration: StereoCalibration, left: np.ndarray, right: np.ndarray, config: StereoConfig
) -> int:
    """Markers of one class matched one-to-one across the views under the epipolar
    constraint, triangulating within the depth range in front of both cameras."""
    if len(left) == 0 or len(right) == 0:
        return 0
    epi = calibration.epipolar_distance(left, right, all_pairs=True)
    li, rj = np.meshgrid(np.arange(len(left)), np.arange(len(right)), indexing="ij")
    X = triangulate(calibration, left[li.ravel()], right[rj.ravel()])
    near, far = config.depth_range_mm
    zr = X @ calibration.R[2] + calibration.T[2]
    with np.errstate(invalid="ignore"):
        front = (near <= X[:, 2]) & (X[:, 2] <= far) & (near <= zr) & (zr <= far)
    ok = (epi <= config.epipolar_tol_px) & front.reshape(epi.shape)
    r, c = linear_sum_assignment(np.where(ok, epi, 1e9))
    return int(ok[r, c].sum())


_SWAP_FIX = {
    "side_by_side": "re-record it as left | right (join_views(left, right))",
    "two_files": "exchange stereo.views.left and stereo.views.right in its sidecar, or "
    "re-record it with each camera's images in its own view's file",
}


def check_view_order(
    path: Path,
    left: np.ndarray,
    right: np.ndarray,
    calibration: StereoCalibration,
    config: StereoConfig,
    layout: str = "side_by_side",
) -> tuple[int, int]:
    """Checks that a pair is ``(left, right)`` as its calibration describes.

    Args:
        layout: The demonstration's layout, for the message (how to fix it).

    Returns:
        Markers matched across the views as recorded and as swapped.

    Raises:
        DemoError: more markers match with the views swapped (the left view holds the
            right camera's: every match has negative disparity), or none match at all.
    """
    from tissuerl.vision.tracker import MarkerTracker

    detector = MarkerTracker(config.tracker)
    blobs_l, blobs_r = detector.detect(left), detector.detect(right)
    found = sum(min(len(blobs_l[n].centroids), len(blobs_r[n].centroids)) for n in blobs_l)
    as_is = swapped = 0
    for name in blobs_l:
        cl = np.asarray(blobs_l[name].centroids, np.float64).reshape(-1, 2)
        cr = np.asarray(blobs_r[name].centroids, np.float64).reshape(-1, 2)
        as_is += _match_count(calibration, cl, cr, config)
        swapped += _match_count(calibration, cr, cl, config)
    if swapped > as_is:
        raise DemoError(
            path,
            f"the views are swapped: with the recorded left view as the left camera, "
            f"{found - as_is} of {found} markers triangulate behind the cameras (negative "
            f"disparity) or off their epipolar lines, and {swapped} match with the views "
            f"exchanged; {_SWAP_FIX[layout]}",
        )
    if found and as_is == 0:
        raise DemoError(
            path,
            f"none of the {found} markers seen in both views of the first pair matches "
            "across the views under the calibration (epipolar lines, depth in front of both "
            "cameras): a wrong calibration, or not a stereo pair",
        )
    return as_is, swapped


def track_stereo_demonstration(
    pairs: Iterator[tuple[np.ndarray, np.ndarray]],
    meta: DemoMetadata,
    calibration: StereoCalibration,
    *,
    path: Path,
    min_separation_px: float = 20.0,
    max_jump_mm: float = 5.0,
    progress: Any = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Tracks every ``(left, right)`` pair of a stereo demonstration.

    Returns:
        Per class the ``[F, N, 3]`` triangulations, mm (NaN where not triangulated), and per
        reason of :data:`REASONS` the ``[F]`` frames it applies to.
    """
    s = meta.stereo
    config = StereoConfig(tracker=meta.tracker_config())
    tracker = StereoTracker(calibration, config)
    try:
        tracker.reset(expected_mm=s.layout_mm or None)
    except ValueError as exc:
        raise DemoError(
            path, f"the sidecar's stereo.layout_mm does not fit the camera: {exc}"
        ) from exc
    names = tracker.class_names
    pos: dict[str, list[np.ndarray]] = {n: [] for n in names}
    bad: dict[str, list[bool]] = {r: [] for r in REASONS}
    prev: dict[str, np.ndarray] = {}
    for i, (left, right) in enumerate(pairs):
        for view in (left, right):
            if view.shape[:2] != (s.view_height, s.view_width):
                raise DemoError(
                    path,
                    f"pair {i} has a {view.shape[1]}x{view.shape[0]} view, the sidecar says "
                    f"{s.view_width}x{s.view_height}",
                )
        if i == 0:
            check_view_order(path, left, right, calibration, config, s.layout)
        obs = tracker.update(left, right)
        untri, swap = False, False
        for n in names:
            m = obs.measured_mm[n]
            untri |= not obs.triangulated[n].all()
            for result in (obs.left, obs.right):  # two markers close in a view may swap
                seen = result.measured[n][result.found[n]].astype(np.float64)
                if len(seen) > 1:
                    d = np.linalg.norm(seen[:, None] - seen[None], axis=-1)
                    swap |= bool((d[np.triu_indices(len(seen), 1)] < min_separation_px).any())
            if n in prev:
                jump = np.linalg.norm(m - prev[n], axis=-1)
                swap |= bool((jump[np.isfinite(jump)] > max_jump_mm).any())
            seen3 = np.isfinite(m).all(axis=1)
            prev[n] = np.where(seen3[:, None], m, prev.get(n, m))
            pos[n].append(m)
        bad["lost"].append(not obs.tracking_ok)
        bad["untriangulated"].append(untri)
        bad["swap"].append(swap)
        if progress is not None:
            progress.update(1)
    return (
        {n: np.stack(v) if v else np.zeros((0, 0, 3)) for n, v in pos.items()},
        {r: np.array(v, bool) for r, v in bad.items()},
    )


def _transitions(
    positions: dict[str, np.ndarray], bad: dict[str, np.ndarray], k: int, tissue: str, robot: str
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Samples every k-th frame; keeps transitions whose whole span is clean."""
    t_pos, r_pos = positions[tissue], positions[robot]
    num = (len(t_pos) - 1) // k
    keep = np.ones(num, bool)
    dropped: Counter[str] = Counter()
    for j in range(num):
        span = slice(j * k, (j + 1) * k + 1)
        for reason in REASONS:  # the first reason found is counted
            if bad[reason][span].any():
                keep[j] = False
                dropped[reason] += 1
                break
    idx = np.flatnonzero(keep) * k
    out = {
        "tissue_mm": t_pos[idx],
        "robot_mm": r_pos[idx],
        "next_tissue_mm": t_pos[idx + k],
        "next_robot_mm": r_pos[idx + k],
    }
    out["action"] = out["next_robot_mm"] - out["robot_mm"]
    return out, dict(dropped)


def _to_tensordict(parts: list[dict[str, np.ndarray]], paths: list[Path]) -> TensorDict:
    def cat(key: str) -> torch.Tensor:
        return torch.as_tensor(np.concatenate([p[key] for p in parts]), dtype=torch.float32)

    td = TensorDict(
        {
            "tissue_mm": cat("tissue_mm"),
            "robot_mm": cat("robot_mm"),
            "action": cat("action"),
            "next": {"tissue_mm": cat("next_tissue_mm"), "robot_mm": cat("next_robot_mm")},
        },
        batch_size=[sum(len(p["action"]) for p in parts)],
    )
    for key, value in td.items(include_nested=True, leaves_only=True):
        if not torch.isfinite(value).all():
            raise DemoError(
                paths[0] if len(paths) == 1 else Path(", ".join(map(str, paths))),
                f"non-finite {key} in kept transitions (a marker never triangulated?)",
            )
    return td


def _extend(buffer: Any, td: TensorDict) -> None:
    """Adds ``td`` to a :class:`~tissuerl.data.MixedReplayBuffer`'s demonstrations (which
    must be in the camera frame), or to any torchrl buffer."""
    if hasattr(buffer, "extend_demos"):
        frame = getattr(buffer, "frame", None)
        if frame is None or frame.name != "camera":
            raise ValueError(
                f"stereo demonstrations are camera-frame transitions (tissue_mm, robot_mm); the "
                f"buffer is in the {getattr(frame, 'name', '?')!r} frame: make it with "
                "MixedReplayBuffer(..., frame=CAMERA)"
            )
        buffer.extend_demos(td)
    else:
        buffer.extend(td)


def load_stereo_demonstrations(
    paths: str | Path | Sequence[str | Path],
    buffer: Any = None,
    calibration: StereoCalibration | None = None,
    control_period: float | None = None,
    *,
    tissue_class: str = "tissue",
    robot_class: str = "robot",
    min_separation_px: float = 20.0,
    max_jump_mm: float = 5.0,
    progress: bool = True,
    verbose: bool = True,
) -> DemoSummary:
    """Turns stereo demonstration videos into camera-frame transitions, and stores them.

    All files are read, tracked and checked before the buffer is touched; it is extended
    once, so a failing file leaves it as it was.

    Args:
        paths: Stereo demonstrations, each ``X.mkv`` with a ``X.mkv.json`` sidecar naming
            the calibration (or the sidecar itself): both views side by side in ``X.mkv``
            (format 3), or one file per view, ``X.left.mkv`` and ``X.right.mkv`` (format 4),
            taken as the sidecar says.
        buffer: A :class:`~tissuerl.data.MixedReplayBuffer` in the camera frame (its
            demonstration buffer is extended), a torchrl replay buffer, or None.
        calibration: Use this stereo calibration for every file instead of each sidecar's.
        control_period: Seconds between samples; default: each sidecar's.
        tissue_class: Colour class of the tissue points.
        robot_class: Colour class of the wrists.
        min_separation_px: Two markers of one class closer than this in either view may swap
            labels: transitions spanning that frame are dropped (``"swap"``).
        max_jump_mm: A marker moving more than this between consecutive frames is taken for
            a label swap (``"swap"``), mm.
        progress: Show a tqdm progress bar over frames.
        verbose: Print the summary.

    Returns:
        The summary (as :func:`~tissuerl.demos.load_demonstrations`'s), its transitions
        float32 mm: ``tissue_mm`` ``[N, P, 3]``, ``robot_mm`` ``[N, A, 3]``, ``action``
        ``[N, A, 3]``, ``("next", ...)``. Dropped transitions by reason: ``"lost"``,
        ``"untriangulated"`` (a marker not triangulated in a frame of the span: hidden in a
        view, or its views disagree under the calibration), ``"swap"``.

    Raises:
        DemoError: a file is missing, unreadable, truncated or damaged, a 2-D demonstration,
            its calibration is missing, invalid or altered, its views are swapped, its two
            view files differ in frame size or count, or its layout is unknown, or it is
            shorter than two control periods; the message names the file and the problem.
        ValueError: no file is given, or the buffer is not in the camera frame.

    Examples:
        >>> from tissuerl.data import MixedReplayBuffer
        >>> from tissuerl.frames import CAMERA
        >>> buffers = MixedReplayBuffer(seed=0, frame=CAMERA)
        >>> summary = load_stereo_demonstrations("demos/stereo_000.mkv", buffers)  # doctest: +SKIP
        >>> len(buffers.demos) == summary.kept  # doctest: +SKIP
        True
    """
    from tqdm.auto import tqdm

    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    if not paths:
        raise ValueError("load_stereo_demonstrations needs at least one file")
    files, parts = [], []
    bar = tqdm(desc="tracking stereo demonstrations", unit="pair", disable=not progress,
               leave=False)  # fmt: skip
    try:
        for path in paths:
            meta, cal, pairs = open_stereo(path, calibration)
            k = _periods_checked(path, meta, control_period, (tissue_class, robot_class))
            bar.total = (bar.total or 0) + meta.num_frames
            bar.refresh()
            positions, bad = track_stereo_demonstration(
                pairs, meta, cal, path=path, min_separation_px=min_separation_px,
                max_jump_mm=max_jump_mm, progress=bar,
            )  # fmt: skip
            arrays, dropped = _transitions(positions, bad, k, tissue_class, robot_class)
            if parts and [arrays[x].shape[1:] for x in ("tissue_mm", "robot_mm")] != [
                parts[0][x].shape[1:] for x in ("tissue_mm", "robot_mm")
            ]:
                raise DemoError(
                    path, f"its point counts differ from {files[0].path}'s; load one task's "
                    "demonstrations together",
                )  # fmt: skip
            files.append(FileSummary(path, len(bad["lost"]), k, len(arrays["action"]), dropped))
            parts.append(arrays)
    finally:
        bar.close()
    td = _to_tensordict(parts, paths)
    summary = DemoSummary(files=files, transitions=td, buffer=buffer)
    if buffer is not None and td.shape[0] > 0:
        _extend(buffer, td)
    if verbose:
        print(summary)
    return summary
