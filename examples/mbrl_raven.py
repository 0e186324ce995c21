"""Learning-based MPC for tissue manipulation: the paper's method, end to end.

By default this runs on the simulated tissue (no robot, no set-up): it records three scripted
demonstrations, learns the tissue dynamics from them (learning from demonstration, the
paper's Algorithm 2) and moves the four tissue points onto a reachable target with the
paper's robot MPC settings (random shooting, H = 12, 10,000 candidates, variable step),
updating the model online until the total error is below 50 px². ``--mode rl`` explores
with epsilon-greedy first (Algorithm 1), with checkpoints and ``--resume``.

Writes into ``--out``: ``logs/`` (per-action CSV through torchrl's CSVLogger, one table per
phase), ``error.png`` (error against action number; ``explore_error.png`` in rl mode),
``run.mp4`` (annotated video) and ``summary.json`` (``final_error_px2``, ``actions``,
``success``, ``wall_s``, ...).

    python examples/mbrl_raven.py                      # LfD on the simulated tissue
    python examples/mbrl_raven.py --mode rl --out runs/rl
    python examples/mbrl_raven.py --mode rl --out runs/rl --resume   # after a kill
    python examples/mbrl_raven.py --backend ros --dry-run   # a Raven over ROS 1: check only
    python examples/mbrl_raven.py --backend ros --ros-master-uri http://raven:11311
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import torch

os.environ.setdefault("MUJOCO_GL", "egl")


def make_env(args: argparse.Namespace):
    """The backend: a TorchRL env with the ``TissueEnv`` contract (batch ``()``)."""
    if args.backend == "sim":
        from tissuerl.envs import TissueEnv

        return TissueEnv(seed=args.seed)
    if args.backend == "ros":  # a Raven II/IV, or the fake node, over ROS 1
        from tissuerl.hardware.backend import make_ros_env

        return make_ros_env(args)
    raise SystemExit(f"unknown backend {args.backend!r}; this build offers: sim, ros")


def make_explore_env(args: argparse.Namespace, env):
    """Env for exploration: ``--explore-envs`` simulated tissues side by side, or ``env``."""
    if args.backend == "sim" and args.explore_envs > 1:
        from tissuerl.envs import TissueEnv

        return TissueEnv(env.config, batch_size=[args.explore_envs], seed=args.seed)
    return env


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--backend",
        choices=("sim", "ros"),
        default="sim",
        help="sim (the simulated tissue) or ros (a Raven II/IV, or the fake node, over ROS 1)",
    )
    p.add_argument("--mode", choices=("lfd", "rl"), default="lfd")
    p.add_argument("--planner", choices=("random", "cem", "jacobian"), default="random")
    p.add_argument("--demos", type=Path, help="demonstration video(s) or folder (lfd)")
    p.add_argument("--num-demos", type=int, default=3, help="scripted demos made without --demos")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--target-seed", type=int, default=1000, help="seed of the sampled target")
    p.add_argument("--target", help="explicit target 'u,v;u,v;...' in pixels (one per point)")
    p.add_argument("--out", type=Path, default=Path("runs/mbrl_raven"))
    p.add_argument("--candidates", type=int, default=10_000, help="MPC candidates N")
    p.add_argument("--horizon", type=int, default=12, help="MPC horizon H")
    p.add_argument("--step", default="variable", help="'variable', 'robot' (8/4 px) or pixels")
    p.add_argument("--budget", type=int, default=5000, help="exploration actions (rl)")
    p.add_argument("--explore-envs", type=int, default=1, help="tissues explored side by side")
    p.add_argument("--pretrain-steps", type=int, default=None, help="LfD pretraining steps")
    p.add_argument("--max-actions", type=int, default=150, help="most MPC actions on the task")
    p.add_argument("--checkpoint-every", type=int, default=500, help="actions (rl)")
    p.add_argument("--resume", action="store_true", help="continue from --out/checkpoint.pt")
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    from tissuerl.hardware.backend import add_ros_arguments

    add_ros_arguments(p)
    return p


def parse_target(text: str, num_points: int) -> torch.Tensor:
    pts = [[float(x) for x in pair.split(",")] for pair in text.split(";") if pair.strip()]
    target = torch.tensor(pts, dtype=torch.float32)
    if target.shape != (num_points, 2):
        shape = tuple(target.shape)
        raise SystemExit(f"--target needs {num_points} 'u,v' pairs, got shape {shape}")
    return target


def sample_target(env, seed: int) -> torch.Tensor:
    """A reachable target from the env's own sampling at ``seed``."""
    if hasattr(env, "sample_target"):  # the robot: the tissue seen at a random wrist placement
        return env.sample_target(seed)
    env.set_seed(seed)
    return env.reset()["target_px"].clone()


def load_demos(args, env, learner) -> int:
    """Fills the demonstration buffer (recording scripted demos first without --demos)."""
    from tissuerl import demos
    from tissuerl.training.builders import demo_files

    period = env.config.control_period
    if args.demos is not None:
        paths = demo_files(args.demos)
    elif args.backend == "ros":  # recorded on the robot, through its camera topic
        from tissuerl.hardware.robot_demos import record_ros_demos

        paths = record_ros_demos(
            env, args.out / "demos", num_demos=args.num_demos, steps=args.demo_steps,
            seed=args.seed,
        )  # fmt: skip
    else:
        paths = demos.record_scripted_demos(
            args.out / "demos", num_demos=args.num_demos, seed=args.seed
        )
    summary = demos.load_demonstrations(paths, buffer=learner.buffers.demos, control_period=period)
    print(f"demonstrations: {summary}", file=sys.stderr)
    return len(learner.buffers.demos)


