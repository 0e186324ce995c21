"""What the instruments hide in the image, predicted from where the wrists and markers will be.

The paper kept its arms in small workspaces so that they never covered a marker; with the full
workspace, a wrist or its instrument shaft can pass over a tissue marker, and a marker the
camera cannot see is one the tracker must guess (its Kalman filter bridges a few frames) and
may, when it reappears beside another, hand to the wrong label. :class:`OcclusionCost` is a
cost on predicted states, so a planner can avoid plans that hide markers: a
:data:`~tissuerl.planners.rollout.StateCost` added to the task cost
(``RandomShooting(..., state_cost=OcclusionCost(view))``, ``--occlusion WEIGHT``).

The geometry is the camera's, in pixels (:class:`InstrumentView`, from
``TissueEnv.instrument_view()``). A shaft is a straight cylinder rising from its wrist at a
fixed angle, so it moves with the wrist without turning, and the images of all its positions
share one vanishing point ``V`` (the image of its direction). A cylinder's outline converges at
its axis' vanishing point, and its image width is proportional to the distance from ``V``
(both fall as ``1 / depth``), so a shaft covers the wedge with apex ``V`` that starts at the
wrist and opens away from ``V`` (towards the camera, where the shaft rises):

    covered(m)  <=>  s >= L   and   |q x e| < w s / L + r_m + c

with ``q = m - V``, ``L = |wrist - V|``, ``e = (wrist - V) / L``, ``s = q . e``, ``w`` the
shaft's half-width at the wrist, ``r_m`` a marker's radius and ``c`` a clearance. At the wrist,
the shaft's rounded end and the wrist disc cover the markers within ``max(w, r_w) + r_m + c``.
Exact for a camera above a flat sheet; a marker's own height and the sheet's sag shift it by
a fraction of a pixel, which the clearance absorbs.
"""

from __future__ import annotations

import dataclasses

import torch

__all__ = ["DEFAULT_WEIGHT", "InstrumentView", "OcclusionCost"]

#: The weight tuned on the ``occlusion`` task's first 20 episodes from seed 5000 (LfD, the
#: paper's simulation MPC): 0.03 and 0.1 hid 7 and 18 marker-frames, against 96 without the
#: term, and reached all 20; heavier weights keep away from targets that need a marker under a
#: shaft (``docs/results.md``).
DEFAULT_WEIGHT = 0.03


@dataclasses.dataclass(frozen=True, eq=False)  # tensors: compare their values yourself
class InstrumentView:
    """How the instruments look in one camera, in pixels.

    Args:
        vanishing_px: ``[A, 2]`` each arm's shaft's vanishing point (the image of its
            direction, pointing away from the camera), pixels.
        shaft_half_width_px: ``[A]`` each shaft's half-width in the image at its wrist, pixels
            (0: that arm has no shaft in view, only its wrist disc covers markers).
        wrist_radius_px: radius of a wrist disc in the image, pixels.
        marker_radius_px: radius of a tissue marker in the image, pixels.
    """

    vanishing_px: torch.Tensor
    shaft_half_width_px: torch.Tensor
    wrist_radius_px: float
    marker_radius_px: float

    def __post_init__(self) -> None:
        v = torch.as_tensor(self.vanishing_px, dtype=torch.float32)
        w = torch.as_tensor(self.shaft_half_width_px, dtype=torch.float32)
        if v.ndim != 2 or v.shape[-1] != 2 or w.shape != v.shape[:1]:
            raise ValueError(
                f"InstrumentView needs vanishing_px [A, 2] and shaft_half_width_px [A], got "
                f"{tuple(v.shape)} and {tuple(w.shape)}"
            )
        if not (torch.isfinite(v).all() and (w >= 0).all()):
            raise ValueError("InstrumentView: vanishing points must be finite, widths >= 0")
        if self.wrist_radius_px < 0 or self.marker_radius_px < 0:
            raise ValueError("InstrumentView: radii must be >= 0 pixels")
        object.__setattr__(self, "vanishing_px", v)
        object.__setattr__(self, "shaft_half_width_px", w)

    @property
    def num_arms(self) -> int:
        """Arms (instruments) in view."""
        return self.vanishing_px.shape[0]


