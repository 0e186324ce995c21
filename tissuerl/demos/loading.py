"""From demonstration videos to transitions in a replay buffer, through vision alone.

Every frame is tracked (:class:`~tissuerl.vision.MarkerTracker`, labelled on the first frame
by the sidecar's layout); frames are sampled every control period; positions are the raw
blob centroids (the Kalman estimate lags a moving marker), the tissue velocity and the robot
input are differences of positions one control period apart. A transition that spans a frame
where a marker was not detected (occluded, lost) or where a label may have changed hands
(two markers of a class too close together, or a jump no marker makes in a frame) is dropped
and counted: never bridged with the filter's prediction into a fake transition.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict

from tissuerl.demos.metadata import DemoError, DemoMetadata
from tissuerl.vision.tracker import MarkerTracker

__all__ = ["DemoSummary", "FileSummary", "load_demonstrations", "track_demonstration"]

KEYS = ("tissue_px", "robot_px", "action", ("next", "tissue_px"), ("next", "robot_px"))


@dataclasses.dataclass
class FileSummary:
    """What loading made of one demonstration file.

    Attributes:
        path: The file.
        frames: Frames read.
        frames_per_period: Frames per control period (the sampling stride).
        kept: Transitions kept.
        dropped: Dropped transitions by reason: ``"lost"`` (the tracker lost a marker: not
            seen for ``max_misses`` frames), ``"occluded"`` (a marker not detected in a frame
            the transition spans), ``"swap"`` (labels may have changed hands); for stereo
            demonstrations ``"untriangulated"`` (a marker not triangulated in a frame the
            transition spans) instead of ``"occluded"``.
    """

    path: Path
    frames: int
    frames_per_period: int
    kept: int
    dropped: dict[str, int]


@dataclasses.dataclass
class DemoSummary:
    """What :func:`load_demonstrations` did.

    Attributes:
        files: Per-file summaries, in the order given.
        transitions: All kept transitions, ``[N]`` (``tissue_px`` ``[N, P, 2]``, ``robot_px``
            ``[N, A, 2]``, ``action`` ``[N, A, 2]``, ``("next", ...)``), float32 pixels; from
            stereo demonstrations ``tissue_mm``, ``robot_mm``, ``action`` ``[N, ., 3]``, mm.
        buffer: The buffer that was extended, or None.
    """

    files: list[FileSummary]
    transitions: TensorDict
    buffer: Any = None

    @property
    def frames_read(self) -> int:
        """Frames decoded over all files."""
        return sum(f.frames for f in self.files)

    @property
    def kept(self) -> int:
        """Transitions kept over all files."""
        return sum(f.kept for f in self.files)

    @property
    def dropped(self) -> dict[str, int]:
        """Dropped transitions by reason, over all files."""
        total: Counter[str] = Counter()
        for f in self.files:
            total.update(f.dropped)
        return dict(total)

    @property
    def num_dropped(self) -> int:
        """Dropped transitions over all files."""
        return sum(self.dropped.values())

    def __str__(self) -> str:
        lines = [
            f"{len(self.files)} demonstration(s): {self.frames_read} frames read, "
            f"{self.kept} transitions kept, {self.num_dropped} dropped"
            + (f" ({_reasons(self.dropped)})" if self.num_dropped else "")
        ]
        for f in self.files:
            d = sum(f.dropped.values())
            lines.append(
                f"  {f.path}: {f.frames} frames, every {f.frames_per_period}, {f.kept} kept, "
                f"{d} dropped" + (f" ({_reasons(f.dropped)})" if d else "")
            )
        return "\n".join(lines)


def _reasons(d: dict[str, int]) -> str:
    return ", ".join(f"{k}: {v}" for k, v in sorted(d.items()))


@dataclasses.dataclass
class _Tracked:
    positions: dict[str, np.ndarray]  # per class [F, N, 2] measured centroids (NaN unseen)
    bad: dict[str, np.ndarray]  # per reason [F] bool


def track_demonstration(
    frames: Iterable[np.ndarray],
    metadata: DemoMetadata,
    *,
    path: Path,
    min_separation_px: float = 20.0,
    max_jump_px: float = 30.0,
    progress: Any = None,
) -> _Tracked:
    """Tracks every frame; returns per-frame centroids and per-frame problem flags."""
    tracker = MarkerTracker(metadata.tracker_config())
    tracker.reset(expected=metadata.layout or None)
    names = tracker.class_names
    pos: dict[str, list[np.ndarray]] = {n: [] for n in names}
    lost, occluded, swap = [], [], []
    prev: dict[str, np.ndarray] = {}
    for i, frame in enumerate(frames):
        if frame.shape[:2] != (metadata.height, metadata.width):
            raise DemoError(
                path,
                f"frame {i} is {frame.shape[1]}x{frame.shape[0]}, the sidecar says "
                f"{metadata.width}x{metadata.height}",
            )
        result = tracker.track(frame)
        lost.append(not result.tracking_ok)
        occ, sw = False, False
        for n in names:
            m = result.measured[n].astype(np.float64)
            found = result.found[n]
            occ |= not found.all()
            if found.sum() > 1:
                seen = m[found]
                dist = np.linalg.norm(seen[:, None] - seen[None], axis=-1)
                sw |= bool((dist[np.triu_indices(len(seen), 1)] < min_separation_px).any())
            if n in prev:
                jump = np.linalg.norm(m - prev[n], axis=-1)
                sw |= bool((jump[np.isfinite(jump)] > max_jump_px).any())
            prev[n] = np.where(found[:, None], m, prev.get(n, m))
            pos[n].append(m)
        occluded.append(occ)
        swap.append(sw)
        if progress is not None:
            progress.update(1)
    return _Tracked(
        positions={n: np.stack(v) if v else np.zeros((0, 0, 2)) for n, v in pos.items()},
        bad={
            "lost": np.array(lost, bool),
            "occluded": np.array(occluded, bool),
            "swap": np.array(swap, bool),
        },
    )


def _transitions(
    tracked: _Tracked, k: int, tissue: str, robot: str
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Samples every k-th frame; keeps transitions whose whole span is clean."""
    t_pos, r_pos = tracked.positions[tissue], tracked.positions[robot]
    num = (len(t_pos) - 1) // k
    keep = np.ones(num, bool)
    dropped: Counter[str] = Counter()
    for j in range(num):
        span = slice(j * k, (j + 1) * k + 1)
        for reason in ("lost", "occluded", "swap"):  # the first reason found is counted
            if tracked.bad[reason][span].any():
                keep[j] = False
                dropped[reason] += 1
                break
    idx = np.flatnonzero(keep) * k
    out = {
        "tissue_px": t_pos[idx],
        "robot_px": r_pos[idx],
        "next_tissue_px": t_pos[idx + k],
        "next_robot_px": r_pos[idx + k],
    }
    out["action"] = out["next_robot_px"] - out["robot_px"]
    return out, dict(dropped)


