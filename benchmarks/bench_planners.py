"""Planner speed: tissuerl's RandomShooting against torchrl's CEMPlanner on the same network.

Times one planning call (one control period) at the paper's robot settings (10,000 candidates,
H = 12) and simulation settings (5,000, H = 5) over the default ``TissueDynamics``; beside it,
torchrl's ``CEMPlanner`` with ``optim_steps=1`` (one round of sampling and scoring, i.e.
random shooting) and the same candidates, horizon and network over a ``ModelBasedEnvBase``.
Then the uncertainty-aware planner at the robot settings: a ``TissueDynamicsEnsemble`` of
K = 5 by its mean (one fused network) and by trajectory sampling over its members, without
and with the risk term, each beside the single model's figure of the same run; and the
occlusion-aware planner (``state_cost=OcclusionCost(...)``, the ``occlusion`` task's view)
beside the plain one at both settings.
Prints the medians, their ratio and the peak resident memory added by our planner.

Run:  python benchmarks/bench_planners.py            (2 threads, as on the target machine)
      python benchmarks/bench_planners.py --threads 1 --repeats 50
Goals (2-core machine): RandomShooting median <= 5 ms at 10,000 x 12, >= 4x faster than the
torchrl path, < 200 MB added; trajectory sampling over K = 5 members <= 15 ms at 10,000 x 12.
Timings on a shared machine vary: the load average is printed, and "cpu" is the process CPU
time per call (all threads). On a busy machine OpenMP threads
spin against other processes; ``OMP_WAIT_POLICY=PASSIVE python benchmarks/...`` helps there.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs.model_based import ModelBasedEnvBase
from torchrl.modules.planners import CEMPlanner

from tissuerl.costs import total_error
from tissuerl.models import TissueDynamics, TissueDynamicsEnsemble
from tissuerl.planners import InstrumentView, OcclusionCost, RandomShooting

P, A = 4, 2
TISSUE = torch.tensor([[300.0, 250.0], [340.0, 250.0], [300.0, 290.0], [340.0, 290.0]])
ROBOT = torch.tensor([[260.0, 300.0], [380.0, 300.0]])
WORKSPACE = torch.stack([torch.stack([ROBOT[a] - 45, ROBOT[a] + 45]) for a in range(A)])


class TissueModelEnv(ModelBasedEnvBase):
    """The tissue model as a torchrl model-based env: what ``CEMPlanner`` plans over."""

    def __init__(self, model: TissueDynamics, max_step_px: float = 10.0) -> None:
        world = TensorDictSequential(
            model,  # reads tissue_px, robot_px, action; writes tissue_px (out_key at the root)
            TensorDictModule(
                lambda r, a: r + a.reshape(r.shape),
                in_keys=["robot_px", "action"],
                out_keys=["robot_px"],
            ),
            TensorDictModule(
                lambda t, g: -total_error(t, g).unsqueeze(-1),
                in_keys=["tissue_px", "target_px"],
                out_keys=["reward"],
            ),
        )
        super().__init__(world)
        obs = Composite(
            tissue_px=Unbounded((P, 2)), robot_px=Unbounded((A, 2)), target_px=Unbounded((P, 2))
        )
        self.observation_spec = obs
        self.state_spec = obs.clone()
        # Flat [2A]: CEMPlanner indexes its plan as actions[..., t, :], i.e. it assumes a 1-D
        # action; TissueDynamics flattens the input anyway.
        self.action_spec = Bounded(-max_step_px, max_step_px, (2 * A,))
        self.reward_spec = Unbounded((1,))

    def _reset(self, tensordict=None, **kwargs):
        out = TensorDict(
            tissue_px=TISSUE.clone(), robot_px=ROBOT.clone(), target_px=TISSUE + 8.0, batch_size=[]
        )
        return out if tensordict is None else tensordict.update(out)


def timed(fn, repeats: int, warmup: int = 3) -> tuple[list[float], list[float]]:
    """Wall-clock and process CPU seconds of each call."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--torchrl-repeats", type=int, default=5)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--members", type=int, default=5, help="ensemble size K")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    dev = torch.device(args.device)
    model = TissueDynamics(P, A, seed=0, device=dev)
    obs = (TISSUE[None].to(dev), ROBOT[None].to(dev), (TISSUE + 8.0)[None].to(dev))
    sync = torch.cuda.synchronize if dev.type == "cuda" else (lambda: None)
    print(
        f"torch {torch.__version__}, threads {torch.get_num_threads()}, device {dev}, "
        f"load average {os.getloadavg()[0]:.2f}"
    )

    results = {}
    base_rss = peak_rss_mb()

    def time_planner(world, n, h, **kw):
        """The planner over ``world`` and its wall and CPU seconds per call."""
        planner = RandomShooting(
            world, num_candidates=n, horizon=h, step_px=5.0, workspace_px=WORKSPACE, seed=0,
            device=dev, **kw,
        )  # fmt: skip

        def call():
            planner.plan(*obs)
            sync()

        return planner, *timed(call, args.repeats)

    for n, h in [(10_000, 12), (5_000, 5)]:
        planner, t, cpu = time_planner(model, n, h)
        results[(n, h)] = t
        print(
            f"RandomShooting N={n:>6} H={h:>2}: median {statistics.median(t) * 1e3:7.2f} ms  "
            f"min {min(t) * 1e3:6.2f} ms  cpu median {statistics.median(cpu) * 1e3:6.2f} ms  "
            f"(h* = {int(planner.last_horizon)})"
        )
    added = peak_rss_mb() - base_rss
    print(f"peak resident memory added by RandomShooting: {added:.1f} MB")

    single = statistics.median(results[(10_000, 12)])
    ensemble = TissueDynamicsEnsemble(args.members, P, A, seed=0, device=dev)
    for label, kw in [
        ("mean", {}),
        ("members", {"propagation": "members"}),
        ("members, risk 1", {"propagation": "members", "risk": 1.0}),
    ]:
        _, t, _ = time_planner(ensemble, 10_000, 12, **kw)
        print(
            f"ensemble K={args.members} ({label:>15}) N= 10000 H=12: median "
            f"{statistics.median(t) * 1e3:7.2f} ms  min {min(t) * 1e3:6.2f} ms  "
            f"= {statistics.median(t) / single:4.1f}x the single model"
        )

    # The occlusion task's instruments as its camera sees them (TissueEnv.instrument_view()),
    # written out so that the benchmark loads no MuJoCo scene.
    view = InstrumentView(
        vanishing_px=torch.tensor([[1812.32, 240.5], [-1169.32, 240.5]]),
        shaft_half_width_px=torch.tensor([14.06, 14.06]),
        wrist_radius_px=7.92,
        marker_radius_px=6.31,
    )
    for n, h in [(10_000, 12), (5_000, 5)]:
        _, t, _ = time_planner(model, n, h, state_cost=OcclusionCost(view))
        plain = statistics.median(results[(n, h)])
        print(
            f"with OcclusionCost N={n:>6} H={h:>2}: median {statistics.median(t) * 1e3:7.2f} ms  "
            f"min {min(t) * 1e3:6.2f} ms  = {statistics.median(t) / plain:4.1f}x without"
        )

    if dev.type == "cpu":
        env = TissueModelEnv(TissueDynamics(P, A, seed=0, out_key="tissue_px"))
        td = env.reset()
        for n, h in [(10_000, 12), (5_000, 5)]:
            cem = CEMPlanner(env, planning_horizon=h, optim_steps=1, num_candidates=n, top_k=10)
            t, _ = timed(lambda cem=cem: cem(td.clone()), args.torchrl_repeats, warmup=1)
            ours = statistics.median(results[(n, h)])
            print(
                f"torchrl CEMPlanner(optim_steps=1) N={n:>6} H={h:>2}: median "
                f"{statistics.median(t) * 1e3:7.2f} ms  -> RandomShooting is "
                f"{statistics.median(t) / ours:5.1f}x faster"
            )


if __name__ == "__main__":
    main()
