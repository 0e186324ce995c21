"""Teleoperation: scripted key events drive both arms in the expected directions, recorded.

Runs headless on SDL's dummy video driver (set in ``conftest.py``), with real pygame events.
"""

from __future__ import annotations

import numpy as np
import pytest

pygame = pytest.importorskip("pygame")

from tissuerl.demos import Demonstration, TeleopSession, load_demonstrations  # noqa: E402


def _key(kind, key):
    pygame.event.post(pygame.event.Event(kind, key=key, mod=0, unicode="", scancode=0))


def test_keys_drive_both_arms_and_the_recording_holds_them(tmp_path):
    path = tmp_path / "teleop.mkv"
    session = TeleopSession(path, seed=0, step_px=3.0, realtime=False)
    start = session.driver.wrist_px()
    # Arm 0 right (D) and arm 1 up (arrow), held for three periods.
    _key(pygame.KEYDOWN, pygame.K_d)
    _key(pygame.KEYDOWN, pygame.K_UP)
    for _ in range(3):
        assert session.step()
    _key(pygame.KEYUP, pygame.K_d)
    _key(pygame.KEYUP, pygame.K_UP)
    # Faster, then arm 0 down (S) and arm 1 left (arrow) for two periods.
    _key(pygame.KEYDOWN, pygame.K_EQUALS)
    _key(pygame.KEYDOWN, pygame.K_s)
    _key(pygame.KEYDOWN, pygame.K_LEFT)
    for _ in range(2):
        assert session.step()
    # Space stops both arms; one still period, then Q ends the session.
    _key(pygame.KEYDOWN, pygame.K_SPACE)
    assert session.step()
    _key(pygame.KEYDOWN, pygame.K_q)
    assert not session.step()
    demo = session.close()
    moved = session.driver.wrist_px() - start

    actions = np.stack(session.actions)
    np.testing.assert_allclose(actions[:3], [[[3, 0], [0, -3]]] * 3)
    np.testing.assert_allclose(actions[3:5], [[[0, 4.5], [-4.5, 0]]] * 2)
    np.testing.assert_allclose(actions[5], 0)
    np.testing.assert_allclose(moved, [[9, 9], [-9, -9]], atol=1e-6)

    assert isinstance(demo, Demonstration)
    assert demo.metadata.source == "teleop-sim"
    assert demo.metadata.num_frames == 7  # the start and one per period
    summary = load_demonstrations(path, progress=False, verbose=False)
    assert summary.kept == 6
    np.testing.assert_allclose(summary.transitions["action"].numpy(), actions, atol=0.5)


def test_tapped_key_moves_once_and_stop_key_ends_run(tmp_path):
    session = TeleopSession(None, seed=1, step_px=2.0, realtime=False, window=False)
    start = session.driver.wrist_px()
    _key(pygame.KEYDOWN, pygame.K_a)  # pressed and released within one period
    _key(pygame.KEYUP, pygame.K_a)
    assert session.step()
    assert session.step()  # nothing held any more
    _key(pygame.KEYDOWN, pygame.K_ESCAPE)
    assert session.run(max_steps=10) is None  # nothing recorded with path=None
    np.testing.assert_allclose(session.driver.wrist_px() - start, [[-2, 0], [0, 0]], atol=1e-6)
    assert len(session.actions) == 2