def _mapped(tracked: _Tracked, homography: np.ndarray) -> _Tracked:
    """``tracked`` with every class's positions in the other camera's pixels."""
    from tissuerl.vision import map_px

    positions = {name: map_px(homography, pos) for name, pos in tracked.positions.items()}
    return dataclasses.replace(tracked, positions=positions)


def _open(path: Path) -> tuple[DemoMetadata, Iterator[np.ndarray]]:
    from tissuerl.demos.metadata import sidecar_path

    # A two-file stereo demonstration is its sidecar and two view files, no file of its own.
    if not path.exists() and not sidecar_path(path).is_file():
        raise DemoError(path, "no such file")
    if path.suffix.lower() == ".bag":
        from tissuerl.demos.rosbag import BagDemonstration

        demo = BagDemonstration(path)
    else:
        from tissuerl.demos.video import Demonstration

        meta = DemoMetadata.read(sidecar_path(path), video=path)
        if meta.is_stereo:
            raise DemoError(
                path,
                f"a stereo demonstration ({meta.stereo.layout}, positions in mm): load it "
                "with load_stereo_demonstrations",
            )
        demo = Demonstration(path, meta)
        demo.check()  # size and frame rate against the sidecar, before anything else
    return demo.metadata, demo.frames()


def load_demonstrations(
    paths: str | Path | Sequence[str | Path],
    buffer: Any = None,
    control_period: float | None = None,
    *,
    tissue_class: str = "tissue",
    robot_class: str = "robot",
    min_separation_px: float = 20.0,
    max_jump_px: float = 30.0,
    homography: np.ndarray | None = None,
    progress: bool = True,
    verbose: bool = True,
) -> DemoSummary:
    """Turns demonstration files into transitions, and extends a replay buffer with them.

    All files are read, tracked and checked before the buffer is touched; it is extended once,
    so a failing file leaves it as it was.

    Args:
        paths: Demonstration videos (``.mkv`` with a ``.mkv.json`` sidecar) or ROS 1 bags
            (``.bag`` with a ``.bag.json`` sidecar; see :mod:`tissuerl.demos.rosbag`).
        buffer: A torchrl ``ReplayBuffer``/``TensorDictReplayBuffer`` to extend, or None.
        control_period: Seconds between samples; default: each sidecar's control period.
            Must be a whole number of frames.
        tissue_class: Colour class of the tissue points.
        robot_class: Colour class of the wrists.
        min_separation_px: Two markers of one class closer than this (centre to centre) may
            swap labels: the transitions spanning that frame are dropped (``"swap"``). Two
            touching markers merge into one rejected blob and count as occluded instead.
        max_jump_px: A marker moving more than this between consecutive frames is taken for a
            label swap (``"swap"``).
        homography: ``[3, 3]``, for demonstrations recorded by another camera than the one
            the learner will control through: every tracked position (so every action) is
            mapped through it into that camera's pixels (:func:`demo_homography` makes one);
            the checks above are made in the recorded images first. None: as recorded.
        progress: Show a tqdm progress bar over frames.
        verbose: Print the summary.

    Returns:
        The summary, with the transitions (float32 pixels, batch first).

    Raises:
        DemoError: a file is missing, unreadable, truncated, shorter than two control periods,
            disagrees with its sidecar, or is a stereo demonstration (load those with
            :func:`~tissuerl.demos.load_stereo_demonstrations`); the message names the file
            and the problem.
        ValueError: no file is given, or ``homography`` is not a finite ``[3, 3]`` array.

    Examples:
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000))
        >>> paths = sorted(Path("demos").glob("*.mkv"))
        >>> summary = load_demonstrations(paths, buffer)  # doctest: +SKIP
        >>> len(buffer) == summary.kept  # doctest: +SKIP
        True
    """
    from tqdm.auto import tqdm

    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, Path)) else paths)]
    if not paths:
        raise ValueError("load_demonstrations needs at least one file")
    if homography is not None:
        homography = np.asarray(homography, np.float64)
        if homography.shape != (3, 3) or not np.isfinite(homography).all():
            raise ValueError(
                f"load_demonstrations: homography must be a finite [3, 3] array, got shape "
                f"{homography.shape}"
            )
    files, parts = [], []
    bar = tqdm(desc="tracking demonstrations", unit="frame", disable=not progress, leave=False)
    try:
        for path in paths:
            meta, frames = _open(path)
            k = _periods_checked(path, meta, control_period, (tissue_class, robot_class))
            bar.total = (bar.total or 0) + meta.num_frames
            bar.refresh()
            tracked = track_demonstration(frames, meta, path=path, progress=bar,
                                          min_separation_px=min_separation_px,
                                          max_jump_px=max_jump_px)  # fmt: skip
            if homography is not None:
                tracked = _mapped(tracked, homography)
            arrays, dropped = _transitions(tracked, k, tissue_class, robot_class)
            if parts:
                _check_same_counts(path, arrays, parts[0], files[0].path)
            frames_read = len(tracked.bad["occluded"])
            files.append(FileSummary(path, frames_read, k, len(arrays["action"]), dropped))
            parts.append(arrays)
    finally:
        bar.close()
    td = _to_tensordict(parts)
    _validate(td, files)
    summary = DemoSummary(files=files, transitions=td, buffer=buffer)
    if buffer is not None and td.shape[0] > 0:
        buffer.extend(td)
    if verbose:
        print(summary)
    return summary


