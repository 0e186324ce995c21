"""The camera-shift learning check: LfD on the ``camera`` task from three demonstrations
recorded by the paper's camera, mapped through the homography of the tissue plane, reaches
the task's threshold on at least 8 of 10 targets within 150 actions.

One bench cell (``tissuerl.bench.run_cell``, in this process): three scripted
demonstrations by the ``paper`` task's camera, the paper's 3,000 pretraining steps, online
updates, the paper's simulation MPC, on the episodes from seed 300 on (tests' seeds: the
figures in ``docs/results.md`` come from the held-out ones, ``examples/camera_shift_lfd.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tissuerl.bench import Cell, Method, run_cell

pytestmark = pytest.mark.slow


def test_lfd_through_a_homography_reaches_8_of_10_targets_on_the_camera_task():
    label = "LfD, through a homography"
    cell = Cell(task="camera", label=label, method=Method(mode="lfd", demo_map="homography"),
                seed=0, targets=10, target_seed=300, actions=150,
                stop_on_success=True)  # fmt: skip
    out = run_cell(cell)
    assert out["status"] == "ok", out.get("traceback")
    # the cell did map its demonstrations: the camera change, turned 25 degrees
    h = np.array(out["learning"]["demo_homography"])
    assert abs(abs(math.degrees(math.atan2(h[1, 0], h[0, 0]))) - 25.0) < 0.5, h
    episodes = out["evaluations"][label]
    solved = [a for a in episodes["success_action"] if a >= 0]
    print(f"{len(solved)} / 10 reached; actions {sorted(solved)}")
    assert len(episodes["success_action"]) == 10
    assert len(solved) >= 8, episodes["success_action"]
