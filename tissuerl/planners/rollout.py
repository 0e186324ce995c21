"""Batched prediction of candidate plans: the inner loop that every shooting planner shares.

Candidates are passed as commanded wrist displacements laid out ``[D A, H, B, N]``
(coordinate rows ``a*D + c``, then step, env, candidate; ``D`` coordinates per position, 2 in
the image frame and 3 in a camera frame, read from the positions' last axis). Keeping
candidates on the last axis makes every product a wide ``[features, candidates]`` matrix
product, which is what the CPU does fast; see :class:`CandidateRollout` for the rest of the
reasoning.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.models.dynamics import ACTIVATIONS

__all__ = [
    "CandidateRollout",
    "CostFn",
    "StateCost",
    "StepHook",
    "best_prefix",
    "workspace_bounds",
]

#: A task cost: ``(tissue_px [..., P, 2], target_px [..., P, 2]) -> [...]``, lower is better.
CostFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
#: A running cost on the predicted states: ``(tissue_px [..., P, 2], robot_px [..., A, 2]) ->
#: [...]``, px² (e.g. :class:`~tissuerl.planners.occlusion.OcclusionCost`). A prefix of ``h``
#: steps pays it for every state it passes through, ``1..h``, on top of the task cost of its
#: last state: a plan that covers a marker on its way costs more than one that goes around.
StateCost = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
#: Called after each predicted step ``h`` with the tissue's error from the target,
#: ``T - target`` as ``[2P, B*N]`` (rows ``p*2 + c``, columns ``b*N + n``). It may read the
#: error, not keep it: the fast path updates it in place at the next step.
StepHook = Callable[[int, torch.Tensor], None]


def workspace_bounds(
    workspace_px: torch.Tensor | None,
    batch: int,
    num_arms: int,
    device: torch.device,
    dim: int = 2,
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Per-env lower/upper wrist bounds ``[B, A, D]`` from ``[A, 2, D]`` or ``[B, A, 2, D]``."""
    if workspace_px is None:
        return None
    ws = torch.as_tensor(workspace_px, dtype=torch.float32, device=device)
    if ws.shape[-3:] != (num_arms, 2, dim):
        raise ValueError(
            f"workspace_px must be [A, 2, {dim}] (per arm [lower corner, upper corner]) with "
            f"A={num_arms}, got shape {tuple(ws.shape)}"
        )
    ws = ws.expand(batch, num_arms, 2, dim)
    return ws[..., 0, :], ws[..., 1, :]


