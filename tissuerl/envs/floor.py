"""The best error two arms can reach for a target: wrist placements optimised in the simulator.

Targets drawn per point (as the paper's predetermined ones) are not always reachable: "it is
not always feasible to place the four tissue points at exactly their desired positions using
only two robot arms". A controller is then judged against the floor, the smallest total error
of any wrist placement in the workspace, found here by optimising the placement directly on
the simulator's settled response (Levenberg-Marquardt on finite differences, box-constrained
by clipping). Each settle starts from rest, like the target's own draw
(:meth:`~tissuerl.envs.TissueTask.settled_tissue`); an iteration's probes run in parallel on
MuJoCo's native threads (``mujoco.rollout``), then its trial steps (one per damping) do.

We wrote the optimiser rather than take scipy's ``least_squares``: each of its residual calls
would be one settle, serial, while here each iteration's settles are two batched rollouts. The
floor is the best error found, an upper bound on the true minimum (a placement could exist that
it missed); ``FloorResult.evaluations`` says how hard it looked.
"""

from __future__ import annotations

import dataclasses

import mujoco
import mujoco.rollout
import numpy as np

from tissuerl.envs.sim import TissueSimulationError, _took_bad_step
from tissuerl.envs.task import TissueTask

__all__ = ["FloorResult", "settle_many", "target_floor"]

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_MOCAP = mujoco.mjtState.mjSTATE_MOCAP_POS


@dataclasses.dataclass(frozen=True)
class FloorResult:
    """The best wrist placement found for a target.

    Attributes:
        floor_px2: the smallest total error found, px².
        wrist_px: the wrist placement that reaches it, pixels, ``[A, 2]``.
        tissue_px: where the tissue points settle there, pixels, ``[P, 2]``.
        evaluations: settles the search ran.
    """

    floor_px2: float
    wrist_px: np.ndarray
    tissue_px: np.ndarray
    evaluations: int


def settle_many(
    task: TissueTask,
    wrist_px: np.ndarray,
    pool: mujoco.rollout.Rollout | None = None,
    datas: list[mujoco.MjData] | None = None,
) -> np.ndarray:
    """Where the tissue points settle for each of ``K`` wrist placements, from rest.

    The same motion as :meth:`TissueTask.settled_tissue` (one period to the placement, then
    ``target_settle_periods`` holding it), run for all placements in one batched rollout.

    Args:
        task: the task whose tissue (model, current parameters) is settled; its episode
            state is not touched.
        wrist_px: placements ``[K, A, 2]``, pixels (clipped into the workspace).
        pool: a rollout thread pool (default: one :meth:`TissueTask.settled_tissue` after
            the other).
        datas: one scratch ``MjData`` of the task's model per pool thread (default: two).

    Returns:
        Tissue-point pixels ``[K, P, 2]``.
    """
    wrist_px = np.asarray(wrist_px, dtype=np.float64)
    if pool is None:
        return np.stack([task.settled_tissue(w) for w in wrist_px])
    sim = task.sim
    if datas is None:
        datas = [mujoco.MjData(sim.model) for _ in range(2)]
    saved = sim.get_state()
    try:
        sim.reset()
        nsub = task.nsub
        periods = 1 + task.config.target_settle_periods
        initial = np.empty(mujoco.mj_stateSize(sim.model, _FULL))
        mujoco.mj_getState(sim.model, sim.data, initial, _FULL)
        controls = []
        for w in wrist_px:
            mocap = sim.wrist_mocap_for_px(task.clip_to_workspace(w)[0])
            move = sim.gripper_path(mocap, nsub)
            controls.append(np.concatenate([move, np.repeat(move[-1:], nsub * (periods - 1), 0)]))
        k = len(wrist_px)
        state, _ = pool.rollout(
            [sim.model] * k, datas, np.repeat(initial[None], k, 0), np.stack(controls),
            control_spec=_MOCAP.value,
        )  # fmt: skip
        if any([_took_bad_step(d) for d in datas]):
            raise TissueSimulationError(
                "the physics diverged while settling wrist placements; lower "
                "SceneConfig.timestep or the spring stiffnesses"
            )
        out = []
        for final, control in zip(state[:, -1], controls, strict=True):
            mujoco.mj_setState(sim.model, sim.data, final, _FULL)
            sim.data.mocap_pos[:] = control[-1].reshape(-1, 3)
            mujoco.mj_kinematics(sim.model, sim.data)
            out.append(sim.tissue_px())
        return np.stack(out)
    finally:
        sim.set_state(saved)