def _periods_checked(
    path: Path, meta: DemoMetadata, control_period: float | None, classes: tuple[str, ...]
) -> int:
    """Frames per control period of a file whose sidecar has the classes and two periods."""
    for name in classes:
        try:
            meta.class_named(name)
        except KeyError as exc:
            raise DemoError(path, str(exc.args[0])) from exc
    try:
        k = meta.frames_per_period(control_period)
    except ValueError as exc:
        raise DemoError(path, str(exc)) from exc
    if meta.num_frames < 2 * k + 1:
        raise DemoError(
            path,
            f"too short: {meta.num_frames} frames ({meta.duration_s:g} s at {meta.fps:g} "
            f"fps) hold fewer than two control periods ({2 * k + 1} frames at {k} per period)",
        )
    return k


def _check_same_counts(
    path: Path, arrays: dict[str, np.ndarray], first: dict[str, np.ndarray], first_path: Path
) -> None:
    """Files of one load must have the same point counts (one task's demonstrations)."""
    keys = ("tissue_px", "robot_px")
    if [arrays[k].shape[1:] for k in keys] != [first[k].shape[1:] for k in keys]:
        raise DemoError(
            path,
            f"its point counts {arrays['tissue_px'].shape[1]} tissue / "
            f"{arrays['robot_px'].shape[1]} robot differ from {first_path}'s; load "
            "demonstrations of one task together",
        )


def _to_tensordict(parts: list[dict[str, np.ndarray]]) -> TensorDict:
    def cat(key: str) -> torch.Tensor:
        return torch.as_tensor(np.concatenate([p[key] for p in parts]), dtype=torch.float32)

    n = sum(len(p["action"]) for p in parts)
    return TensorDict(
        {
            "tissue_px": cat("tissue_px"),
            "robot_px": cat("robot_px"),
            "action": cat("action"),
            "next": {"tissue_px": cat("next_tissue_px"), "robot_px": cat("next_robot_px")},
        },
        batch_size=[n],
    )


def _validate(td: TensorDict, files: list[FileSummary]) -> None:
    for key in KEYS:
        value = td.get(key)
        if value.dtype != torch.float32 or value.ndim != 3 or value.shape[-1] != 2:
            raise RuntimeError(f"internal error: transitions[{key!r}] has shape {value.shape}")
        if not torch.isfinite(value).all():
            bad = [str(f.path) for f in files]
            raise DemoError(
                Path(bad[0]) if len(bad) == 1 else Path(", ".join(bad)),
                f"non-finite {key} in kept transitions (a marker never seen?)",
            )