class CandidateRollout:
    """Predicts the task cost after every prefix ``h = 1..H`` of many candidate plans.

    Wrists follow the commanded displacements and are clamped to the workspace each step (as
    the environment clips its commands), and the model sees the displacement actually made.

    Models with a ``fused_layers()`` method (:class:`~tissuerl.models.TissueDynamics` and its
    ensemble) take a fast path written for the paper's budget (10,000 candidates x 12 steps in
    a few milliseconds on two CPU cores), where each torch op costs several microseconds of
    dispatch and most ops stream a few hundred kilobytes:

    - normalisation is folded into the weights (``fused_layers()``);
    - the state is the tissue's *error* from the target, ``E = T - target``, so the cost is a
      plain sum of squares and the target becomes a per-env first-layer bias;
    - the first-layer input is one kept ``[r_A, env indicators, E, r_B]`` buffer updated in
      place: the wrists' positions before and after the step take turns in slots A and B
      (two copies of the first-layer weights, one per order), the displacement
      ``r_{h+1} - r_h`` is folded into those weights, the indicator rows carry each env's
      bias, and ``E`` is updated in place by the last layer, so a step writes only what is
      new and its working set stays in cache;
    - every product writes into kept memory (fresh megabyte tensors cost page faults), and
      views are made once per shape.

    Any other model is called through ``model.velocity(tissue_px, robot_px, action)``, step by
    step. The fast path notices in-place changes to the model's tensors (training steps,
    ``load_state_dict``, fitting the normalisers); a model whose tensors are *replaced* needs
    a new rollout (planners make one when moved with ``.to(device)``).

    Args:
        model: the world model (``velocity``; ``fused_layers`` optional).
        cost_fn: the task cost, by default the env's own :func:`tissuerl.costs.total_error`.
        workspace_px: ``[A, 2, 2]`` (or ``[B, A, 2, 2]``) per-arm ``[[u_min, v_min],
            [u_max, v_max]]``; ``None`` leaves the wrists unbounded.
        buffers: the fast path's kept buffers, shared with other rollouts that run one after
            another on models of one shape (an ensemble's members,
            :class:`~tissuerl.planners.members.MemberRollout`); ``None``: its own.
        state_cost: a :data:`StateCost` on the predicted tissue and wrists (after the
            workspace clamp), summed over each prefix's steps and added to its task cost;
            ``None``: none.
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        cost_fn: CostFn = total_error,
        workspace_px: torch.Tensor | None = None,
        buffers: dict | None = None,
        state_cost: StateCost | None = None,
    ) -> None:
        self.model = model
        self.cost_fn = cost_fn
        self.state_cost = state_cost
        self.workspace_px = workspace_px
        self._buffers: dict[tuple, dict] = {} if buffers is None else buffers
        self._weights_key: tuple | None = None
        self._weights: tuple | None = None
        self._tensors: list[torch.Tensor] | None = None
        self._bounds: tuple = (None, None, None)  # (workspace_px, key, bounds)

    # -- fast path -------------------------------------------------------------------------
    def _model_version(self) -> tuple:
        # Walking the module tree costs ~50 us a call: keep its tensors and read their version
        # counters, which every in-place update bumps (optimiser steps, load_state_dict,
        # Normalizer.fit). Planners rebuild their rollout when moved to another device.
        if self._tensors is None:
            self._tensors = list(self.model.parameters()) + list(self.model.buffers())
        return tuple(t._version for t in self._tensors)

    def _fused_weights(self, num_robot_rows: int):
        key = self._model_version()
        if key != self._weights_key:
            weights, biases, activation = self.model.fused_layers()
            r = num_robot_rows
            s = weights[0].shape[1] - 2 * r
            w1 = weights[0]
            w_t, w_r, w_a = w1[:, :s], w1[:, s : s + r], w1[:, s + r :]
            rest = [
                torch.cat([w, b[:, None]], 1).contiguous()
                for w, b in zip(weights[1:], biases[1:], strict=True)
            ]
            # the first layer split by input: r_h (the displacement r_{h+1} - r_h folded in),
            # tissue, r_{h+1}, bias; _fused lays them out over its window
            self._weights = (w_r - w_a, w_t, w_a, biases[0], rest, ACTIVATIONS[activation][1])
            self._weights_key = key
        return self._weights

    def _buffers_for(self, horizon, batch, n, r, s, width, hidden, device) -> dict:
        """Kept buffers and views for one ``(H, B, N)``, with their constant rows filled."""
        key = (horizon, batch, n, r, s, width, tuple(hidden), device)
        bufs = self._buffers.get(key)
        if bufs is not None:
            return bufs
        self._buffers.clear()  # keep one shape: planners use one (H, B, N) at a time
        m = batch * n
        # One first-layer input [slot A, env indicators, E, slot B], updated in place: the
        # wrists' old and new positions take turns in the two slots, so each step writes
        # only the new one (and E in place), and everything a step touches stays in cache.
        window = torch.empty(2 * r + batch + s, m, device=device)
        window[r : r + batch].view(batch, batch, n).zero_()
        for b in range(batch):  # env indicator rows: 1 on that env's candidates
            window[r + b].view(batch, n)[b].fill_(1.0)
        hid = [torch.empty(h + 1, m, device=device) for h in hidden]
        for buf in hid:
            buf[-1].fill_(1.0)  # the bias row
        cost = torch.empty(horizon, batch, n, device=device)
        slots = (window[:r].view(r, batch, n), window[r + batch + s :].view(r, batch, n))
        first = torch.empty(2, width, 2 * r + batch + s, device=device)  # weights, both orders
        bufs = {
            "window": window,
            "error": window[r + batch : r + batch + s],
            "slots": slots,
            "hid": hid,
            "pre": [buf[:-1] for buf in hid],
            "first": first,
            "firsts": first.unbind(0),
            "sq": torch.empty(s, m, device=device),
            "ones": torch.ones(1, s, device=device),
            "cost": cost,
            # Slicing is not free at this budget (hundreds of views per call): make them once.
            "costs": [cost[h].view(1, m) for h in range(horizon)],
        }
        self._buffers[key] = bufs
        return bufs

    def _fused(
        self, tissue, robot, target, disp, bounds, max_step_px, step, on_step
    ) -> torch.Tensor:
        r, horizon, batch, n = disp.shape
        dim = tissue.shape[-1]  # coordinates per position
        s = tissue.shape[-2] * dim
        w_now, w_t, w_next, b1, rest, act_ = self._fused_weights(r)
        width = w_t.shape[0]
        hidden = ([width] + [w.shape[0] for w in rest[:-1]]) if rest else []
        bufs = self._buffers_for(horizon, batch, n, r, s, width, hidden, disp.device)
        window, error, slots, hid, pre = (
            bufs[k] for k in ("window", "error", "slots", "hid", "pre")
        )
        first, firsts, sq, ones = bufs["first"], bufs["firsts"], bufs["sq"], bufs["ones"]
        # The state is the tissue's error from the target, E = T - target, so the cost is its
        # plain sum of squares; the target moves into a per-env first-layer bias.
        goal = target.reshape(batch, s).T  # [S, B]
        if bufs.get("weights") is not self._weights:
            # first[0]: r_h in slot A, r_{h+1} in slot B (even steps); first[1]: swapped
            for k, (a, b) in enumerate(((w_now, w_next), (w_next, w_now))):
                first[k, :, :r].copy_(a)
                first[k, :, r + batch : r + batch + s].copy_(w_t)
                first[k, :, r + batch + s :].copy_(b)
            bufs["weights"] = self._weights
        torch.addmm(b1[:, None], w_t, goal, out=first[0, :, r : r + batch])
        first[1, :, r : r + batch].copy_(first[0, :, r : r + batch])
        slots[0].copy_(robot.reshape(batch, r).T[:, :, None])
        error.view(s, batch, n).copy_((tissue.reshape(batch, s).T - goal)[..., None])
        first_clamped = horizon
        if bounds is not None:
            lo, hi = (b.reshape(batch, r).T[:, :, None] for b in bounds)
            # Wrists cannot reach a wall before step ``margin / max_step``: skip the clamp there.
            margin = float(torch.minimum(robot - bounds[0], bounds[1] - robot).min())
            if max_step_px is None:
                unit = 1.0 if step is None else float(step.max())
                max_step_px = float(disp.abs().max()) * unit
            first_clamped = 0 if max_step_px <= 0 else max(0, int(margin // max_step_px))
        if step is not None:
            step_b = float(step) if batch == 1 else step.view(1, batch, 1)
        fast_cost = self.cost_fn is total_error
        if not fast_cost:
            target_b = target.reshape(batch, 1, s // dim, dim)
            goal_b = goal[:, :, None]
        cost = bufs["cost"]
        running = 0.0  # the state cost summed over the prefix
        for h, (d, cost_h) in enumerate(zip(disp.unbind(1), bufs["costs"], strict=True)):
            now, nxt = slots[h % 2], slots[1 - h % 2]
            if step is None:
                torch.add(now, d, out=nxt)
            elif batch == 1:
                torch.add(now, d, alpha=step_b, out=nxt)
            else:
                torch.addcmul(now, d, step_b, out=nxt)
            if h + 1 > first_clamped:
                torch.maximum(nxt, lo, out=nxt)
                torch.minimum(nxt, hi, out=nxt)
            if rest:
                torch.mm(firsts[h % 2], window, out=pre[0])
                act_(pre[0])
                for i, w in enumerate(rest[:-1]):
                    torch.mm(w, hid[i], out=pre[i + 1])
                    act_(pre[i + 1])
                torch.addmm(error, rest[-1], hid[-1], out=error)  # in place: no copy
            else:  # an affine model: the first layer is the velocity
                torch.mm(firsts[h % 2], window, out=sq)
                error.add_(sq)
            if on_step is not None:
                on_step(h, error)
            if fast_cost:  # total_error: the sum of squares, as a product with ones
                torch.mul(error, error, out=sq)
                torch.mm(ones, sq, out=cost_h)
            else:  # absolute positions as [B, N, P, D], so any cost function applies
                torch.add(error.view(s, batch, n), goal_b, out=sq.view(s, batch, n))
                pts = sq.view(s // dim, dim, batch, n).permute(2, 3, 0, 1)
                cost[h].copy_(self.cost_fn(pts, target_b))
            if self.state_cost is not None:  # absolute positions: [B, N, P, D], [B, N, A, D]
                torch.add(error.view(s, batch, n), goal[:, :, None], out=sq.view(s, batch, n))
                pts = sq.view(s // dim, dim, batch, n).permute(2, 3, 0, 1)
                wrists = nxt.view(r // dim, dim, batch, n).permute(2, 3, 0, 1)
                running = running + self.state_cost(pts, wrists)
                cost[h].add_(running)
        return cost

    # -- generic path ----------------------------------------------------------------------
    def _generic(self, tissue, robot, target, disp, bounds, on_step) -> torch.Tensor:
        r, horizon, batch, n = disp.shape
        d = tissue.shape[-1]
        a, p = r // d, tissue.shape[-2]
        tis = tissue[:, None].expand(batch, n, p, d).reshape(batch * n, p, d)
        rob = robot[:, None].expand(batch, n, a, d).reshape(batch * n, a, d)
        if bounds is not None:
            lo = bounds[0][:, None].expand(batch, n, a, d).reshape(batch * n, a, d)
            hi = bounds[1][:, None].expand(batch, n, a, d).reshape(batch * n, a, d)
        costs, running = [], 0.0  # running: the state cost summed over the prefix
        for h in range(horizon):
            move = disp[:, h].permute(1, 2, 0).reshape(batch * n, a, d)
            new_rob = rob + move
            if bounds is not None:
                new_rob = torch.maximum(torch.minimum(new_rob, hi), lo)
            tis = tis + self.model.velocity(tis, rob, new_rob - rob)
            rob = new_rob
            if on_step is not None:
                error = tis.view(batch, n, p, d) - target[:, None]
                on_step(h, error.reshape(batch * n, d * p).T)
            cost = self.cost_fn(tis.view(batch, n, p, d), target[:, None])
            if self.state_cost is not None:  # summed over the prefix's states
                running = running + self.state_cost(
                    tis.view(batch, n, p, d), rob.view(batch, n, a, d)
                )
                cost = cost + running
            costs.append(cost)
        return torch.stack(costs)

    def prefix_costs(
        self,
        tissue_px: torch.Tensor,
        robot_px: torch.Tensor,
        target_px: torch.Tensor,
        displacement: torch.Tensor,
        *,
        max_step_px: float | None = None,
        step_px: torch.Tensor | None = None,
        on_step: StepHook | None = None,
    ) -> torch.Tensor:
        """Predicted cost after each prefix of each candidate.

        Args:
            tissue_px: current tissue positions, pixels, ``[B, P, 2]``.
            robot_px: current wrist positions, pixels, ``[B, A, 2]``.
            target_px: desired tissue positions, pixels, ``[B, P, 2]``.
            displacement: commanded wrist displacements, pixels, ``[2A, H, B, N]`` (in steps
                of ``step_px`` when that is given).
            max_step_px: an upper bound on ``|displacement|`` in pixels if the caller knows
                one (saves a pass over the candidates when deciding where clamping can matter).
            step_px: ``[B]`` pixels per unit of ``displacement`` in each env (saves the caller
                a pass scaling the candidates); ``None`` means displacements are in pixels.
            on_step: a :data:`StepHook` called with the predicted error after every step.

        Returns:
            ``cost[h, b, n]`` after applying steps ``0..h`` of candidate ``n`` in env ``b``,
            ``[H, B, N]``. (The fast path returns a buffer that the next call overwrites.)
        """
        batch, a, d = robot_px.shape
        if displacement.shape[0] != d * a or displacement.shape[2] != batch:
            raise ValueError(
                f"displacement must be [D A, H, B, N] = [{d * a}, H, {batch}, N], "
                f"got {tuple(displacement.shape)}"
            )
        bounds = self._workspace_bounds(batch, a, displacement.device, d)
        with torch.inference_mode():
            if hasattr(self.model, "fused_layers"):
                return self._fused(
                    tissue_px,
                    robot_px,
                    target_px,
                    displacement,
                    bounds,
                    max_step_px,
                    step_px,
                    on_step,
                )
            if step_px is not None:
                displacement = displacement * step_px.view(1, 1, batch, 1)
            return self._generic(tissue_px, robot_px, target_px, displacement, bounds, on_step)

    def _workspace_bounds(self, batch: int, num_arms: int, device, dim: int = 2) -> tuple | None:
        source, key, bounds = self._bounds
        if source is not self.workspace_px or key != (batch, num_arms, device, dim):
            bounds = workspace_bounds(self.workspace_px, batch, num_arms, device, dim)
            self._bounds = (self.workspace_px, (batch, num_arms, device, dim), bounds)
        return bounds


def best_prefix(costs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The best (candidate, prefix length) pair per env from prefix costs ``[H, B, N]``.

    Ties go to the shortest prefix (then the lowest candidate index): stopping early is
    preferred when it predicts no worse.

    Returns:
        ``(h_index [B], candidate [B], cost [B])``; the prefix length is ``h_index + 1``.
    """
    # amin, then argmin over the chosen row only: argmin over all of [H, B, N] is a scalar
    # loop on the CPU, ~10x slower, and this budget has no room for it.
    per_h = costs.amin(dim=2)  # [H, B]
    h_index = per_h.argmin(dim=0)  # first minimum = shortest prefix
    cand = torch.stack([costs[h, b].argmin() for b, h in enumerate(h_index.tolist())])
    envs = torch.arange(costs.shape[1], device=costs.device)
    return h_index, cand, per_h[h_index, envs]
