"""Wall time per TissueEnv step, with and without pixels, and batched stepping on 2 threads.

Run: ``python benchmarks/bench_env.py`` (prints a table; takes about a minute). Real-time
factor = control period / wall time per step. Batch speed-up compares, in the same run, the
per-env time of a batch of 8 tissues stepped on 2 native threads with stepping them one by one.
``--task NAME ...`` adds one state-only row per registered task (``all``: every task), the
speed each task's card reports; the paper's row is the baseline beside them.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

import tissuerl  # noqa: E402
from tissuerl.envs import TissueEnv  # noqa: E402


def time_steps(env, steps: int, seed: int = 0) -> list[float]:
    """Per-step wall times (seconds) of ``env.step`` under random actions."""
    g = torch.Generator().manual_seed(seed)
    td = env.reset()
    bound = env.task_spec.max_step_px
    times = []
    for _ in range(steps):
        td["action"] = (torch.rand(env.action_spec.shape, generator=g) * 2 - 1) * bound
        t = time.perf_counter()
        td = env.step(td)["next"]
        times.append(time.perf_counter() - t)
    return times


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--steps", type=int, default=60, help="steps timed per env (batches: half, at least 1)"
    )
    parser.add_argument(
        "--task", nargs="*", default=[], help="also time these registered tasks ('all': every one)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    period = TissueEnv().config.control_period

    rows = []
    for label, kwargs in (("state", {}), ("pixels", {"from_pixels": True})):
        env = TissueEnv(seed=0, **kwargs)
        med = statistics.median(time_steps(env, args.steps))
        rows.append((label, med, period / med))
        env.close()
    tasks = tissuerl.list_tasks() if "all" in args.task else args.task
    for name in tasks:
        env = tissuerl.make(name, seed=0, obs_source="state")
        med = statistics.median(time_steps(env, args.steps))
        rows.append((f"task {name}", med, env.task_spec.control_period / med))
        env.close()
    print(f"{'observation':<20} {'ms/step':>9} {'x real time':>12}")
    for label, med, rt in rows:
        print(f"{label:<20} {med * 1e3:9.1f} {rt:12.1f}")

    serial = TissueEnv(seed=0, batch_size=[8], num_threads=1)
    batched = TissueEnv(seed=0, batch_size=[8], num_threads=2)
    half = max(args.steps // 2, 1)
    t_serial = statistics.median(time_steps(serial, half)) / 8
    t_batched = statistics.median(time_steps(batched, half)) / 8
    print(f"batch of 8, one by one : {t_serial * 1e3:6.1f} ms per env-step")
    print(f"batch of 8, 2 threads  : {t_batched * 1e3:6.1f} ms per env-step")
    print(f"batched speed-up       : {t_serial / t_batched:6.2f}x")


if __name__ == "__main__":
    main()
