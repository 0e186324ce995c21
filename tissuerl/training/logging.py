"""Feedback while a run goes: per-action CSV logs (torchrl ``CSVLogger``) and a progress bar."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from torchrl.record.loggers.csv import CSVLogger

__all__ = ["RunLog", "SCALARS"]

#: What every loop logs per action (NaN where it does not apply).
SCALARS = ("error_px2", "h_star", "epsilon", "step_px", "loss", "explored")


class RunLog:
    """One row per action: written through torchrl's ``CSVLogger`` and kept in memory.

    ``CSVLogger`` writes ``<out_dir>/<name>/scalars/<scalar>.csv`` (``step,value`` lines,
    step = action number). :meth:`write_table` also writes all scalars side by side in
    ``<out_dir>/<name>.csv`` for reading and plotting. On resume (``resume_at``), rows logged
    after the checkpoint's action are dropped from the CSV files so that the resumed run
    continues them without duplicates.

    Args:
        out_dir: folder of the logs; ``None`` keeps rows in memory only.
        name: experiment name (a sub-folder of ``out_dir``).
        total: expected number of actions (for the progress bar).
        progress: show a ``tqdm`` bar with error, epsilon and h*.
        resume_at: continue a run checkpointed at this action number.

    Examples:
        >>> log = RunLog(None, "demo", progress=False)
        >>> log.log(1, error_px2=120.0, h_star=3)
        >>> log.rows[0]["error_px2"]
        120.0
    """

    def __init__(
        self,
        out_dir: str | Path | None,
        name: str,
        *,
        total: int | None = None,
        progress: bool = True,
        resume_at: int | None = None,
    ) -> None:
        self.name = name
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.rows: list[dict] = []
        self.logger = None
        if self.out_dir is not None:
            scalars = self.out_dir / name / "scalars"
            if resume_at is not None and scalars.exists():
                self.rows = _truncate(scalars, resume_at)
            elif scalars.exists():
                for f in scalars.glob("*.csv"):
                    f.unlink()  # a fresh run must not append to an old one's files
            self.logger = CSVLogger(name, log_dir=str(self.out_dir))
        self.bar = None
        if progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, desc=name, initial=resume_at or 0, dynamic_ncols=True)

    def log(self, action: int, **scalars: float) -> None:
        """Logs the scalars of action number ``action`` (1-based)."""
        row = {"action": int(action)}
        for key, value in scalars.items():
            value = math.nan if value is None else float(value)
            row[key] = value
            if self.logger is not None:
                self.logger.log_scalar(key, value, step=int(action))
        self.rows.append(row)
        if self.bar is not None:
            self.bar.n = int(action)
            post = {k: _fmt(row[k]) for k in ("error_px2", "epsilon", "h_star") if k in row}
            self.bar.set_postfix(post, refresh=True)

    def column(self, key: str) -> list[float]:
        return [r.get(key, math.nan) for r in self.rows]

    def write_table(self, path: str | Path | None = None) -> Path | None:
        """Writes every row as one CSV (default ``<out_dir>/<name>.csv``); returns its path."""
        if path is None:
            if self.out_dir is None:
                return None
            path = self.out_dir / f"{self.name}.csv"
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        keys = ["action"] + sorted({k for r in self.rows for k in r} - {"action"})
        with open(path, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=keys, restval="nan")
            writer.writeheader()
            writer.writerows(self.rows)
        return path

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        if self.logger is not None:
            for fd in self.logger.experiment.files.values():
                fd.close()
            self.logger.experiment.files.clear()


def _fmt(x: float) -> str:
    return "nan" if math.isnan(x) else f"{x:.3g}"


def _truncate(scalars: Path, resume_at: int) -> list[dict]:
    """Drops CSV rows after ``resume_at`` in place; returns the kept rows merged by action."""
    merged: dict[int, dict] = {}
    for f in sorted(scalars.glob("*.csv")):
        kept = []
        for line in f.read_text().splitlines():
            step, value = line.split(",")
            if int(step) <= resume_at:
                kept.append(line)
                merged.setdefault(int(step), {"action": int(step)})[f.stem] = float(value)
        f.write_text("".join(k + "\n" for k in kept))
    return [merged[k] for k in sorted(merged)]
