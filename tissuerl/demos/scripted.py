"""Scripted demonstrations: an operator-like controller on the true simulator, recorded.

For machines without a person at the keyboard. The demonstrator servoes the tissue points to
their targets with an image Jacobian (quasi-static, estimated by finite differences on saved
and restored simulator states) and damped least squares, then makes its moves look human
through the scripted operator (:mod:`tissuerl.demos.operator`: speed drift, tremor,
hesitations), whose turning points spread the demonstrations over the workspace.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from tissuerl.demos.operator import ScriptedConfig, ScriptedOperator, spread_goals
from tissuerl.demos.simdrive import SimDriver
from tissuerl.demos.video import Demonstration, DemoRecorder
from tissuerl.envs import TissueConfig
from tissuerl.vision.config import default_color_classes

__all__ = [
    "ScriptedConfig",
    "ScriptedDemonstrator",
    "ScriptedOperator",
    "ScriptedRecording",
    "record_scripted_demos",
    "spread_goals",
]


@dataclasses.dataclass
class ScriptedRecording:
    """A scripted demonstration and the simulator's ground truth behind it.

    Attributes:
        demonstration: The recorded video and sidecar.
        truth: The simulator's exact transitions, ``[T]``: ``tissue_px``, ``robot_px``,
            ``action`` (the wrists' actual displacement), ``("next", ...)``, and ``target_px``.
        commanded: The commanded moves ``[T, A, 2]``, pixels.
        final_error_px2: Total error at the end, px².
        seconds: Wall-clock time of the recording.
    """

    demonstration: Demonstration
    truth: TensorDict
    commanded: torch.Tensor
    final_error_px2: float
    seconds: float


class ScriptedDemonstrator:
    """Records demonstrations of an operator-like controller on the true simulator.

    Args:
        config: Task configuration (``TissueConfig()`` by default).
        scripted: How the operator moves.
        frames_per_period: Video frames per control period (``fps = frames_per_period /
            control_period``).
        fast_render: The camera's cheaper look (see :class:`~tissuerl.demos.SimCamera`); False
            renders exactly like ``TissueEnv.render`` (several times slower).
        seed: Seed of the operator's randomness (target sets, speed, tremor, hesitation).

    Examples:
        >>> demonstrator = ScriptedDemonstrator(seed=0)  # doctest: +SKIP
        >>> rec = demonstrator.record("demos/demo_000.mkv")  # doctest: +SKIP
        >>> rec.demonstration.metadata.num_frames, rec.final_error_px2  # doctest: +SKIP
        (58, 41.7)
    """

    def __init__(
        self,
        config: TissueConfig | None = None,
        *,
        scripted: ScriptedConfig | None = None,
        frames_per_period: int = 1,
        fast_render: bool = True,
        seed: int | None = None,
    ) -> None:
        self.driver = SimDriver(
            config, frames_per_period=frames_per_period, fast_render=fast_render
        )
        self.config = self.driver.config
        self.scripted = scripted if scripted is not None else ScriptedConfig()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.operator = ScriptedOperator(self.scripted, self.rng)

    # -- the operator --------------------------------------------------------------------------
    def jacobian(self) -> np.ndarray:
        """Quasi-static image Jacobian ``[2P, 2A]`` at the current wrist placement.

        Each column: settle the tissue with one wrist coordinate offset by ``probe_px``, minus
        the settled tissue without it, from saved and restored simulator states (the true
        state is untouched).
        """
        task, sim = self.driver.task, self.driver.sim
        saved = sim.get_state()
        wrist = sim.wrist_px()
        try:
            task.settle_at(wrist)
            base = sim.tissue_px().reshape(-1)
            settled = sim.get_state()
            cols = []
            for a in range(wrist.shape[0]):
                for d in range(2):
                    sim.set_state(settled)
                    moved = wrist.copy()
                    moved[a, d] += self.scripted.probe_px
                    task.settle_at(moved)
                    cols.append((sim.tissue_px().reshape(-1) - base) / self.scripted.probe_px)
        finally:
            sim.set_state(saved)
        return np.stack(cols, axis=1)

    def _wanted(self, jac: np.ndarray, error: np.ndarray) -> np.ndarray:
        """The wrist move ``[A, 2]`` pixels that damped least squares asks for (times gain)."""
        s = self.scripted
        jt = jac.T
        step = np.linalg.solve(jt @ jac + s.damping_px**2 * np.eye(jac.shape[1]), jt @ error)
        return s.gain * step.reshape(-1, 2)

    # -- recording -------------------------------------------------------------------------
    def record(
        self,
        path: str | Path,
        *,
        target_px: np.ndarray | None = None,
        start_wrist_px: np.ndarray | None = None,
        goal_wrist_px: np.ndarray | None = None,
    ) -> ScriptedRecording:
        """Records one demonstration to ``path`` (``.mkv``, plus its sidecar).

        Args:
            path: Video file to make.
            target_px: Targets ``[P, 2]``, pixels; by default the settled tissue for
                ``goal_wrist_px`` (a reachable target).
            start_wrist_px: Wrist start ``[A, 2]``, pixels (settled before recording);
                default: the rest state.
            goal_wrist_px: Wrist placement whose settled tissue is the target (when
                ``target_px`` is None); default: a random placement in the workspace.
        """
        t0 = time.perf_counter()
        s, drv, cfg = self.scripted, self.driver, self.config
        if target_px is None:
            if goal_wrist_px is None:
                ws = drv.task.workspace_px
                goal_wrist_px = self.rng.uniform(ws[:, 0], ws[:, 1])
            drv.reset(goal_wrist_px)
            target_px = drv.tissue_px()
        target = np.asarray(target_px, np.float64).reshape(cfg.num_points, 2)
        drv.reset(start_wrist_px)
        stop_px2 = cfg.success_px2 if s.stop_px2 is None else s.stop_px2
        classes = default_color_classes(
            cfg.num_points, cfg.num_arms, area_scale=cfg.scene.marker_area_scale
        )
        rows = {"tissue_px": [drv.tissue_px()], "robot_px": [drv.wrist_px()]}
        commanded = []
        recorder = DemoRecorder(
            path,
            fps=drv.fps,
            control_period=cfg.control_period,
            classes=classes,
            layout={"tissue": drv.tissue_px(), "robot": drv.wrist_px()},
            targets=target,
            source="scripted-sim",
            extra={
                "seed": self.seed,
                "demonstrator": dataclasses.asdict(s),
                "start_wrist_px": drv.wrist_px().tolist(),
                # the markers of the tissue at rest as this camera sees them: what another
                # camera's view of the rest state is matched with (demo_homography)
                "rest_layout": {
                    "tissue": drv.task.rest_tissue_px.tolist(),
                    "robot": drv.task.rest_wrist_px.tolist(),
                },
                "frames_per_period": drv.frames_per_period,
            },
        )
        with recorder:
            recorder.write(drv.render())
            self.operator.start()
            below, jac = 0, None
            for step in range(s.max_steps):
                if jac is None or (s.refresh_every and step % s.refresh_every == 0):
                    jac = self.jacobian()
                error = (target - drv.tissue_px()).reshape(-1)
                move = self.operator.move(self._wanted(jac, error))
                move = np.clip(move, -cfg.max_step_px, cfg.max_step_px)
                commanded.append(move)
                for frame in drv.step(move):
                    recorder.write(frame)
                rows["tissue_px"].append(drv.tissue_px())
                rows["robot_px"].append(drv.wrist_px())
                err = float(((drv.tissue_px() - target) ** 2).sum())
                below = below + 1 if err < stop_px2 else 0
                if below >= s.hold_steps and step + 1 >= s.min_steps:
                    break
        truth = _truth(rows, target)
        return ScriptedRecording(
            demonstration=recorder.demonstration,
            truth=truth,
            commanded=torch.as_tensor(np.stack(commanded), dtype=torch.float32),
            final_error_px2=err,
            seconds=time.perf_counter() - t0,
        )

    def close(self) -> None:
        """Frees the simulator and renderer."""
        self.driver.close()


def _truth(rows: dict[str, list[np.ndarray]], target: np.ndarray) -> TensorDict:
    tissue = torch.as_tensor(np.stack(rows["tissue_px"]), dtype=torch.float32)
    robot = torch.as_tensor(np.stack(rows["robot_px"]), dtype=torch.float32)
    n = tissue.shape[0] - 1
    return TensorDict(
        {
            "tissue_px": tissue[:-1],
            "robot_px": robot[:-1],
            "action": robot[1:] - robot[:-1],
            "target_px": torch.as_tensor(target, dtype=torch.float32).expand(n, *target.shape),
            "next": {"tissue_px": tissue[1:], "robot_px": robot[1:]},
        },
        batch_size=[n],
    )


def record_scripted_demos(
    out_dir: str | Path,
    num_demos: int = 3,
    seed: int = 0,
    config: TissueConfig | None = None,
    *,
    scripted: ScriptedConfig | None = None,
    frames_per_period: int = 1,
    fast_render: bool = True,
    targets: Sequence[np.ndarray] | None = None,
    prefix: str = "demo",
    verbose: bool = False,
) -> list[Path]:
    """Records ``num_demos`` scripted demonstrations covering the workspace.

    Target sets come from :func:`spread_goals` (seeded), or from ``targets``.

    Args:
        out_dir: Folder for the videos (``{prefix}_000.mkv``, ...) and sidecars.
        num_demos: Number of demonstrations.
        seed: Seed of target sets and operator randomness.
        config: Task configuration.
        scripted: Operator settings.
        frames_per_period: Video frames per control period.
        fast_render: The camera's cheaper look (False: the env's exact look, slower).
        targets: Explicit target sets, ``[P, 2]`` pixels each (overrides ``num_demos``).
        prefix: File name prefix.
        verbose: Print one line per demonstration.

    Returns:
        The video paths.
    """
    out_dir = Path(out_dir)
    demo = ScriptedDemonstrator(
        config,
        scripted=scripted,
        frames_per_period=frames_per_period,
        fast_render=fast_render,
        seed=seed,
    )
    try:
        n = num_demos if targets is None else len(targets)
        goals = spread_goals(demo.driver.task, n, demo.rng)
        paths = []
        for i, (start, goal) in enumerate(goals):
            path = out_dir / f"{prefix}_{i:03d}.mkv"
            rec = demo.record(
                path,
                target_px=None if targets is None else targets[i],
                start_wrist_px=start,
                goal_wrist_px=goal,
            )
            if verbose:
                steps = rec.truth.shape[0]
                print(
                    f"{path}: {steps} steps, {rec.demonstration.metadata.num_frames} frames, "
                    f"final error {rec.final_error_px2:.1f} px^2, {rec.seconds:.1f} s"
                )
            paths.append(path)
        return paths
    finally:
        demo.close()