def _errors(tissue: np.ndarray, target: np.ndarray) -> np.ndarray:
    return ((tissue - target) ** 2).sum((-2, -1))


def target_floor(
    task: TissueTask,
    target_px: np.ndarray,
    starts: np.ndarray | None = None,
    *,
    iterations: int = 8,
    probe_px: float = 2.0,
    dampings: tuple[float, ...] = (0.1, 1.0, 10.0),
    nthread: int = 2,
) -> FloorResult:
    """The best total error the wrists can reach for ``target_px``, by optimising placements.

    Args:
        task: the task (its current tissue parameters are used, its state is kept).
        target_px: the target ``[P, 2]``, pixels.
        starts: initial placements ``[S, A, 2]`` to start from (default: the workspace
            centres); the best one seeds the search.
        iterations: Levenberg-Marquardt iterations.
        probe_px: finite-difference step of the wrist placement, pixels.
        dampings: the damping values tried in each iteration (each a trial step), in units
            of the Jacobian's mean squared column norm.
        nthread: rollout threads.

    Returns:
        The floor, its placement and settled tissue, and the number of settles.

    Examples:
        >>> from tissuerl.envs import TissueConfig, TissueTask
        >>> task = TissueTask(TissueConfig())  # doctest: +SKIP
        >>> target_floor(task, task.rest_tissue_px).floor_px2 < 1.0  # doctest: +SKIP
        True
    """
    target = np.asarray(target_px, dtype=np.float64)
    ws = task.workspace_px
    lo, hi = ws[:, 0], ws[:, 1]
    if starts is None:
        starts = (0.5 * (lo + hi))[None]
    starts = np.clip(np.asarray(starts, dtype=np.float64), lo, hi)
    datas = [mujoco.MjData(task.sim.model) for _ in range(nthread)]
    with mujoco.rollout.Rollout(nthread=nthread) as pool:
        tissue = settle_many(task, starts, pool, datas)
        evaluations = len(starts)
        errors = _errors(tissue, target)
        best = int(np.argmin(errors))
        w, s, e = starts[best], tissue[best], float(errors[best])
        shape = w.shape
        for _ in range(iterations):
            x = w.reshape(-1)
            # Probe inwards from a wall, so every probe is a real move.
            steps = np.where(x + probe_px <= hi.reshape(-1), probe_px, -probe_px)
            probes = x[None] + np.diag(steps)
            r = (target - s).reshape(-1)
            probe_tissue = settle_many(task, probes.reshape(-1, *shape), pool, datas)
            evaluations += len(probes)
            jac = ((probe_tissue - s).reshape(len(x), -1) / steps[:, None]).T  # [2P, 2A]
            gram = jac.T @ jac
            scale = float(np.trace(gram)) / len(x) + 1e-12
            trials = [
                np.clip(
                    x + np.linalg.solve(gram + d * scale * np.eye(len(x)), jac.T @ r),
                    lo.reshape(-1),
                    hi.reshape(-1),
                )
                for d in dampings
            ]
            trial_tissue = settle_many(task, np.stack(trials).reshape(-1, *shape), pool, datas)
            evaluations += len(trials)
            trial_errors = _errors(trial_tissue, target)
            k = int(np.argmin(trial_errors))
            if trial_errors[k] >= e - 1e-6:
                break  # no trial improves: a (local) floor
            w, s, e = trials[k].reshape(shape), trial_tissue[k], float(trial_errors[k])
    return FloorResult(e, w, s, evaluations)
