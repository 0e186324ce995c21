"""A kinematic toy backend: wrists go exactly where commanded, the tissue follows linearly.

The smallest complete backend of the task contract (:class:`~tissuerl.envs.TaskEnv`), and the
one ``docs/extending.md`` walks through: no physics, no robot, every tissue point a fixed
linear blend of the wrist displacements. It steps in microseconds, so tests and tutorials can
drive planners and learning loops through the real contract without a simulator.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from tissuerl.envs.contract import TaskEnv, TaskSpec

__all__ = ["KinematicConfig", "KinematicEnv"]


@dataclasses.dataclass(frozen=True)
class KinematicConfig(TaskSpec):
    """The toy's geometry, beside the contract's counts, bounds and thresholds.

    With ``frame=CAMERA`` (and 3-vectors for ``home_px`` and ``tissue_rest_px``, in mm) it
    is a 3-D toy: the same blend in every coordinate.

    Args:
        home_px: each wrist's start, pixels ``[A][D]`` (``D = frame.dim``).
        tissue_rest_px: tissue points with the wrists at home, pixels ``[P][D]``.
        coupling: tissue-point displacement per wrist displacement ``[P][A]`` (a point moves
            by ``sum_a coupling[p][a] * (wrist_a - home_a)``).
        workspace_half_px: half side of each wrist's square around its home, pixels.
    """

    home_px: tuple[tuple[float, float], ...] = ((222.0, 300.0), (422.0, 300.0))
    tissue_rest_px: tuple[tuple[float, float], ...] = (
        (272.0, 210.0),
        (372.0, 210.0),
        (272.0, 262.0),
        (372.0, 262.0),
    )
    coupling: tuple[tuple[float, ...], ...] = ((0.6, 0.1), (0.1, 0.6), (0.45, 0.2), (0.2, 0.45))
    workspace_half_px: float = 45.0

    def __post_init__(self) -> None:
        super().__post_init__()
        shape = np.shape(self.coupling)
        if (len(self.home_px), len(self.tissue_rest_px)) != (self.num_arms, self.num_points):
            raise ValueError("KinematicConfig: home_px and tissue_rest_px must match the counts")
        if shape != (self.num_points, self.num_arms):
            raise ValueError(f"KinematicConfig.coupling must be [P][A], got shape {shape}")
        dims = {len(x) for x in (*self.home_px, *self.tissue_rest_px)}
        if dims != {self.frame.dim}:
            raise ValueError(
                f"KinematicConfig: home_px and tissue_rest_px need {self.frame.dim} coordinates "
                f"each in the {self.frame.name} frame, got {sorted(dims)}"
            )


class KinematicEnv(TaskEnv):
    """The task over a linear kinematic tissue (``tissue = rest + coupling @ (wrist - home)``).

    Every episode starts with the wrists at home; targets are reachable (the tissue at a
    uniformly random wrist placement). ``from_pixels`` and ``obs_source="vision"`` draw the
    markers with :func:`tissuerl.vision.synthetic.render_scene`, so the camera loop runs too.

    Args:
        config: the geometry and the contract's settings.
        **kwargs: the contract's options (``from_pixels``, ``obs_source``, ``batch_size``,
            ``seed``, ``device``, ``tracker_config``).

    Examples:
        >>> env = KinematicEnv(seed=0)
        >>> env.rollout(3)["next", "error_px2"].shape
        torch.Size([3, 1])
    """

    renders = True

    def __init__(self, config: KinematicConfig | None = None, **kwargs) -> None:
        self.config = config if config is not None else KinematicConfig()
        if self.config.frame.dim != 2 and (
            kwargs.get("from_pixels") or kwargs.get("obs_source") == "vision"
        ):
            raise ValueError("KinematicEnv draws camera frames in the image frame only")
        super().__init__(self.config, **kwargs)
        cfg = self.config
        self._home = np.asarray(cfg.home_px, dtype=np.float64)
        self._rest = np.asarray(cfg.tissue_rest_px, dtype=np.float64)
        self._coupling = np.asarray(cfg.coupling, dtype=np.float64)
        h = cfg.workspace_half_px
        self._workspace = np.stack([self._home - h, self._home + h], axis=1)
        self._wrists = np.repeat(self._home[None], self.batch_size.numel(), axis=0)
        self._targets[:] = self._rest
        self._make_specs()

    def _tissue(self, wrist_px: np.ndarray) -> np.ndarray:
        return self._rest + self._coupling @ (wrist_px - self._home)

    def _start_episode(self, index: int, rng: np.random.Generator) -> None:
        self._wrists[index] = self._home

    def _workspaces(self) -> np.ndarray:
        return np.repeat(self._workspace[None], self.batch_size.numel(), axis=0)

    def _wrist_px(self) -> np.ndarray:
        return self._wrists.copy()

    def _move_wrists(self, desired_px: np.ndarray) -> np.ndarray:
        self._wrists = np.array(desired_px, dtype=np.float64)
        return np.zeros(desired_px.shape[:-1])

    def _read(self) -> dict[str, np.ndarray]:
        tissue = np.stack([self._tissue(w) for w in self._wrists])
        out = {self.frame.tissue_key: tissue, self.frame.robot_key: self._wrists.copy()}
        if self.from_pixels:
            from tissuerl.vision.synthetic import render_scene

            size = (self.config.image_width, self.config.image_height)
            pairs = zip(tissue, self._wrists, strict=True)
            out["pixels"] = np.stack([render_scene(t, w, size=size) for t, w in pairs])
        return out

    def _settled_tissue(self, wrist_px: np.ndarray, index: int) -> np.ndarray:
        return self._tissue(np.asarray(wrist_px, dtype=np.float64))

    def true_jacobian(self) -> torch.Tensor:
        """d tissue / d wrist, ``[P * D, A * D]``: the exact image Jacobian of this toy."""
        p, a, d = self.num_points, self.num_arms, self.frame.dim
        jac = np.zeros((p, d, a, d))
        for axis in range(d):
            jac[:, axis, :, axis] = self._coupling
        return torch.as_tensor(jac.reshape(p * d, a * d), dtype=torch.float32)
