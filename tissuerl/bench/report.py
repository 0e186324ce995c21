"""The results of a study as a table (Markdown and CSV) and plots, from its results directory.

Per task and method (each of a method's evaluations is a row), pooled over seeds and
held-out targets: the success rate with its 95 % Wilson interval, the median number of actions
of the successful episodes, the steady-state error, and the wall time per cell; on tasks
observed through vision, what the camera hid (marker-frames without a detection, and the
episodes with any) and how often a label sat on the wrong marker. Plots: the median error
against the action number, and the success rate against the action budget.

Errors are in each task's unit: px² on the paper's image tasks, mm² on a 3-D task in a camera
frame (a row's ``unit``; its CSV column is ``steady_error_mm2`` where the 2-D tasks' is
``steady_error_px2``).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from tissuerl.bench.runner import read_cells

__all__ = ["report", "summarise"]

#: Actions at the end of an episode averaged for the steady-state error of episodes that run
#: on after success (``Study(stop_on_success=False)``), as the paper's Fig. 7 reads it.
STEADY_TAIL = 50


def _wilson(k: int, n: int) -> tuple[float, float]:
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _steady(errors: list[float], stop_on_success: bool) -> float:
    after = errors[1:] or errors
    return float(after[-1] if stop_on_success else np.mean(after[-STEADY_TAIL:]))


def _padded(curves: list[list[float]], length: int) -> np.ndarray:
    """Error curves padded with their last value to ``[episodes, length + 1]``."""
    out = np.empty((len(curves), length + 1))
    for i, c in enumerate(curves):
        out[i, : len(c)] = c[: length + 1]
        out[i, len(c) :] = c[-1]
    return out


def summarise(out: str | Path) -> tuple[dict, list[dict], list[dict]]:
    """``(study, rows, failed cells)`` of a results directory; a row per task and evaluation,
    with its episodes' curves under ``"_curves"`` and success actions under ``"_actions"``."""
    out = Path(out)
    study = json.loads((out / "study.json").read_text())
    cells = read_cells(out)
    groups: dict[tuple[str, str], dict] = {}
    failed = []
    order = {m: i for i, m in enumerate(study["methods"])}
    for cell in sorted(
        cells.values(),
        key=lambda c: (c["cell"]["task"], order.get(c["cell"]["label"], 1e9), c["cell"]["seed"]),
    ):
        spec = cell["cell"]
        if cell["status"] != "ok":
            failed.append({"key": cell["key"], "error": cell.get("error", "")})
            continue
        for label, ep in cell["evaluations"].items():
            g = groups.setdefault((spec["task"], label), {"cells": 0, "episodes": [],
                                                           "wall": [], "learn": [],
                                                           "tracking": []})  # fmt: skip
            g["tracking"] += ep.get("tracking", [])
            g["cells"] += 1
            g["wall"].append(cell["wall_s"])
            g["learn"].append(cell.get("learn_s", 0.0))
            g["unit"] = ep.get("unit", "px")  # records without one are the image tasks'
            for i, action in enumerate(ep["success_action"]):
                g["episodes"].append((action, ep["errors"][i], spec["stop_on_success"]))
    tasks = {t: i for i, t in enumerate(study["tasks"])}
    rows = []
    for (task, label), g in sorted(groups.items(), key=lambda kv: tasks.get(kv[0][0], 1e9)):
        actions = np.asarray([a for a, _, _ in g["episodes"]])
        ok = actions[actions >= 0]
        n, k = len(actions), len(ok)
        low, high = _wilson(k, n)
        steady = [_steady(e, stop) for _, e, stop in g["episodes"]]
        unit = g["unit"]
        rows.append({
            "task": task, "method": label, "cells": g["cells"], "episodes": n, "successes": k,
            "success_rate": k / n, "ci_low": low, "ci_high": high,
            "median_actions": float(np.median(ok)) if k else None,
            f"steady_error_{unit}2": float(np.median(steady)),
            "wall_s_per_cell": float(np.mean(g["wall"])),
            "learn_s_per_cell": float(np.mean(g["learn"])),
            "_curves": [e for _, e, _ in g["episodes"]], "_actions": actions, "_unit": unit,
        })  # fmt: skip
        if g["tracking"]:
            rows[-1].update(_tracking(g["tracking"]))
    return study, rows, failed


def _tracking(episodes: list[dict]) -> dict:
    """What vision lost over a row's episodes (:class:`tissuerl.vision.TrackingAudit`)."""
    return {
        "hidden_marker_frames": int(sum(e["hidden"] for e in episodes)),
        "episodes_with_hidden": int(sum(e["hidden"] > 0 for e in episodes)),
        "swapped_frames": int(sum(e["swapped"] for e in episodes)),
        "worst_track_error_px": float(max(e["worst_px"] for e in episodes)),
    }


_TIMING = ("wall_s_per_cell", "learn_s_per_cell")


