"""Atomic checkpoints and the per-action CSV logs."""

from __future__ import annotations

import math

import pytest
import torch

from tissuerl.training import Checkpointer, CheckpointError, RunLog, plot_error_curves


def test_checkpoint_due_at_each_new_multiple_and_round_trips(tmp_path):
    ckpt = Checkpointer(tmp_path / "run.pt", every=100)
    assert not ckpt.due(99) and ckpt.due(100)
    ckpt.save({"x": torch.arange(3), "gen": torch.Generator().manual_seed(1).get_state()}, 100)
    assert not ckpt.due(150) and ckpt.due(205)
    ckpt.save({"x": torch.arange(5)}, 205)
    fresh = Checkpointer(tmp_path / "run.pt", every=100)
    actions, state = fresh.load()
    assert actions == 205 and torch.equal(state["x"], torch.arange(5))
    assert fresh.last_saved == 205 and not fresh.due(299)
    assert list(tmp_path.iterdir()) == [tmp_path / "run.pt"]  # no temp files left


def test_failed_write_keeps_the_previous_checkpoint(tmp_path):
    ckpt = Checkpointer(tmp_path / "run.pt", every=10)
    ckpt.save({"ok": 1}, 10)

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("killed while writing")

    with pytest.raises(RuntimeError, match="killed"):
        ckpt.save({"bad": Unpicklable()}, 20)
    assert ckpt.load() == (10, {"ok": 1})
    assert list(tmp_path.iterdir()) == [tmp_path / "run.pt"]


def test_missing_or_corrupt_checkpoint_raises(tmp_path):
    with pytest.raises(CheckpointError, match="without --resume"):
        Checkpointer(tmp_path / "none.pt").load()
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="could not read"):
        Checkpointer(tmp_path / "bad.pt").load()


def test_runlog_writes_csvlogger_files_table_and_truncates_on_resume(tmp_path):
    log = RunLog(tmp_path, "explore", progress=False)
    for k in range(1, 7):
        log.log(k, error_px2=100.0 - k, epsilon=1.0 - k / 10, h_star=None)
    log.write_table()
    log.close()
    scalars = tmp_path / "explore" / "scalars"
    lines = (scalars / "error_px2.csv").read_text().splitlines()
    assert lines[0] == "1,99.0" and len(lines) == 6
    assert math.isnan(float((scalars / "h_star.csv").read_text().splitlines()[0].split(",")[1]))
    table = (tmp_path / "explore.csv").read_text().splitlines()
    assert table[0].split(",") == ["action", "epsilon", "error_px2", "h_star"] and len(table) == 7
    # resume from a checkpoint at action 4: rows 5, 6 go, the run continues from 5
    log = RunLog(tmp_path, "explore", progress=False, resume_at=4)
    assert [r["action"] for r in log.rows] == [1, 2, 3, 4]
    log.log(5, error_px2=1.0, epsilon=0.0, h_star=2)
    log.close()
    steps = [int(x.split(",")[0]) for x in (scalars / "error_px2.csv").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5]
    # a fresh run (no resume) does not append to the old files
    log = RunLog(tmp_path, "explore", progress=False)
    log.log(1, error_px2=3.0)
    log.close()
    assert (scalars / "error_px2.csv").read_text() == "1,3.0\n"


def test_plot_writes_png(tmp_path):
    curves = {"a": [500, 100, 40, 30], "b": [500, 300, 200, 100]}
    path = plot_error_curves(curves, tmp_path / "p.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
