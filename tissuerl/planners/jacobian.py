"""Model-free baseline: image-Jacobian visual servoing with Broyden updates."""

from __future__ import annotations

import torch

from tissuerl.frames import IMAGE, Frame
from tissuerl.planners.base import Planner

__all__ = ["JacobianServo"]


class JacobianServo(Planner):
    """Image-Jacobian servoing of tissue points through wrist motion, learned online.

    The baseline of the cited deformable-manipulation literature (Navarro-Alarcon et al.,
    Alambeigi et al.): a Jacobian ``J`` ``[2P, 2A]`` maps a wrist displacement to the
    tissue-point displacement it causes. It is initialised by small probing moves (each wrist
    coordinate in turn, ``+probe_px`` then back, least squares over the measured pairs),
    then refined every step by Broyden's rank-one rule
    ``J += rate * (ds - J dr) dr^T / (dr^T dr)`` from the measured wrist and tissue motion.
    The command is the damped least-squares step toward the target,
    ``dr = gain * (J^T J + damping^2 I)^-1 J^T (target - tissue)``, saturated to
    ``max_step_px`` per wrist (keeping direction) and kept inside ``workspace_px``.

    It is stateful: call :meth:`reset` between episodes. ``last_plan`` is the command
    ``[..., 1, A, 2]``, ``last_cost`` the current total error in px², ``jacobian`` the estimate.

    Args:
        probe_px: size of the probing moves in pixels.
        gain: fraction of the least-squares step taken each period.
        damping: damping of the pseudo-inverse, pixels (regularises poorly observed motions).
        max_step_px: per-wrist saturation of the command, pixels.
        broyden_rate: Broyden update step in ``(0, 1]``.
        min_motion_px: wrist motions shorter than this (clipped at a wall) do not update ``J``.
        workspace_px: ``[A, 2, 2]`` wrist bounds, or ``None``.
        device: where it computes.
        frame: the positions' frame (a camera frame's ``J`` is ``[3P, 3A]``, in mm).

    Examples:
        >>> import torch
        >>> servo = JacobianServo(probe_px=1.0)
        >>> robot, tissue = torch.zeros(1, 2, 2), torch.zeros(1, 4, 2)
        >>> servo.plan(tissue, robot, torch.ones(1, 4, 2))  # first probe: wrist 0, +u
        tensor([[[1., 0.],
                 [0., 0.]]])
    """

    def __init__(
        self,
        *,
        probe_px: float = 2.0,
        gain: float = 0.5,
        damping: float = 0.5,
        max_step_px: float = 10.0,
        broyden_rate: float = 1.0,
        min_motion_px: float = 0.05,
        workspace_px: torch.Tensor | None = None,
        device: torch.device | str | None = None,
        frame: Frame = IMAGE,
    ) -> None:
        super().__init__(device=device, frame=frame)
        if probe_px <= 0 or max_step_px <= 0 or not 0 < broyden_rate <= 1:
            raise ValueError("need probe_px > 0, max_step_px > 0 and 0 < broyden_rate <= 1")
        self.probe_px = float(probe_px)
        self.gain = float(gain)
        self.damping = float(damping)
        self.max_step_px = float(max_step_px)
        self.broyden_rate = float(broyden_rate)
        self.min_motion_px = float(min_motion_px)
        self.workspace_px = None if workspace_px is None else torch.as_tensor(workspace_px)
        self.reset()

    def reset(self) -> None:
        self.jacobian: torch.Tensor | None = None
        self._probe_step = 0
        self._pairs: list[tuple[torch.Tensor, torch.Tensor]] = []
        self._prev: tuple[torch.Tensor, torch.Tensor] | None = None

    def to(self, *args, **kwargs):
        device = torch._C._nn._parse_to(*args, **kwargs)[0]
        out = super().to(*args, **kwargs)
        if device is not None:
            self.device = torch.device(device)
            self.reset()
        return out

    def _probe(self, k: int, batch: int, num_arms: int) -> torch.Tensor:
        """Probe ``k``: coordinate ``k // 2`` moves ``+probe_px`` (even k) or back (odd k)."""
        move = torch.zeros(batch, self.frame.dim * num_arms, device=self.device)
        move[:, k // 2] = self.probe_px if k % 2 == 0 else -self.probe_px
        return move

    def _fit_initial(self) -> torch.Tensor:
        ds = torch.stack([p[0] for p in self._pairs], -1)  # [B, 2P, K]
        dr = torch.stack([p[1] for p in self._pairs], -1)  # [B, 2A, K]
        gram = dr @ dr.transpose(-1, -2)
        eye = torch.eye(gram.shape[-1], device=self.device)
        return torch.linalg.solve(gram + 1e-6 * eye, dr @ ds.transpose(-1, -2)).transpose(-1, -2)

    def _broyden(self, ds: torch.Tensor, dr: torch.Tensor) -> None:
        norm2 = (dr * dr).sum(-1, keepdim=True)  # [B, 1]
        moved = norm2 > self.min_motion_px**2
        residual = ds - (self.jacobian @ dr.unsqueeze(-1)).squeeze(-1)
        update = (
            self.broyden_rate
            * residual.unsqueeze(-1)
            * dr.unsqueeze(-2)
            / norm2.clamp_min(1e-12).unsqueeze(-1)
        )
        self.jacobian = self.jacobian + torch.where(
            moved.unsqueeze(-1), update, torch.zeros_like(update)
        )

    def _control(self, error: torch.Tensor) -> torch.Tensor:
        j = self.jacobian
        jt = j.transpose(-1, -2)
        eye = torch.eye(j.shape[-1], device=self.device)
        step = torch.linalg.solve(
            jt @ j + self.damping**2 * eye, (jt @ error.unsqueeze(-1))
        ).squeeze(-1)
        return self.gain * step

    def plan(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, target_px: torch.Tensor
    ) -> torch.Tensor:
        with torch.no_grad():
            batch, num_arms = robot_px.shape[0], robot_px.shape[-2]
            s = tissue_px.reshape(batch, -1)
            r = robot_px.reshape(batch, -1)
            if self._prev is not None and self._prev[0].shape != s.shape:
                self.reset()  # a different batch: start over
            if self._prev is not None:
                ds, dr = s - self._prev[0], r - self._prev[1]
                if self.jacobian is None:
                    self._pairs.append((ds, dr))
                else:
                    self._broyden(ds, dr)
            num_probes = 2 * self.frame.dim * num_arms
            if self.jacobian is None and self._probe_step >= num_probes:
                self.jacobian = self._fit_initial()
                self._pairs = []
            if self.jacobian is None:
                command = self._probe(self._probe_step, batch, num_arms)
                self._probe_step += 1
            else:
                command = self._control(target_px.reshape(batch, -1) - s)
            command = command.reshape(batch, num_arms, self.frame.dim)
            norm = command.norm(dim=-1, keepdim=True)
            command = command * (self.max_step_px / norm.clamp_min(self.max_step_px))
            if self.workspace_px is not None:
                ws = self.workspace_px.to(self.device, torch.float32)
                command = (
                    torch.minimum(torch.maximum(robot_px + command, ws[..., 0, :]), ws[..., 1, :])
                    - robot_px
                )
            self._prev = (s.clone(), r.clone())
            error = (target_px - tissue_px).pow(2).sum((-2, -1))
            self._record(
                plan=command.unsqueeze(1),
                horizon=torch.ones(batch, dtype=torch.long, device=self.device),
                cost=error,
            )
            return command