def make_renderer(env, model):
    from tissuerl.vision import draw_overlay

    def render(obs, planner):
        frame = obs["pixels"].numpy() if "pixels" in obs else env.render()
        action = obs.get("action", None) if planner is not None else None
        motion = None
        if action is not None and model is not None:
            with torch.no_grad():
                motion = model.velocity(obs["tissue_px"], obs["robot_px"], action)
        err = float(obs["error_px2"].reshape(-1)[0])
        return draw_overlay(
            frame,
            tissue_px=obs["tissue_px"],
            robot_px=obs["robot_px"],
            target_px=obs["target_px"],
            robot_motion=action,
            tissue_motion=motion,
            text=f"error {err:.0f} px^2",
        )

    return render


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    if args.dry_run:
        if args.backend != "ros":
            raise SystemExit("--dry-run checks a robot: use it with --backend ros")
        from tissuerl.hardware.backend import run_dry

        raise SystemExit(run_dry(args))
    if args.threads:
        torch.set_num_threads(args.threads)
    from tissuerl.training import (
        Checkpointer,
        EpsilonGreedy,
        Learner,
        LfDConfig,
        MBRLConfig,
        RunLog,
        control,
        load_mbrl_state,
        plot_error_curves,
        run_mbrl,
    )
    from tissuerl.training.builders import make_learner_parts, make_planner, parse_step

    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    env = make_env(args)
    target = (
        parse_target(args.target, env.num_points)
        if args.target
        else sample_target(env, args.target_seed)
    )
    model, buffers = make_learner_parts(env.num_points, env.num_arms, seed=args.seed)
    mb, lfd = MBRLConfig(exploration_actions=args.budget, seed=args.seed), LfDConfig()
    learner = Learner(
        model, buffers, lr=mb.lr, batch_size=mb.batch_size, warmup=mb.warmup,
        refit_every=mb.refit_every if args.mode == "rl" else 0, normalize=mb.normalize,
    )  # fmt: skip
    uses_model = args.planner != "jacobian"
    planner_kw = dict(
        workspace_px=env.workspace_px,
        num_candidates=args.candidates,
        horizon=args.horizon,
        max_step_px=env.config.max_step_px,
        seed=args.seed,
    )
    summary: dict = {"mode": args.mode, "planner": args.planner, "backend": args.backend}
    logs = args.out / "logs"
    if uses_model and args.mode == "lfd":
        summary["demo_transitions"] = load_demos(args, env, learner)
        steps = lfd.pretrain_steps if args.pretrain_steps is None else args.pretrain_steps
        learner.pretrain(steps, progress=not args.no_progress)
        summary["pretrain_steps"] = steps
    elif uses_model:
        xenv = make_explore_env(args, env)
        explorer = EpsilonGreedy(
            env.num_arms, budget=mb.exploration_actions, step_px=mb.explore_step_px, seed=args.seed
        )
        xplanner = make_planner(args.planner, model, step_px=mb.explore_step_px, **planner_kw)
        ckpt = Checkpointer(args.out / "checkpoint.pt", every=args.checkpoint_every)
        resume_at = None
        if args.resume:
            resume_at, state = ckpt.load()
            load_mbrl_state(state, learner, explorer, xplanner)
            print(f"resumed at action {resume_at}", file=sys.stderr)
        log = RunLog(logs, "explore", total=mb.exploration_actions,
                     progress=not args.no_progress, resume_at=resume_at)  # fmt: skip
        run_mbrl(xenv, learner, explorer, xplanner, mb, checkpointer=ckpt, log=log)
        ckpt.save(_final_state(learner, explorer, xplanner), learner.actions)
        log.write_table()
        log.close()
        plot_error_curves(
            {"exploration (epsilon-greedy)": [math.nan, *log.column("error_px2")]},
            args.out / "explore_error.png",
            title="Error during exploration",
        )
        summary["exploration_actions"] = learner.actions
    planner = make_planner(args.planner, model, step_px=parse_step(args.step), **planner_kw)
    log = RunLog(logs, "control", total=args.max_actions, progress=not args.no_progress)
    render = None if args.no_video else make_renderer(env, model if uses_model else None)
    result = control(
        env,
        planner,
        max_actions=args.max_actions,
        threshold_px2=env.config.success_px2,
        target_px=target,
        learner=learner if uses_model else None,
        log=log,
        render=render,
    )
    log.write_table()
    log.close()
    errors = result.errors.reshape(-1).tolist()
    plot_error_curves(
        {f"{args.mode} / {args.planner}": errors},
        args.out / "error.png",
        title=f"{args.mode.upper()} on the {args.backend} backend",
    )
    if result.frames:
        from tissuerl.vision import write_video

        write_video(args.out / "run.mp4", result.frames, fps=1.0 / env.config.control_period)
    success_action = int(result.success_action.reshape(-1)[0])
    summary.update(
        final_error_px2=float(errors[-1]),
        initial_error_px2=float(errors[0]),
        actions=len(errors) - 1,
        success=success_action >= 0,
        success_action=success_action,
        target_px=target.tolist(),
        seed=args.seed,
        candidates=args.candidates,
        horizon=args.horizon,
        step=args.step,
        wall_s=time.perf_counter() - t0,
    )
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))
    env.close()
    return summary


def _final_state(learner, explorer, planner) -> dict:
    from tissuerl.training import mbrl_state

    return mbrl_state(learner, explorer, planner)


if __name__ == "__main__":
    main()
