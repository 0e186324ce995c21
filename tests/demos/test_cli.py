"""The ``tissuerl-demo`` command line: inspect, load, to-bag, errors."""

from __future__ import annotations

import subprocess
import sys

from tissuerl.demos.cli import main


def test_inspect_prints_and_plots(scripted, tmp_path, capsys):
    plot = tmp_path / "error.png"
    assert main(["inspect", str(scripted.demonstration.path), "--plot", str(plot)]) == 0
    out = capsys.readouterr().out
    m = scripted.demonstration.metadata
    assert f"{m.num_frames} frames" in out and f"{m.duration_s:.1f} s" in out
    assert "error: start" in out
    assert plot.stat().st_size > 1000 and plot.read_bytes()[:4] == b"\x89PNG"


def test_load_and_to_bag(scripted, tmp_path, capsys):
    path = str(scripted.demonstration.path)
    bag = tmp_path / "demo.bag"
    assert main(["to-bag", path, str(bag)]) == 0
    assert main(["load", path, str(bag)]) == 0
    out = capsys.readouterr().out
    steps = scripted.truth.shape[0]
    assert f"{2 * steps} transitions kept, 0 dropped" in out


def test_errors_exit_with_status_2_and_name_the_file(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "gone.mkv")]) == 2
    assert "gone.mkv: no such file" in capsys.readouterr().err


def test_module_runs_as_a_command():
    proc = subprocess.run(
        [sys.executable, "-m", "tissuerl.demos.cli", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0
    for command in ("record", "teleop", "inspect", "load", "to-bag"):
        assert command in proc.stdout


def test_an_unverified_file_warns_in_one_line(scripted, tmp_path, capsys):
    import json
    import shutil

    from tissuerl.demos import sidecar_path

    src = scripted.demonstration.path
    path = tmp_path / "old.mkv"
    shutil.copy(src, path)
    d = json.loads(sidecar_path(src).read_text())
    del d["file_bytes"], d["checksums"]
    d["format_version"] = 1
    sidecar_path(path).write_text(json.dumps(d))
    assert main(["load", str(path)]) == 0
    err = capsys.readouterr().err
    line = (
        f"tissuerl-demo: warning: {path}: recorded without frame checksums (sidecar format 1), "
        "so damage to it cannot be detected; re-record it to protect it\n"
    )
    assert err.count("warning") == 1 and line in err
    assert "warnings.warn" not in err  # no source line under it
