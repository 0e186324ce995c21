"""The planner interface: a TensorDict module from the observation to an ``action``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from tissuerl.frames import IMAGE, Frame

__all__ = ["Planner"]


class Planner(TensorDictModuleBase):
    """Base class of tissuerl's planners and controllers.

    A planner reads ``tissue_px`` ``[..., P, 2]``, ``robot_px`` ``[..., A, 2]`` and
    ``target_px`` ``[..., P, 2]`` and writes ``action`` ``[..., A, 2]`` (wrist displacement in
    pixels for one control period), so ``env.rollout(n, policy=planner)`` works on
    :class:`~tissuerl.envs.TissueEnv` and on any env with these keys. Any leading batch shape
    works, including none (an env with ``batch_size=()``). A planner in another ``frame``
    (:data:`tissuerl.frames.CAMERA`) reads that frame's keys (``tissue_mm`` ``[..., P, 3]``
    and so on) and writes a displacement in its unit; ``plan``'s arguments keep their
    ``_px`` names.

    Subclasses implement one method, :meth:`plan`, over a single leading batch dimension ``B``,
    and may record what they decided with :meth:`_record` (kept as ``last_plan``,
    ``last_horizon``, ``last_cost``, reshaped to the caller's batch shape). Stateful planners
    (warm starts, the Jacobian servo) also override :meth:`reset`; call it between episodes.

    This does not subclass torchrl's ``MPCPlannerBase``: that class needs an env at
    construction (it takes its ``in_keys`` from the env's observation spec, refuses batch-locked
    envs such as ``TissueEnv``, and plans by ``env.rollout`` over a ``ModelBasedEnvBase``). Our
    planners query the world model directly (a tensordict rollout is ~10x too slow for the
    paper's 10,000 x 12 candidates per 0.5 s period) and must run without an env, so the base
    would add a fake env and give nothing back.

    Args:
        device: where the planner computes (observations are moved there and the action is
            returned on the observation's device).
        frame: the frame of the positions it reads (default: image pixels).

    Examples:
        >>> import torch
        >>> class Stop(Planner):
        ...     def plan(self, tissue_px, robot_px, target_px):
        ...         return torch.zeros_like(robot_px)
        >>> from tensordict import TensorDict
        >>> td = TensorDict(tissue_px=torch.zeros(4, 2), robot_px=torch.zeros(2, 2),
        ...                 target_px=torch.ones(4, 2))
        >>> Stop()(td)["action"].shape
        torch.Size([2, 2])
    """

    def __init__(self, *, device: torch.device | str | None = None, frame: Frame = IMAGE) -> None:
        super().__init__()
        self.frame = frame
        self.in_keys = [frame.tissue_key, frame.robot_key, frame.target_key]
        self.out_keys = ["action"]
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self._batch_shape: torch.Size | None = None
        self.last_plan: torch.Tensor | None = None
        self.last_horizon: torch.Tensor | None = None
        self.last_cost: torch.Tensor | None = None

    def plan(
        self, tissue_px: torch.Tensor, robot_px: torch.Tensor, target_px: torch.Tensor
    ) -> torch.Tensor:
        """The action for each env.

        Args:
            tissue_px: tissue positions, pixels, ``[B, P, 2]``.
            robot_px: wrist positions, pixels, ``[B, A, 2]``.
            target_px: desired tissue positions, pixels, ``[B, P, 2]``.

        Returns:
            Wrist displacements for this control period, pixels, ``[B, A, 2]``.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement plan()")

    def reset(self) -> None:
        """Forgets per-episode state (warm starts, estimates). Call between episodes."""

    def _record(
        self,
        *,
        plan: torch.Tensor | None = None,
        horizon: torch.Tensor | None = None,
        cost: torch.Tensor | None = None,
    ) -> None:
        """Stores inspectable results given with a leading ``B``, in the caller's batch shape."""
        self.last_plan = self._unflatten(plan)
        self.last_horizon = self._unflatten(horizon)
        self.last_cost = self._unflatten(cost)

    def _unflatten(self, x: torch.Tensor | None) -> torch.Tensor | None:
        """``[B, ...]`` -> ``[*batch_shape, ...]`` of the current call (unchanged outside one)."""
        if x is None or self._batch_shape is None:
            return x
        return x.reshape(tuple(self._batch_shape) + tuple(x.shape[1:]))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tissue, robot, target = (tensordict.get(key) for key in self.in_keys)
        batch_shape = tissue.shape[:-2]
        flat = [
            x.reshape(-1, *x.shape[-2:]).to(self.device, torch.float32)
            for x in (tissue, robot, target)
        ]
        self._batch_shape = batch_shape
        try:
            action = self.plan(*flat)
        finally:
            self._batch_shape = None
        action = action.reshape(*batch_shape, *action.shape[-2:]).to(robot.device, robot.dtype)
        tensordict.set(self.out_keys[0], action)
        return tensordict