def _csv(rows: list[dict], timing: bool) -> str:
    names = dict.fromkeys(c for r in rows for c in r)  # tracking columns: vision rows only
    cols = [c for c in names if not c.startswith("_") and (timing or c not in _TIMING)]
    buf = io.StringIO()
    w = csv.DictWriter(buf, cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: (f"{v:.6g}" if isinstance(v, float) else v) for c, v in r.items()})
    return buf.getvalue()


def _markdown(study: dict, rows: list[dict], failed: list[dict], timing: bool) -> str:
    seeds, targets = len(study["seeds"]), study["targets"]
    tracked = any("swapped_frames" in r for r in rows)
    units = sorted({r["_unit"] for r in rows}) or ["px"]
    # one unit: in the header, as ever; tasks in px and in mm side by side: on each value
    error_head = f"{units[0]}²" if len(units) == 1 else "(task's unit)"
    lines = [
        f"# Study `{study.get('name', 'study')}`",
        "",
        f"{seeds} seed(s) x {targets} held-out targets (episode seeds from "
        f"{study['target_seed']}), at most {study['actions']} actions; success is the task's "
        "own threshold (plus the target's floor where targets may be unreachable).",
        "",
        "| task | method | success | 95 % CI | actions (median of successes) "
        f"| steady-state error {error_head} (median) |"
        + (
            " hidden marker-frames (episodes) | swapped frames | worst tracking px |"
            if tracked
            else ""
        )
        + (" wall s / cell |" if timing else ""),
        "| --- | --- | --- | --- | --- | --- |"
        + (" --- | --- | --- |" if tracked else "")
        + (" --- |" if timing else ""),
    ]
    for r in rows:
        med = "-" if r["median_actions"] is None else f"{r['median_actions']:.0f}"
        unit = r["_unit"]
        error = f"{r[f'steady_error_{unit}2']:.1f}" + (f" {unit}²" if len(units) > 1 else "")
        line = (
            f"| `{r['task']}` | {r['method']} | {r['success_rate']:.0%} "
            f"({r['successes']}/{r['episodes']}) | {r['ci_low']:.0%}-{r['ci_high']:.0%} "
            f"| {med} | {error} |"
        )
        if tracked:
            line += (
                f" {r['hidden_marker_frames']} ({r['episodes_with_hidden']}) "
                f"| {r['swapped_frames']} | {r['worst_track_error_px']:.1f} |"
                if "swapped_frames" in r
                else " - | - | - |"
            )
        lines.append(line + (f" {r['wall_s_per_cell']:.0f} |" if timing else ""))
    if failed:
        lines += ["", f"{len(failed)} failed cell(s):", ""]
        lines += [f"- `{f['key']}`: {f['error'].splitlines()[0] if f['error'] else ''}"
                  for f in failed]  # fmt: skip
    return "\n".join(lines) + "\n"


def _plots(study: dict, rows: list[dict], dest: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in rows))
    length = study["actions"]
    paths = []
    units = {r["task"]: r["_unit"] for r in rows}
    for name, ylabel in (("error_curves", "median error, {}²"), ("success_vs_budget", "success")):
        fig, axes = plt.subplots(1, len(tasks), figsize=(4.5 * len(tasks), 3.6), squeeze=False)
        for ax, task in zip(axes[0], tasks, strict=True):
            for r in (r for r in rows if r["task"] == task):
                if name == "error_curves":
                    ax.plot(np.median(_padded(r["_curves"], length), 0), label=r["method"])
                    ax.set_yscale("log")
                else:
                    a = r["_actions"]
                    budget = np.arange(length + 1)
                    rate = [(a >= 0) & (a <= b) for b in budget]
                    ax.plot(budget, np.mean(rate, 1), label=r["method"])
                    ax.set_ylim(-0.02, 1.02)
            ax.set(title=task, xlabel="action" if name == "error_curves" else "action budget",
                   ylabel=ylabel.format(units[task]))  # fmt: skip
            ax.grid(alpha=0.3)
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=min(3, len(labels)), fontsize=8)
        fig.tight_layout(rect=(0, 0.06 * ((len(labels) + 2) // 3), 1, 1))
        path = dest / f"{name}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")  # the legend may be wider than the axes
        plt.close(fig)
        paths.append(path)
    return paths


def report(out: str | Path, dest: str | Path | None = None, *, timing: bool = True) -> str:
    """Write ``report.md``, ``report.csv``, ``error_curves.png`` and ``success_vs_budget.png``
    of the results directory ``out`` into ``dest`` (default: ``out``); returns the Markdown.

    Args:
        timing: include the wall-time columns (off, two runs of one study give equal files).

    Raises:
        FileNotFoundError: ``out`` holds no study.
    """
    out = Path(out)
    if not (out / "study.json").exists():
        raise FileNotFoundError(f"{out} holds no study (no study.json): is it a results dir?")
    dest = Path(dest) if dest is not None else out
    dest.mkdir(parents=True, exist_ok=True)
    study, rows, failed = summarise(out)
    text = _markdown(study, rows, failed, timing)
    (dest / "report.md").write_text(text)
    if rows:
        (dest / "report.csv").write_text(_csv(rows, timing))
        _plots(study, rows, dest)
    return text