class OcclusionCost:
    """A cost on predicted states: how deep the tissue markers lie inside what covers them.

    For each marker, the depth is how far inside the nearest cover (a shaft's wedge or a wrist
    disc, widened by the marker's radius and ``clearance_px``) it lies, in pixels, 0 when it
    is clear; the cost is ``weight`` times the sum over markers of the squared depth, px²,
    the unit of the task cost it is added to. A marker at the middle of an 8 mm shaft (28 px
    wide at the paper's camera) with the default clearance is about 26 px deep: 690 px² at
    weight 1, more than the paper task's typical initial error; the default weight
    (:data:`DEFAULT_WEIGHT`) makes it 21 px² a step, which a planner pays on every step of a
    plan it is covered for.

    Args:
        view: the instruments' geometry in this camera (``TissueEnv.instrument_view()``).
        weight: px² per squared pixel of depth (> 0); the default is :data:`DEFAULT_WEIGHT`.
        clearance_px: extra margin around every cover, pixels (>= 0): the model's error in
            predicting where markers and wrists will be.

    Examples:
        >>> import torch
        >>> view = InstrumentView(torch.tensor([[2000.0, 240.0]]), torch.tensor([14.0]), 7.7, 6.3)
        >>> cost = OcclusionCost(view)
        >>> wrist = torch.tensor([[300.0, 240.0]])  # the shaft runs left, away from V
        >>> markers = torch.tensor([[200.0, 240.0], [400.0, 240.0], [200.0, 300.0]])
        >>> cost.depth_px(markers, wrist).round().tolist()  # under, beyond the wrist, clear
        [27.0, 0.0, 0.0]
    """

    def __init__(
        self, view: InstrumentView, *, weight: float = DEFAULT_WEIGHT, clearance_px: float = 6.0
    ) -> None:
        if not weight > 0:
            raise ValueError(f"OcclusionCost: weight must be > 0 (px² per px²), got {weight}")
        if not clearance_px >= 0:
            raise ValueError(f"OcclusionCost: clearance_px must be >= 0, got {clearance_px}")
        self.view, self.weight, self.clearance_px = view, float(weight), float(clearance_px)
        self._on: dict[torch.device, tuple[torch.Tensor, ...]] = {}

    def _geometry(self, device: torch.device) -> tuple[torch.Tensor, ...]:
        """The view on ``device``: vanishing points, shaft half-widths, radii at the wrists."""
        if device not in self._on:
            v = self.view
            half = v.shaft_half_width_px.to(device)
            # at the wrist, the shaft's rounded end and the wrist disc on top of it
            self._on[device] = (v.vanishing_px.to(device), half, half.clamp_min(v.wrist_radius_px))
        return self._on[device]

    def depth_px(self, tissue_px: torch.Tensor, robot_px: torch.Tensor) -> torch.Tensor:
        """How deep each marker lies inside its nearest cover, pixels (0: clear).

        Args:
            tissue_px: marker positions ``[..., P, 2]``, pixels.
            robot_px: wrist positions ``[..., A, 2]``, pixels (A as in the view).

        Returns:
            ``[..., P]`` depth in pixels.
        """
        return self._depth(tissue_px, robot_px).movedim(0, -1)

    def _depth(self, tissue_px: torch.Tensor, robot_px: torch.Tensor) -> torch.Tensor:
        """:meth:`depth_px` as ``[P, ...]``. It works on one coordinate plane at a time with the
        leading dims last: the rollouts hold their candidates as ``[P, 2, B, N]`` and pass views
        of it, so moving the dims back is free and every op streams contiguous memory (on the
        ``[..., P, 2]`` views themselves the cost took 10x the plan it was added to)."""
        if robot_px.shape[-2] != self.view.num_arms:
            raise ValueError(
                f"OcclusionCost: the view has {self.view.num_arms} instruments, robot_px has "
                f"{robot_px.shape[-2]} wrists"
            )
        vanish, half, cap = self._geometry(robot_px.device)
        margin = self.view.marker_radius_px + self.clearance_px
        lead = (1,) * (tissue_px.dim() - 2)
        m = tissue_px.movedim((-2, -1), (0, 1)).unsqueeze(1)  # [P, 1, 2, ...]
        w = robot_px.movedim((-2, -1), (0, 1)).unsqueeze(0)  # [1, A, 2, ...]
        vu, vv = (vanish[:, c].view(1, -1, *lead) for c in (0, 1))
        half, cap = half.view(1, -1, *lead), cap.view(1, -1, *lead)
        au, av = w[:, :, 0] - vu, w[:, :, 1] - vv  # from V to the wrist
        length = torch.hypot(au, av).clamp_min(1e-6)
        eu, ev = au / length, av / length
        qu, qv = m[:, :, 0] - vu, m[:, :, 1] - vv
        s = qu * eu + qv * ev  # distance from V along the axis
        perp = (qu * ev - qv * eu).abs()
        shaft = half * s / length + margin - perp
        shaft = torch.where((s >= length) & (half > 0), shaft, torch.zeros_like(shaft))
        disc = cap + margin - torch.hypot(m[:, :, 0] - w[:, :, 0], m[:, :, 1] - w[:, :, 1])
        return torch.maximum(shaft, disc).clamp_min(0.0).amax(dim=1)  # [P, ...]

    def covered(self, tissue_px: torch.Tensor, robot_px: torch.Tensor) -> torch.Tensor:
        """``[..., P]`` bool: the marker lies inside a cover (with the clearance)."""
        return self.depth_px(tissue_px, robot_px) > 0

    def __call__(self, tissue_px: torch.Tensor, robot_px: torch.Tensor) -> torch.Tensor:
        """The cost ``[...]``, px²: ``weight`` times the summed squared depths."""
        return self._depth(tissue_px, robot_px).square().sum(0).mul(self.weight)

    def __repr__(self) -> str:
        return f"OcclusionCost(weight={self.weight}, clearance_px={self.clearance_px})"
