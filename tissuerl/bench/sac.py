"""The bench mode ``"sac"``: the model-free baseline, trained in a cell, evaluated at snapshots.

``Method(mode="sac", budget=20_000, snapshots=(0.1, 0.5, 1.0))`` trains
:func:`tissuerl.training.train_sac` (``SACConfig(seed=cell.seed)``, the method's
``explore_envs`` tissues side by side) for ``budget`` actions and evaluates its deterministic
policy, as it was after each fraction of the budget, on the cell's held-out episodes, as the
``"rl"`` mode evaluates its model. The policy does not learn during the evaluations. Imported
by ``tissuerl.bench``, which registers the mode.
"""

from __future__ import annotations

from pathlib import Path

from tissuerl.bench.cells import Controller, one_thread, register_mode
from tissuerl.bench.study import Cell

__all__ = ["sac_mode"]


def sac_mode(cell: Cell, work: Path) -> tuple[dict[str, Controller], dict]:
    """Train SAC for the method's budget; a controller per snapshot of its policy."""
    import tissuerl
    from tissuerl.training import SACConfig, train_sac

    m = cell.method
    fractions = sorted({frac for _, frac, _ in m.evaluations()})
    marks = sorted({max(1, round(f * m.budget)) for f in fractions})
    kept: dict[int, tuple[int, object]] = {}  # mark -> (actions taken, policy)

    def keep(taken: int, policy) -> None:  # called once per mark, in order
        kept[marks[len(kept)]] = (taken, policy)

    env = tissuerl.make(
        cell.task, batch_size=[m.explore_envs], seed=cell.seed, **one_thread(cell.task)
    )
    run = train_sac(env, SACConfig(seed=cell.seed), actions=m.budget, snapshots=marks,
                    on_snapshot=keep)  # fmt: skip
    env.close()
    at = {frac: kept[max(1, round(frac * m.budget))] for frac in fractions}

    def controller(policy):
        return lambda env, i: (policy, None)

    controllers = {suffix: controller(at[frac][1]) for suffix, frac, _ in m.evaluations()}
    info = {
        "actions": run.actions, "updates": run.updates, "episodes": run.episodes,
        "train_successes": run.successes,
        "snapshot_actions": {f"{frac:g}": at[frac][0] for frac in fractions},
    }  # fmt: skip
    return controllers, info


register_mode("sac", sac_mode)
