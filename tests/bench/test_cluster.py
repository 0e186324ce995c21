"""A study on a two-node Ray cluster, killed half-way and resumed (issue 14's bar)."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tissuerl.bench import read_cells, report

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

pytestmark = pytest.mark.slow

# Eight small, real cells (two tasks x two methods x two seeds), a few seconds each.
GRID = [
    "--name", "resume", "--tasks", "paper", "surface", "--seeds", "0", "1",
    "--targets", "2", "--actions", "6",
    "--methods", "jacobian", "rl:budget=60,candidates=100,horizon=2,explore_envs=1",
]  # fmt: skip


def start_cluster() -> Cluster:
    node = {"num_cpus": 1, "object_store_memory": 80 * 2**20}
    cluster = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False})
    cluster.add_node(**node)
    cluster.wait_for_nodes()
    return cluster


def driver(out: Path, address: str) -> subprocess.Popen:
    """The study's driver, as a user runs it: ``tissuerl-bench run ... --address``."""
    cmd = [sys.executable, "-m", "tissuerl.bench.cli", "run", *GRID, "--out", str(out),
           "--address", address, "--no-progress"]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def digests(out: Path) -> dict[str, str]:
    return {
        p.stem: hashlib.sha256(p.read_bytes()).hexdigest() for p in (out / "cells").glob("*.json")
    }


def test_killed_study_resumes_without_recomputing_and_reports_the_same(tmp_path):
    """A study killed half-way (driver and cluster both) and run again keeps every finished
    cell's file byte for byte, computes only the rest, and reports what an uninterrupted run
    of the same grid reports; else a user who restarts a long study loses hours or gets a
    table that depends on when it was killed."""
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    cluster = start_cluster()
    try:
        uninterrupted = driver(whole, cluster.address)  # beside it, on the same cluster
        proc = driver(killed, cluster.address)
        deadline = time.monotonic() + 300
        while len(list((killed / "cells").glob("*.json"))) < 3:
            assert proc.poll() is None, proc.stdout.read().decode()
            assert time.monotonic() < deadline, "no cells finished in 300 s"
            time.sleep(0.2)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        log = uninterrupted.communicate(timeout=600)[0].decode()
        assert uninterrupted.returncode == 0, log
    finally:
        cluster.shutdown()
    before = digests(killed)
    assert 3 <= len(before) < 8, f"not killed half-way: {len(before)} of 8 cells done"

    cluster = start_cluster()  # a fresh cluster: nothing survives but the results directory
    try:
        proc = driver(killed, cluster.address)
        log = proc.communicate(timeout=600)[0].decode()
        assert proc.returncode == 0, log
    finally:
        cluster.shutdown()

    after = digests(killed)
    assert len(after) == 8
    assert {k: after[k] for k in before} == before, "a finished cell was rewritten"
    runs = [line for line in (killed / "runs.jsonl").read_text().splitlines() if line]
    assert len(runs) == 2
    second = json.loads(runs[1])
    assert set(second["todo"]) == set(after) - set(before)
    cells = read_cells(killed)
    assert {cells[k]["run"] for k in before} == {json.loads(runs[0])["run"]}
    assert {cells[k]["run"] for k in second["todo"]} == {second["run"]}
    assert len({c["host"] + str(c["pid"]) for c in cells.values()}) >= 2, "one worker did all"

    r1, r2 = tmp_path / "r1", tmp_path / "r2"
    assert report(killed, r1, timing=False) == report(whole, r2, timing=False)
    assert (r1 / "report.csv").read_text() == (r2 / "report.csv").read_text()
