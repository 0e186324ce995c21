"""Batched prediction of candidate plans: the inner loop that every shooting planner shares.

Candidates are passed as commanded wrist displacements laid out ``[2A, H, B, N]``
(coordinate rows ``a*2 + c``, then step, env, candidate). Keeping candidates on the last axis
makes every product a wide ``[features, candidates]`` matrix product, which is what the CPU does
fast; see :class:`CandidateRollout` for the rest of the reasoning.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from tissuerl.costs import total_error
from tissuerl.models.dynamics import ACTIVATIONS

__all__ = ["CandidateRollout", "CostFn", "best_prefix", "workspace_bounds"]

#: A task cost: ``(tissue_px [..., P, 2], target_px [..., P, 2]) -> [...]``, lower is better.
CostFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def workspace_bounds(
    workspace_px: torch.Tensor | None, batch: int, num_arms: int, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Per-env lower/upper wrist bounds ``[B, A, 2]`` from ``[A, 2, 2]`` or ``[B, A, 2, 2]``."""
    if workspace_px is None:
        return None
    ws = torch.as_tensor(workspace_px, dtype=torch.float32, device=device)
    if ws.shape[-3:] != (num_arms, 2, 2):
        raise ValueError(
            f"workspace_px must be [A, 2, 2] (per arm [[u_min, v_min], [u_max, v_max]]) with "
            f"A={num_arms}, got shape {tuple(ws.shape)}"
        )
    ws = ws.expand(batch, num_arms, 2, 2)
    return ws[..., 0, :], ws[..., 1, :]


