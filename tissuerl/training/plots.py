"""Plots of error against action number (matplotlib, Agg: no display needed)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from tissuerl.costs import SUCCESS_PX2

__all__ = ["plot_error_curves"]


def plot_error_curves(
    curves: Mapping[str, np.ndarray],
    path: str | Path,
    *,
    title: str = "",
    threshold_px2: float | None = SUCCESS_PX2,
    log_y: bool = True,
    band: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
) -> Path:
    """Total error (px²) against action number, one line per curve; writes a PNG.

    Args:
        curves: label -> errors ``[T + 1]`` (index 0 before the first action).
        path: output PNG.
        title: figure title.
        threshold_px2: draw the success threshold as a dashed line (``None``: not drawn).
        log_y: logarithmic error axis (errors span four decades).
        band: label -> (low, high) arrays shaded around that curve (e.g. quartiles).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for label, errors in curves.items():
        y = np.asarray(errors, dtype=float)
        x = np.arange(len(y))
        (line,) = ax.plot(x, np.maximum(y, 1e-2) if log_y else y, label=label, lw=1.5)
        if band is not None and label in band:
            lo, hi = (np.asarray(b, dtype=float) for b in band[label])
            if log_y:
                lo, hi = np.maximum(lo, 1e-2), np.maximum(hi, 1e-2)
            ax.fill_between(np.arange(len(lo)), lo, hi, color=line.get_color(), alpha=0.15)
    if threshold_px2 is not None:
        ax.axhline(threshold_px2, color="k", ls="--", lw=0.8, label=f"{threshold_px2:g} px²")
    if log_y:
        ax.set_yscale("log")
    ax.set_xlabel("action number")
    ax.set_ylabel("total error (px²)")
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
