"""Looking at a demonstration: frames, duration, and the error over time (a plot in 2-D)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from tissuerl.costs import SUCCESS_PX2
from tissuerl.demos.loading import _open, track_demonstration
from tissuerl.demos.metadata import DemoError, DemoMetadata
from tissuerl.demos.stereo_loading import open_stereo, track_stereo_demonstration

__all__ = ["ErrorCurve", "error_over_time", "plot_error", "stereo_error_over_time"]


@dataclasses.dataclass
class ErrorCurve:
    """Total error of a demonstration, one value per control period.

    Attributes:
        time_s: Time of each sample, seconds from the first frame.
        error_px2: Total error of the tracked tissue points against the sidecar's targets,
            px²; NaN where a tissue marker was not detected.
        metadata: The demonstration's sidecar.
    """

    time_s: np.ndarray
    error_px2: np.ndarray
    metadata: DemoMetadata


def error_over_time(path: str | Path, *, tissue_class: str = "tissue") -> ErrorCurve:
    """Tracks a demonstration and measures its error against its targets each control period.

    Raises:
        DemoError: the file is unreadable, or its sidecar has no targets.
    """
    path = Path(path)
    meta, frames = _open(path)
    if meta.targets is None:
        raise DemoError(path, "the sidecar has no targets, so there is no error to plot")
    tracked = track_demonstration(frames, meta, path=path)
    k = meta.frames_per_period()
    tissue = tracked.positions[tissue_class][::k]
    err = ((tissue - np.asarray(meta.targets)) ** 2).sum(axis=(-2, -1))
    return ErrorCurve(np.arange(len(err)) * meta.control_period, err, meta)


def plot_error(
    path: str | Path, out: str | Path, *, success_px2: float | None = SUCCESS_PX2
) -> ErrorCurve:
    """Plots a demonstration's error over time into an image file (PNG, SVG, PDF)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve = error_over_time(path)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.semilogy(curve.time_s, curve.error_px2, lw=1.5, label="tracked error")
    if success_px2 is not None:
        ax.axhline(success_px2, color="k", ls="--", lw=1, label=f"success {success_px2:g} px²")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("total error (px²)")
    ax.set_title(Path(path).name)
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return curve


def stereo_error_over_time(
    path: str | Path, *, tissue_class: str = "tissue"
) -> tuple[np.ndarray, np.ndarray, DemoMetadata]:
    """Tracks a stereo demonstration and measures its error against its targets.

    Returns:
        ``(time_s, error_mm2, metadata)``: per control period the time from the first frame,
        seconds, and the total error of the triangulated tissue points against the sidecar's
        ``stereo.targets_mm``, mm² (NaN where a point was not triangulated).

    Raises:
        DemoError: as :func:`~tissuerl.demos.stereo_loading.open_stereo`, or the sidecar
            has no targets.
    """
    path = Path(path)
    meta, cal, pairs = open_stereo(path)
    if meta.stereo.targets_mm is None:
        raise DemoError(path, "the sidecar has no stereo.targets_mm, so there is no error")
    positions, _ = track_stereo_demonstration(pairs, meta, cal, path=path)
    k = meta.frames_per_period()
    tissue = positions[tissue_class][::k]
    err = ((tissue - np.asarray(meta.stereo.targets_mm)) ** 2).sum(axis=(-2, -1))
    return np.arange(len(err)) * meta.control_period, err, meta