class CandidateRollout:
    """Predicts the task cost after every prefix ``h = 1..H`` of many candidate plans.

    Wrists follow the commanded displacements and are clamped to the workspace each step (as
    the environment clips its commands), and the model sees the displacement actually made.

    Models with a ``fused_layers()`` method (:class:`~tissuerl.models.TissueDynamics` and its
    ensemble) take a fast path written for the paper's budget (10,000 candidates x 12 steps in
    a few milliseconds on two CPU cores): normalisation is folded into the weights; states live
    in one pre-allocated ``[H + 1, rows, candidates]`` buffer laid out
    ``[robot, 1, tissue]`` so that one window of it, ``[r_h, 1, T_h, r_{h+1}]``, is the whole
    first-layer input (robot position, bias, tissue, and the displacement as
    ``r_{h+1} - r_h`` folded into the weights); every product writes into pre-allocated memory,
    since allocating megabyte temporaries costs as much as the arithmetic. Any other model is
    called through ``model.velocity(tissue_px, robot_px, action)``, step by step.

    Args:
        model: the world model (``velocity``; ``fused_layers`` optional).
        cost_fn: the task cost, by default the env's own :func:`tissuerl.costs.total_error`.
        workspace_px: ``[A, 2, 2]`` (or ``[B, A, 2, 2]``) per-arm ``[[u_min, v_min],
            [u_max, v_max]]``; ``None`` leaves the wrists unbounded.
    """

    def __init__(
        self,
        model: nn.Module,
        *,
        cost_fn: CostFn = total_error,
        workspace_px: torch.Tensor | None = None,
    ) -> None:
        self.model = model
        self.cost_fn = cost_fn
        self.workspace_px = workspace_px
        self._buffers: dict[tuple, dict[str, torch.Tensor]] = {}
        self._weights_key: tuple | None = None
        self._weights: tuple[torch.Tensor, list[torch.Tensor], Callable] | None = None

    # -- fast path -------------------------------------------------------------------------
    def _model_version(self) -> tuple:
        tensors = list(self.model.parameters()) + list(self.model.buffers())
        return tuple((id(t), t._version, t.device) for t in tensors)

    def _fused_weights(self, num_robot_rows: int):
        key = self._model_version()
        if key != self._weights_key:
            weights, biases, activation = self.model.fused_layers()
            r = num_robot_rows
            s = weights[0].shape[1] - 2 * r
            w1 = weights[0]
            w_t, w_r, w_a = w1[:, :s], w1[:, s : s + r], w1[:, s + r :]
            first = torch.cat([w_r - w_a, biases[0][:, None], w_t, w_a], 1).contiguous()
            rest = [
                torch.cat([w, b[:, None]], 1).contiguous()
                for w, b in zip(weights[1:], biases[1:], strict=True)
            ]
            self._weights = (first, rest, ACTIVATIONS[activation][1])
            self._weights_key = key
        return self._weights

    def _buffer(
        self, key: tuple, shapes: dict[str, tuple[int, ...]], device
    ) -> dict[str, torch.Tensor]:
        bufs = self._buffers.get(key)
        if bufs is None:
            self._buffers.clear()  # keep one shape: planners use one (H, B, N) at a time
            bufs = {name: torch.empty(shape, device=device) for name, shape in shapes.items()}
            self._buffers[key] = bufs
        return bufs

    def _views(self, bufs, horizon, rows, r, batch, n):
        # Slicing is not free at this budget (hundreds of views per call): make them once.
        views = bufs.get("views")
        if views is None:
            state = bufs["state"]
            flat = state.view(-1, state.shape[-1])
            views = [
                (
                    flat[h * rows : h * rows + rows + r],  # [r_h, 1, T_h, r_{h+1}]
                    state[h, r + 1 :],
                    state[h + 1, r + 1 :],
                    state[h, :r].view(r, batch, n),
                    state[h + 1, :r].view(r, batch, n),
                    bufs["cost"][h],
                )
                for h in range(horizon)
            ]
            bufs["views"] = views
        return views

    def _fused(self, tissue, robot, target, disp, bounds, max_step_px) -> torch.Tensor:
        r, horizon, batch, n = disp.shape
        s = tissue.shape[-2] * 2
        m = batch * n
        first, rest, act_ = self._fused_weights(r)
        rows = r + 1 + s
        hidden = ([first.shape[0]] + [w.shape[0] for w in rest[:-1]]) if rest else []
        shapes = {"state": (horizon + 1, rows, m), "cost": (horizon, batch, n), "sq": (s, m)}
        for i, h in enumerate(hidden):
            shapes[f"hidden{i}"] = (h + 1, m)
        key = (horizon, batch, n, r, s, tuple(hidden), disp.device)
        bufs = self._buffer(key, shapes, disp.device)
        views = self._views(bufs, horizon, rows, r, batch, n)
        state, cost, sq = bufs["state"], bufs["cost"], bufs["sq"]
        hid = [bufs[f"hidden{i}"] for i in range(len(hidden))]
        pre = [buf[:-1] for buf in hid]
        for buf in hid:
            buf[-1].fill_(1.0)
        state[:, r].fill_(1.0)
        state[0, :r].view(r, batch, n).copy_(robot.reshape(batch, r).T[:, :, None])
        state[0, r + 1 :].view(s, batch, n).copy_(tissue.reshape(batch, s).T[:, :, None])
        first_clamped = horizon
        if bounds is not None:
            lo = bounds[0].reshape(batch, r).T[:, :, None]
            hi = bounds[1].reshape(batch, r).T[:, :, None]
            # Wrists cannot reach a wall before step ``margin / max_step``: skip the clamp there.
            margin = float(torch.minimum(robot - bounds[0], bounds[1] - robot).min())
            if max_step_px is None:
                max_step_px = float(disp.abs().max())
            first_clamped = 0 if max_step_px <= 0 else max(0, int(margin // max_step_px))
        for h, (_, _, _, now, nxt, _) in enumerate(views):
            torch.add(now, disp[:, h], out=nxt)
            if h + 1 > first_clamped:
                torch.maximum(nxt, lo, out=nxt)
                torch.minimum(nxt, hi, out=nxt)
        target_rows = target.reshape(batch, s).T[:, :, None]
        target_b = target.reshape(batch, 1, *target.shape[-2:])
        sq3 = sq.view(s, batch, n)
        fast_cost = self.cost_fn is total_error
        for window, t_now, t_next, _, _, cost_h in views:
            if rest:
                torch.mm(first, window, out=pre[0])
                act_(pre[0])
                for i, w in enumerate(rest[:-1]):
                    torch.mm(w, hid[i], out=pre[i + 1])
                    act_(pre[i + 1])
                torch.addmm(t_now, rest[-1], hid[-1], out=t_next)
            else:
                torch.addmm(t_now, first, window, out=t_next)
            if fast_cost:
                # The same sum of squares as total_error, into pre-allocated memory: calling
                # it on a strided view costs ~4x more (temporaries of [B, N, P, 2]).
                torch.sub(t_next.view(s, batch, n), target_rows, out=sq3)
                sq.square_()
                torch.sum(sq3, 0, out=cost_h)
            else:
                # [S, B*N] -> [B, N, P, 2] view, so any cost function applies unchanged.
                pts = t_next.view(s // 2, 2, batch, n).permute(2, 3, 0, 1)
                cost_h.copy_(self.cost_fn(pts, target_b))
        return cost

    # -- generic path ----------------------------------------------------------------------
    def _generic(self, tissue, robot, target, disp, bounds) -> torch.Tensor:
        r, horizon, batch, n = disp.shape
        a, p = r // 2, tissue.shape[-2]
        tis = tissue[:, None].expand(batch, n, p, 2).reshape(batch * n, p, 2)
        rob = robot[:, None].expand(batch, n, a, 2).reshape(batch * n, a, 2)
        if bounds is not None:
            lo = bounds[0][:, None].expand(batch, n, a, 2).reshape(batch * n, a, 2)
            hi = bounds[1][:, None].expand(batch, n, a, 2).reshape(batch * n, a, 2)
        costs = []
        for h in range(horizon):
            d = disp[:, h].permute(1, 2, 0).reshape(batch * n, a, 2)
            new_rob = rob + d
            if bounds is not None:
                new_rob = torch.maximum(torch.minimum(new_rob, hi), lo)
            tis = tis + self.model.velocity(tis, rob, new_rob - rob)
            rob = new_rob
            costs.append(self.cost_fn(tis.view(batch, n, p, 2), target[:, None]))
        return torch.stack(costs)

    def prefix_costs(
        self,
        tissue_px: torch.Tensor,
        robot_px: torch.Tensor,
        target_px: torch.Tensor,
        displacement: torch.Tensor,
        *,
        max_step_px: float | None = None,
    ) -> torch.Tensor:
        """Predicted cost after each prefix of each candidate.

        Args:
            tissue_px: current tissue positions, pixels, ``[B, P, 2]``.
            robot_px: current wrist positions, pixels, ``[B, A, 2]``.
            target_px: desired tissue positions, pixels, ``[B, P, 2]``.
            displacement: commanded wrist displacements, pixels, ``[2A, H, B, N]``.
            max_step_px: an upper bound on ``|displacement|`` if the caller knows one (saves a
                pass over the candidates when deciding where clamping can matter).

        Returns:
            ``cost[h, b, n]`` after applying steps ``0..h`` of candidate ``n`` in env ``b``,
            ``[H, B, N]``. (The fast path returns a buffer that the next call overwrites.)
        """
        batch, a = robot_px.shape[0], robot_px.shape[-2]
        if displacement.shape[0] != 2 * a or displacement.shape[2] != batch:
            raise ValueError(
                f"displacement must be [2A, H, B, N] = [{2 * a}, H, {batch}, N], "
                f"got {tuple(displacement.shape)}"
            )
        bounds = workspace_bounds(self.workspace_px, batch, a, displacement.device)
        with torch.inference_mode():
            if hasattr(self.model, "fused_layers"):
                return self._fused(
                    tissue_px, robot_px, target_px, displacement, bounds, max_step_px
                )
            return self._generic(tissue_px, robot_px, target_px, displacement, bounds)


def best_prefix(costs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The best (candidate, prefix length) pair per env from prefix costs ``[H, B, N]``.

    Ties go to the shortest prefix (then the lowest candidate index): stopping early is
    preferred when it predicts no worse.

    Returns:
        ``(h_index [B], candidate [B], cost [B])``; the prefix length is ``h_index + 1``.
    """
    per_h, cand = costs.min(dim=2)  # [H, B]
    h_index = per_h.argmin(dim=0)  # first minimum = shortest prefix
    envs = torch.arange(costs.shape[1], device=costs.device)
    return h_index, cand[h_index, envs], per_h[h_index, envs]
