"""Teleoperation in a real X window (Xvfb), with MUJOCO_GL=egl set or unset; without a display.

Each session runs in a subprocess: the X error this guards against (``BadAccess`` in
``X_GLXMakeCurrent``) kills the process that meets it, and this test process runs SDL on its
dummy driver (``conftest.py``). Xvfb is started here on a display number it picks itself
(``-displayfd``); without Xvfb the tests skip, except under ``CI=true``, where they fail.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pygame")

from tissuerl.demos import load_demonstrations  # noqa: E402

TIMEOUT_S = 300  # each subprocess; a session of a few steps takes seconds

# Arm 0 right (D) and arm 1 up (arrow) for three periods, then Q. Prints what it saw as JSON.
SESSION = r"""
import json, os, sys
import numpy as np
import pygame
from tissuerl.demos import TeleopSession
from tissuerl.demos.teleop import STATUS_BAR_PX, status_bar

def key(kind, k):
    pygame.event.post(pygame.event.Event(kind, key=k, mod=0, unicode="", scancode=0))

session = TeleopSession(sys.argv[1], seed=0, step_px=3.0, realtime=False)
start = session.driver.wrist_px()
key(pygame.KEYDOWN, pygame.K_d)
key(pygame.KEYDOWN, pygame.K_UP)
texts, clean = [], []
for _ in range(3):
    assert session.step()
    shot = pygame.surfarray.array3d(pygame.display.get_surface()).swapaxes(0, 1)
    texts.append(session.status_text)
    clean.append(bool(np.array_equal(shot[-STATUS_BAR_PX:], status_bar(texts[-1], shot.shape[1]))))
key(pygame.KEYDOWN, pygame.K_q)
assert not session.step()
driver = pygame.display.get_driver()
session.close()
print(json.dumps({
    "driver": driver,
    "window": list(shot.shape),
    "moved": (session.driver.wrist_px() - start).tolist(),
    "texts": texts,
    "clean": clean,
}))
"""


@pytest.fixture(scope="module")
def xvfb():
    """An Xvfb server for this module; yields its display name (``":N"``)."""
    exe = shutil.which("Xvfb")
    if exe is None:
        if os.environ.get("CI") == "true":
            pytest.fail("Xvfb is not installed (apt-get install xvfb); CI must run these tests")
        pytest.skip("Xvfb is not installed")
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen(
        [exe, "-displayfd", str(write_fd), "-screen", "0", "800x600x24", "-nolisten", "tcp"],
        pass_fds=(write_fd,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write_fd)
    try:
        ready, _, _ = select.select([read_fd], [], [], 30.0)
        number = os.read(read_fd, 16).decode().strip() if ready else ""
        if not number:
            pytest.fail("Xvfb did not report a display number within 30 s")
        yield f":{number}"
    finally:
        os.close(read_fd)
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def _env(display: str | None, mujoco_gl: str | None) -> dict[str, str]:
    env = dict(os.environ)
    for name in ("SDL_VIDEODRIVER", "DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL"):
        env.pop(name, None)
    if display is not None:
        env["DISPLAY"] = display
    if mujoco_gl is not None:
        env["MUJOCO_GL"] = mujoco_gl
    return env


def _run(args: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], env=env, capture_output=True, text=True, timeout=TIMEOUT_S
    )


@pytest.mark.parametrize("mujoco_gl", ["egl", None], ids=["MUJOCO_GL=egl", "MUJOCO_GL-unset"])
def test_keys_move_the_arms_in_an_x_window(xvfb, tmp_path, mujoco_gl):
    path = tmp_path / "teleop.mkv"
    proc = _run(["-c", SESSION, str(path)], _env(xvfb, mujoco_gl))
    assert proc.returncode == 0, proc.stderr[-3000:]
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["driver"] == "x11"  # a real window, not SDL's invisible fallback
    assert seen["window"][:2] == [482 + 28, 644]  # the camera view above the status bar
    np.testing.assert_allclose(seen["moved"], [[9, 0], [0, -9]], atol=1e-6)
    assert len(set(seen["texts"])) > 1  # the numbers changed...
    assert all(seen["clean"])  # ...and each status line was drawn on a cleared bar
    summary = load_demonstrations(path, progress=False, verbose=False)
    assert summary.kept == 3
    np.testing.assert_allclose(
        summary.transitions["action"].numpy(), [[[3, 0], [0, -3]]] * 3, atol=0.5
    )


def test_the_command_records_under_x_with_egl(xvfb, tmp_path):
    path = tmp_path / "cli.mkv"
    proc = _run(
        ["-m", "tissuerl.demos.cli", "teleop", str(path), "--max-steps", "2"], _env(xvfb, "egl")
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "X Error" not in proc.stderr
    assert "recorded Demonstration(" in proc.stdout
    assert load_demonstrations(path, progress=False, verbose=False).kept == 2


@pytest.mark.parametrize("display", [None, ":99999"], ids=["no-DISPLAY", "unreachable"])
def test_no_display_is_one_clear_line(tmp_path, display):
    path = tmp_path / "never.mkv"
    # --max-steps: should the check regress, the session ends (and the test fails) at once.
    args = ["-m", "tissuerl.demos.cli", "teleop", str(path), "--max-steps", "2"]
    proc = _run(args, _env(display, "egl"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("tissuerl-demo: error: no display for the teleoperation window")
    assert "xvfb-run" in lines[0]
    assert not path.exists() and not list(tmp_path.rglob("*.mkv"))
