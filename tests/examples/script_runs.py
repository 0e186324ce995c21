"""What the script tests share: run a script as a user does (a subprocess from the repository
root) and read back what it leaves behind (``test_scripts.py``, ``test_study_scripts.py``)."""

from __future__ import annotations

import csv
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TINY_MPC = ["--candidates", "100", "--horizon", "2", "--no-progress"]
NUMBER = r"([-+0-9.eE]+|nan|inf)"


def run(script: str, args: list[str], cwd: Path, timeout: float = 300) -> str:
    """Runs ``script`` from the repository root; returns its stdout, failing on a non-zero exit."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run(
        [sys.executable, str(ROOT / script), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd,
    )
    assert proc.returncode == 0, f"{script} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    return proc.stdout


def figure(pattern: str, stdout: str, *, positive: bool = True) -> float:
    """The number that ``pattern`` (one ``NUMBER`` group) finds in ``stdout``: finite, > 0."""
    match = re.search(pattern.replace("NUMBER", NUMBER), stdout, re.MULTILINE)
    assert match, f"no line matching {pattern!r} in:\n{stdout}"
    value = float(match.group(1))
    assert math.isfinite(value) and (value > 0 if positive else value >= 0), match.group(0)
    return value


def printed_json(stdout: str) -> dict:
    """The JSON summary a figure script prints last (torchrl may log lines before it)."""
    text = "\n" + stdout
    return json.loads(text[text.index("\n{\n") :])


def check_png(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"


def read_table(path: Path, rows: int) -> tuple[list[str], list[list[float]]]:
    """Header and numeric rows of a CSV written by a figure script; all cells finite."""
    with open(path, newline="") as f:
        header, *body = list(csv.reader(f))
    assert header[0] == "action" and len(body) == rows
    values = [[float(x) for x in row] for row in body]
    assert all(len(v) == len(header) and all(map(math.isfinite, v)) for v in values)
    assert [v[0] for v in values] == list(range(rows))
    return header, values


def cell_files(study_dir: Path) -> dict[str, bytes]:
    """The cell results of a study directory, as bytes."""
    return {p.name: p.read_bytes() for p in sorted((study_dir / "cells").glob("*.json"))}


def check_report(out: Path, stdout: str, labels: list[str], study: Path) -> str:
    """A study script's report in ``out``: printed whole, a row per method label, both plots,
    and one cell per method in the results directory ``study``; returns its Markdown."""
    markdown = (out / "report.md").read_text()
    assert markdown.strip() in stdout
    for label in labels:
        assert f"| {label} |" in markdown, label
    for name in ("error_curves.png", "success_vs_budget.png"):
        check_png(out / name)
    assert len(cell_files(study)) == len(labels)
    return markdown
