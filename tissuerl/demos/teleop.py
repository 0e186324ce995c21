"""Teleoperation of the simulated arms from the keyboard, recorded as a demonstration.

The paper's operators drove the Raven with two haptic devices while the camera view was
recorded; a keyboard is the portable equivalent. The window (pygame, which installs from PyPI
with SDL bundled) shows the camera view with the targets and the current error; the video
records the clean camera frames (no overlay), since those are what a learner sees.

Graphics: MuJoCo renders offscreen with whatever ``MUJOCO_GL`` picks (EGL by default, as
everywhere in tissuerl), and the frames are blitted into the window as pixels; the window
itself uses no OpenGL. SDL's default window surface on X11 is an OpenGL texture made
current through GLX, which fails (X ``BadAccess`` in ``X_GLXMakeCurrent``) while MuJoCo's
EGL context is current in the same thread, so the session asks SDL for its software
framebuffer (``SDL_FRAMEBUFFER_ACCELERATION=0``, unless already set). Where no display
exists SDL falls back to an invisible ``offscreen`` window that reads no keys; the session
raises :class:`NoDisplayError` instead (``SDL_VIDEODRIVER=dummy`` runs it headless on
purpose, as the tests do).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tissuerl.demos.simdrive import SimDriver
from tissuerl.demos.video import Demonstration, DemoRecorder
from tissuerl.envs import TissueConfig
from tissuerl.vision.config import default_color_classes
from tissuerl.vision.overlay import draw_overlay

__all__ = ["STATUS_BAR_PX", "KeyMap", "NoDisplayError", "TeleopSession", "status_bar"]

# pygame prints a banner on import unless told not to.
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

_HEADLESS_DRIVERS = ("offscreen", "dummy")
STATUS_BAR_PX = 28
_STATUS_BG = (32, 32, 32)
_STATUS_FG = (255, 255, 255)


class NoDisplayError(RuntimeError):
    """The teleoperation window cannot be shown: there is no display to show it on."""


@contextlib.contextmanager
def _sdl_stderr_held() -> Iterator[list[bytes]]:
    """Holds back what C code writes to stderr meanwhile; the caller replays or drops it.

    SDL probes its video drivers in turn, and a failed probe (Wayland without
    ``XDG_RUNTIME_DIR``) prints to the process's stderr directly.
    """
    held: list[bytes] = []
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield held
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            held.append(tmp.read())


def _open_window(pg: Any, size: tuple[int, int], caption: str) -> Any:
    """Opens the window (a software surface); raises :class:`NoDisplayError` without a display."""
    # Before the window exists: SDL reads the hint from the environment when it makes the
    # window's surface (see the module docstring for why not OpenGL).
    os.environ.setdefault("SDL_FRAMEBUFFER_ACCELERATION", "0")
    with _sdl_stderr_held() as held:
        pg.display.init()
    driver = pg.display.get_driver()
    if driver in _HEADLESS_DRIVERS and os.environ.get("SDL_VIDEODRIVER") != driver:
        where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        raise NoDisplayError(
            "no display for the teleoperation window ("
            + (f"cannot reach display {where!r}" if where else "DISPLAY is not set")
            + "): run it on a desktop, over ssh -X, or under xvfb-run"
        )
    if held[0]:  # a window after all: what SDL said may matter
        sys.stderr.write(held[0].decode(errors="replace"))
    screen = pg.display.set_mode(size)
    pg.display.set_caption(caption)
    return screen


def status_bar(text: str, width: int) -> np.ndarray:
    """The window's status line as a ``[STATUS_BAR_PX, width, 3]`` uint8 RGB strip.

    Drawn on a freshly filled background every frame, so the previous text never shows
    through the new one.

    Args:
        text: The line (error, step size).
        width: Strip width, pixels (the camera image's).
    """
    import cv2

    bar = np.empty((STATUS_BAR_PX, width, 3), np.uint8)
    bar[:] = _STATUS_BG
    cv2.putText(bar, text, (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _STATUS_FG, 1, cv2.LINE_AA)
    return bar


@dataclasses.dataclass(frozen=True)
class KeyMap:
    """Keys of the teleoperation session (pygame key names, ``pygame.key.name``).

    Args:
        arms: Per arm, the keys for ``(left -u, right +u, up -v, down +v)``; arm 0 on WASD,
            arm 1 on the arrow keys by default.
        faster: Keys that multiply the step size by ``step_factor``.
        slower: Keys that divide it.
        hold: Keys that stop both arms (forget the held movement keys).
        stop: Keys that end the session.
        step_factor: Step size change per press.
    """

    arms: tuple[tuple[str, str, str, str], ...] = (
        ("a", "d", "w", "s"),
        ("left", "right", "up", "down"),
    )
    faster: tuple[str, ...] = ("+", "=", "[+]")
    slower: tuple[str, ...] = ("-", "[-]")
    hold: tuple[str, ...] = ("space",)
    stop: tuple[str, ...] = ("q", "escape")
    step_factor: float = 1.5


_DIRECTIONS = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])


class TeleopSession:
    """Both simulated arms driven from the keyboard, recorded as it goes.

    Each control period the session reads the keyboard events, moves every arm by the step
    size in the direction of its held keys (a key pressed and released within one period
    still counts once), steps the simulator and records the frames. Holding keys of one arm
    moves it diagonally; keys of both arms move both at once.

    Args:
        path: Video file of the recording (``.mkv``); None records nothing.
        config: Task configuration.
        target_px: Targets ``[P, 2]`` pixels; default: sampled reachable targets (seeded).
        seed: Seed of the target sampling.
        step_px: Initial step size, pixels per period.
        frames_per_period: Video frames per control period.
        keys: Key bindings.
        window: Show the live window, the camera view above a status line (error, step
            size); ``SDL_VIDEODRIVER=dummy`` makes it headless on purpose. Works with any
            ``MUJOCO_GL`` (see the module docstring).
        realtime: Pace control periods at wall-clock time (off: as fast as it steps).

    Raises:
        NoDisplayError: ``window`` is True and there is no display (nothing is recorded).

    Examples:
        >>> with TeleopSession("demos/teleop.mkv", seed=0) as session:  # doctest: +SKIP
        ...     session.run()  # drive with WASD and the arrows, Q to stop
    """

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        config: TissueConfig | None = None,
        target_px: np.ndarray | None = None,
        seed: int | None = None,
        step_px: float = 3.0,
        frames_per_period: int = 1,
        keys: KeyMap | None = None,
        window: bool = True,
        realtime: bool = True,
    ) -> None:
        import pygame

        self._pg = pygame
        self.driver = SimDriver(config, frames_per_period=frames_per_period)
        self.config = self.driver.config
        self.keys = keys if keys is not None else KeyMap()
        if len(self.keys.arms) < self.config.num_arms:
            raise ValueError(f"KeyMap has keys for {len(self.keys.arms)} arms, the task has more")
        self.step_px = float(step_px)
        self.realtime = realtime
        rng = np.random.default_rng(seed)
        self.driver.reset()
        if target_px is None:
            target_px = self.driver.task.sample_target(rng)
        self.target_px = np.asarray(target_px, np.float64).reshape(self.config.num_points, 2)
        self.held: set[str] = set()
        self._tapped: set[str] = set()
        self.stopped = False
        self.actions: list[np.ndarray] = []
        self._frame = self.driver.render()  # the camera's GL context before SDL's window
        self._screen = None
        try:
            if window:
                size = (self.config.image_width, self.config.image_height + STATUS_BAR_PX)
                caption = "tissuerl teleoperation: WASD / arrows, +/- step, Q quit"
                self._screen = _open_window(pygame, size, caption)
            else:
                pygame.display.init()  # keyboard events need it all the same
        except BaseException:
            pygame.display.quit()
            self.driver.close()
            raise
        self.recorder = None
        if path is not None:
            cfg = self.config
            self.recorder = DemoRecorder(
                path,
                fps=self.driver.fps,
                control_period=cfg.control_period,
                classes=default_color_classes(
                    cfg.num_points, cfg.num_arms, area_scale=cfg.scene.marker_area_scale
                ),
                layout={"tissue": self.driver.tissue_px(), "robot": self.driver.wrist_px()},
                targets=self.target_px,
                source="teleop-sim",
                extra={"seed": seed, "frames_per_period": frames_per_period},
            )
            self.recorder.write(self._frame)
        self._show()

    # -- input -------------------------------------------------------------------------------
    def _handle(self, event: Any) -> None:
        pg = self._pg
        if event.type == pg.QUIT:
            self.stopped = True
            return
        if event.type not in (pg.KEYDOWN, pg.KEYUP):
            return
        name = pg.key.name(event.key)
        k = self.keys
        if event.type == pg.KEYUP:
            self.held.discard(name)
            return
        if name in k.stop:
            self.stopped = True
        elif name in k.faster:
            self.step_px = min(self.step_px * k.step_factor, self.config.max_step_px)
        elif name in k.slower:
            self.step_px = max(self.step_px / k.step_factor, 0.25)
        elif name in k.hold:
            self.held.clear()
            self._tapped.clear()
        else:
            self.held.add(name)
            self._tapped.add(name)

    def action(self) -> np.ndarray:
        """The move ``[A, 2]`` pixels that the keys now ask for."""
        active = self.held | self._tapped
        move = np.zeros((self.config.num_arms, 2))
        for a in range(self.config.num_arms):
            for key, d in zip(self.keys.arms[a], _DIRECTIONS, strict=True):
                if key in active:
                    move[a] += d
        return move * self.step_px

    # -- loop --------------------------------------------------------------------------------
    @property
    def error_px2(self) -> float:
        """Current total error (exact simulator positions), px²."""
        return float(((self.driver.tissue_px() - self.target_px) ** 2).sum())

    def step(self) -> bool:
        """Reads the keyboard and runs one control period; returns False once stopped."""
        t0 = time.monotonic()
        for event in self._pg.event.get():
            self._handle(event)
        if self.stopped:
            return False
        move = self.action()
        self._tapped.clear()
        frames = self.driver.step(move)
        self.actions.append(move)
        if self.recorder is not None:
            for frame in frames:
                self.recorder.write(frame)
        self._frame = frames[-1]
        self._show()
        if self.realtime:
            time.sleep(max(0.0, self.config.control_period - (time.monotonic() - t0)))
        return True

    def run(self, max_steps: int | None = None) -> Demonstration | None:
        """Runs until Q/Esc, the window is closed, or ``max_steps``; returns the recording."""
        while max_steps is None or len(self.actions) < max_steps:
            if not self.step():
                break
        return self.close()

    @property
    def status_text(self) -> str:
        """The window's status line: the current error and step size."""
        return (
            f"error {self.error_px2:.0f} px^2 (success < {self.config.success_px2:g})  "
            f"step {self.step_px:.1f} px"
        )

    def _show(self) -> None:
        if self._screen is None:
            return
        pg = self._pg
        view = draw_overlay(
            self._frame,
            tissue_px=self.driver.tissue_px(),
            robot_px=self.driver.wrist_px(),
            target_px=self.target_px,
        )
        view = np.concatenate([view, status_bar(self.status_text, view.shape[1])])
        surface = pg.surfarray.make_surface(np.ascontiguousarray(view.swapaxes(0, 1)))
        self._screen.blit(surface, (0, 0))
        pg.display.flip()

    def close(self) -> Demonstration | None:
        """Finishes the recording and closes the window."""
        demo = None
        if self.recorder is not None:
            demo = self.recorder.close()
        if self._screen is not None:
            self._pg.display.quit()
            self._screen = None
        self.driver.close()
        return demo

    def __enter__(self) -> TeleopSession:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None and self.recorder is not None:
            self.recorder.abort()
            self.recorder = None
        self.close()
