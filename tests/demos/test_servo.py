"""Servo demonstrations: the Jacobian servo's transitions on the 3-D task, in its frame."""

from __future__ import annotations

import tissuerl
from tissuerl.data import make_buffer
from tissuerl.demos import record_servo_demos


def test_servo_demos_fill_a_buffer_with_camera_frame_transitions():
    env = tissuerl.make("tissue3d")
    buffer = make_buffer(100, seed=0)
    count = record_servo_demos(env, buffer, seeds=(6000, 6001), max_actions=3)
    env.close()
    assert count == len(buffer) == 6
    batch = buffer[:6]
    assert batch["tissue_mm"].shape == (6, 4, 3) and batch["action"].shape == (6, 2, 3)
    assert batch["next", "tissue_mm"].shape == (6, 4, 3)
    assert float(batch["action"].abs().max()) <= 1.0 + 1e-6  # the servo's 1 mm step limit
