"""Learning-based MPC for tissue manipulation: the paper's method, end to end.

By default this runs on the simulated tissue of the ``paper`` task (no robot, no set-up): it
records three scripted demonstrations, learns the tissue dynamics from them (learning from
demonstration, the paper's Algorithm 2) and moves the four tissue points onto a reachable
target with the paper's robot MPC settings (random shooting, H = 12, 10,000 candidates,
variable step), updating the model online until the total error is below the task's
threshold (50 px²). As in the paper the loop closes through the camera: the markers are
tracked in the rendered frames (``--obs state`` plans on the exact projections instead).
``--mode rl`` explores with epsilon-greedy first (Algorithm 1), with checkpoints and
``--resume``; ``--mode sac`` is the model-free baseline: it trains SAC (TorchRL's) for
``--budget`` actions on the simulated task (state observations, ``--explore-envs`` tissues
side by side), then its policy acts on the target instead of a planner; ``--task`` and
``--planner`` take any registered name.

Writes into ``--out``: ``logs/`` (per-action CSV through torchrl's CSVLogger, one table per
phase), ``error.png`` (error against action number; ``explore_error.png`` in rl mode),
``run.mp4`` (annotated video) and ``summary.json`` (``final_error_px2``, ``actions``,
``success``, ``wall_s``, ...; ``tracking`` with vision in simulation: hidden marker-frames,
frames with a swapped label, the worst tracking error).

On the robot (``--backend ros``) a fault stops the run at once (``tissuerl.hardware.control``:
E-stop, robot state or camera stale, tracking lost, the pedal up for longer than
``--pause-timeout``; a shorter pedal-up pauses the run): it keeps what was recorded (logs,
the video so far, ``checkpoint.pt`` in rl mode, ``learner.pt`` with the model and buffers),
writes ``summary.json`` with ``"aborted": "<cause>"``, ``"aborted_phase"`` and
``"aborted_at_action"`` (robot actions carried out before it), prints one line naming the
cause and what to check, and exits with status 3 (``EXIT_ROBOT_FAULT``).

    python examples/mbrl_raven.py                      # LfD on the simulated tissue
    python examples/mbrl_raven.py --obs state --planner cem
    python examples/mbrl_raven.py --task camera --demo-map homography  # demos from another camera
    python examples/mbrl_raven.py --task occlusion --occlusion 0.03  # keep shafts off the markers
    python examples/mbrl_raven.py --mode rl --out runs/rl
    python examples/mbrl_raven.py --mode rl --out runs/rl --resume   # after a kill
    python examples/mbrl_raven.py --mode rl --task heterogeneous --fixed-model  # no adaptation
    python examples/mbrl_raven.py --mode sac --budget 5000 --out runs/sac  # model-free SAC
    python examples/mbrl_raven.py --backend ros --dry-run   # a Raven over ROS 1: check only
    python examples/mbrl_raven.py --backend ros --ros-master-uri http://raven:11311
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from ros_options import add_ros_arguments, ros_config  # noqa: E402 - the sibling module

import tissuerl  # noqa: E402
from tissuerl.hardware.control.faults import FaultLimits, RavenFault  # noqa: E402 - no ROS imported

#: Exit status of a run stopped by a robot fault; ``summary.json``'s ``"aborted"`` says which.
EXIT_ROBOT_FAULT = 3


def make_env(args: argparse.Namespace, **kwargs):
    """The backend: a TorchRL env with the task contract (``tissuerl.envs.TaskEnv``)."""
    if args.backend == "sim":
        return tissuerl.make(args.task, seed=args.seed, obs_source=args.obs, **kwargs)
    if args.backend == "ros":  # a Raven II/IV, or the fake node, over ROS 1
        from tissuerl.envs import task_entry
        from tissuerl.hardware.env import make_ros_env

        show_warnings()
        limits = FaultLimits(
            pause_timeout_s=args.pause_timeout,
            state_stale_s=args.state_stale,
            camera_stale_s=args.camera_stale,
        )
        config = task_entry(args.task).config  # a 3-D task's: calibration, boxes
        return make_ros_env(ros_config(args), config, fault_limits=limits)
    raise SystemExit(f"unknown backend {args.backend!r}; this build offers: sim, ros")


def show_warnings() -> None:
    """The library's warnings on stderr (a pedal pause, refused motion): rospy's logging
    configuration sends everything else to its log files."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    handler.setLevel(logging.WARNING)
    logging.getLogger("tissuerl").addHandler(handler)


def make_explore_env(args: argparse.Namespace, env):
    """Env for exploration: ``--explore-envs`` simulated tissues side by side, or ``env``."""
    if args.backend == "sim" and args.explore_envs > 1:
        return make_env(args, batch_size=[args.explore_envs])
    return env


def build_parser() -> argparse.ArgumentParser:
    """The options; their defaults come from the library's configurations and registries."""
    from tissuerl.bench.study import DEMO_MAPS
    from tissuerl.envs import OBS_SOURCES
    from tissuerl.planners import PlannerSettings, list_planners
    from tissuerl.training import LfDConfig, MBRLConfig

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--backend",
        choices=("sim", "ros"),
        default="sim",
        help="sim (the simulated tissue) or ros (a Raven II/IV, or the fake node, over ROS 1)",
    )
    p.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        metavar="MODULE",
        help="import a module first (one that registers its own tasks or planners)",
    )
    p.add_argument("--task", choices=tissuerl.list_tasks(), default="paper", help="named task")
    p.add_argument(
        "--obs",
        choices=OBS_SOURCES,
        default="vision",
        help="sim backend: markers tracked in the rendered camera frames (vision, the paper's "
        "loop) or the simulator's exact projections (state); the robot always uses vision",
    )
    p.add_argument(
        "--mode",
        choices=("lfd", "rl", "sac"),
        default="lfd",
        help="lfd (Algorithm 2), rl (Algorithm 1) or sac (model-free: a SAC policy acts)",
    )
    p.add_argument(
        "--planner",
        choices=list_planners(),
        help="MPC planner (not sac; default: the task's, random shooting or on the 3-D tasks "
        "gaussian-cem)",
    )
    p.add_argument("--demos", type=Path, help="demonstration video(s) or folder (lfd)")
    p.add_argument("--num-demos", type=int, default=3, help="scripted demos made without --demos")
    p.add_argument(
        "--demo-map",
        choices=DEMO_MAPS,
        default="none",
        help="demonstrations from another camera (lfd): use them as recorded, or mapped into "
        "this camera's images by the homography between the two cameras' views of the rest state",
    )
    p.add_argument("--seed", type=int, default=MBRLConfig.seed)
    p.add_argument("--target-seed", type=int, default=1000, help="seed of the sampled target")
    p.add_argument("--target", help="explicit target 'u,v;u,v;...' in pixels (one per point)")
    p.add_argument("--out", type=Path, default=Path("runs/mbrl_raven"))
    p.add_argument(
        "--candidates", type=int, default=PlannerSettings.num_candidates, help="MPC candidates N"
    )
    p.add_argument("--horizon", type=int, default=PlannerSettings.horizon, help="MPC horizon H")
    p.add_argument(
        "--step",
        default="variable",
        help="'variable' (the task's schedule: the paper's 5/2/1 px; a 3-D task's in mm), "
        "'robot' (8/4 px) or a fixed step in the task's unit",
    )
    p.add_argument(
        "--members",
        type=int,
        default=None,
        help="world-model ensemble size (default: 5 for the pets planners, else 1)",
    )
    p.add_argument(
        "--risk",
        type=float,
        default=PlannerSettings.risk,
        help="pets planners: weight of the members' disagreement (> 0 averse, < 0 seeking)",
    )
    p.add_argument(
        "--occlusion",
        type=float,
        default=0.0,
        metavar="W",
        help="weight of the occlusion cost while controlling (0: off): plans that predict a "
        "wrist or instrument shaft over a marker cost more (sim backend, e.g. --task occlusion)",
    )
    p.add_argument(
        "--explore-risk",
        type=float,
        default=None,
        metavar="R",
        help="rl with a pets planner: the risk while exploring (e.g. -1 seeks disagreement)",
    )
    p.add_argument(
        "--budget",
        type=int,
        default=MBRLConfig.exploration_actions,
        help="exploration actions (rl), training actions (sac)",
    )
    p.add_argument("--explore-envs", type=int, default=1, help="tissues explored side by side")
    p.add_argument(
        "--pretrain-steps", type=int, default=LfDConfig.pretrain_steps, help="LfD pretraining"
    )
    p.add_argument("--max-actions", type=int, default=150, help="most MPC actions on the task")
    p.add_argument(
        "--fixed-model",
        action="store_true",
        help="plan on the task with the model as learnt (rl: explored, lfd: pretrained), "
        "without the online update after every action",
    )
    p.add_argument("--checkpoint-every", type=int, default=500, help="actions (rl)")
    p.add_argument("--resume", action="store_true", help="continue from --out/checkpoint.pt")
    p.add_argument("--no-video", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    add_ros_arguments(p)
    p.add_argument(
        "--pause-timeout",
        type=float,
        default=FaultLimits.pause_timeout_s,
        metavar="S",
        help="ros: the run pauses while the pedal is up and stops after this many seconds",
    )
    p.add_argument(
        "--state-stale",
        type=float,
        default=FaultLimits.state_stale_s,
        metavar="S",
        help="ros: no /ravenstate for this many seconds stops the run (a dead robot node)",
    )
    p.add_argument(
        "--camera-stale",
        type=float,
        default=FaultLimits.camera_stale_s,
        metavar="S",
        help="ros: no camera frame for this many seconds stops the run (a stopped camera)",
    )
    return p


def parse_target(text: str, num_points: int, dim: int = 2) -> torch.Tensor:
    pts = [[float(x) for x in pair.split(",")] for pair in text.split(";") if pair.strip()]
    target = torch.tensor(pts, dtype=torch.float32)
    if target.shape != (num_points, dim):
        shape = tuple(target.shape)
        form = "'u,v' pairs" if dim == 2 else "'x,y,z' triples (mm)"
        raise SystemExit(f"--target needs {num_points} {form}, got shape {shape}")
    return target


def load_demos(args, env, learner, summary: dict) -> None:
    """Fills the demonstration buffer (recording scripted demos first without --demos)."""
    from tissuerl import demos
    from tissuerl.training.builders import demo_files

    period = env.task_spec.control_period
    if env.frame.dim == 3:  # stereo videos: both views in one file, the calibration named
        load_stereo_demos(args, learner, summary)
        return
    if args.demos is not None:
        paths = demo_files(args.demos)
    elif args.backend == "ros":  # recorded on the robot, through its camera topic
        from tissuerl.hardware.env import record_ros_demos

        paths = record_ros_demos(
            env, args.out / "demos", num_demos=args.num_demos, steps=args.demo_steps,
            seed=args.seed,
        )  # fmt: skip
    else:
        from tissuerl.envs import task_entry

        # the task's default demonstrations (e.g. "camera": recorded by the paper's camera)
        config = task_entry(args.task).demo_config()
        paths = demos.record_scripted_demos(
            args.out / "demos", num_demos=args.num_demos, seed=args.seed, config=config
        )
    homography = None
    if args.demo_map == "homography":  # the tissue at rest, as both cameras see it
        first = env.reset()
        homography = demos.demo_homography(paths[0], first["tissue_px"], first["robot_px"])
        summary["demo_homography"] = homography.round(9).tolist()
    loaded = demos.load_demonstrations(
        paths, buffer=learner.buffers.demos, control_period=period, homography=homography
    )
    print(f"demonstrations: {loaded}", file=sys.stderr)
    summary["demo_transitions"] = len(learner.buffers.demos)


def load_stereo_demos(args, learner, summary: dict) -> None:
    """The 3-D task's demonstrations: ``--demos`` stereo videos, or the servo's, recorded."""
    from tissuerl import demos
    from tissuerl.training.builders import demo_files

    if args.demos is not None:
        paths = demo_files(args.demos)
    elif args.backend == "ros":
        raise SystemExit(
            "--mode lfd on a 3-D task over ROS needs --demos (stereo demonstration videos): "
            "recording stereo demonstrations on the robot is not built yet; or use --mode rl"
        )
    else:
        first = 6000 + 10 * args.seed  # demonstrations' own seeds, apart from the targets'
        seeds = range(first, first + args.num_demos)
        recorded = demos.record_stereo_demos(args.task, seeds, args.out / "demos")
        paths = [r.demonstration.path for r in recorded]
    loaded = demos.load_stereo_demonstrations(
        paths, buffer=learner.buffers, progress=not args.no_progress, verbose=False
    )
    print(f"demonstrations: {loaded}", file=sys.stderr)
    summary["demo_transitions"] = len(learner.buffers.demos)


def make_renderer(env, model):
    from tissuerl.vision import draw_overlay

    if env.frame.dim == 3:
        return make_stereo_renderer(env)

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


def make_stereo_renderer(env):
    """Both views side by side, each with the markers, wrists and targets drawn in it (the
    targets are millimetres: projected through the stereo calibration)."""
    import numpy as np

    from tissuerl.vision import draw_overlay, project

    calibration = env.stereo_calibration()

    def render(obs, planner):
        views = []
        for view in ("left", "right"):
            target = project(calibration, obs["target_mm"].double().numpy(), view)
            err = float(obs["error_mm2"].reshape(-1)[0])
            views.append(
                draw_overlay(
                    env.render(view=view),
                    tissue_px=obs[f"tissue_px_{view}"],
                    robot_px=obs[f"robot_px_{view}"],
                    target_px=torch.as_tensor(target, dtype=torch.float32),
                    text=f"{view}: error {err:.2f} mm^2",
                )
            )
        return np.concatenate(views, axis=1)

    return render


def import_plugins(argv: list[str] | None) -> None:
    """Import the ``--import MODULE`` modules first, so that the tasks and planners they
    register are choices of ``--task`` and ``--planner``."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--import", dest="imports", action="append", default=[])
    for name in pre.parse_known_args(argv)[0].imports:
        importlib.import_module(name)


def main(argv: list[str] | None = None) -> dict:
    import_plugins(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.occlusion < 0:
        parser.error(f"--occlusion {args.occlusion}: needs a weight > 0 (or 0: off)")
    if args.planner is None:
        from tissuerl.envs import task_entry

        args.planner = task_entry(args.task).planner
    if args.dry_run:
        if args.backend != "ros":
            raise SystemExit("--dry-run checks a robot: use it with --backend ros")
        from tissuerl.envs import TaskSpec, task_entry
        from tissuerl.hardware.env import run_dry

        raise SystemExit(run_dry(ros_config(args), TaskSpec.of(task_entry(args.task).config)))
    if args.threads:
        torch.set_num_threads(args.threads)
    from tissuerl.planners import PlannerSettings, planner_entry
    from tissuerl.training.builders import make_learner_parts, model_members, task_step

    t0 = time.perf_counter()
    args.out.mkdir(parents=True, exist_ok=True)
    summary: dict = {
        "mode": args.mode,
        "planner": args.planner,
        "backend": args.backend,
        "task": args.task,
        "obs": "vision" if args.backend == "ros" else args.obs,
    }
    env = target = None
    try:
        env = make_env(args)  # on the robot: connection and calibration
        if args.target:
            target = parse_target(args.target, env.num_points, env.frame.dim)
        else:  # a reachable target, drawn by the backend (the robot drives there and back)
            target = env.sample_target(args.target_seed)
        members = model_members(args.planner, args.members)
        model, buffers = make_learner_parts(
            env.num_points, env.num_arms, seed=args.seed, members=members, frame=env.frame
        )
        uses_model = planner_entry(args.planner).uses_model
        settings = PlannerSettings(
            num_candidates=args.candidates,
            horizon=args.horizon,
            max_step_px=env.task_spec.max_step_px,
            seed=args.seed,
            risk=args.risk,
            frame=env.frame,
        )
        summary.update(members=members, risk=args.risk)
        learner = None
        if args.mode == "sac":  # model-free: the trained policy acts, nothing is planned
            planner, model = train_sac_policy(args, env, summary), None
        else:
            if uses_model and args.mode == "rl":
                learner = explore(args, env, model, buffers, settings, summary)
            mpc = dataclasses.replace(settings, state_cost=occlusion_cost(args, env))
            planner = make_planner(args, model, env, mpc, step_px=task_step(env, args.step))
            model = model if uses_model else None
        summary.update(occlusion=args.occlusion, online=not args.fixed_model)
        result = run_on_task(args, env, model, buffers, planner, learner, target, summary)
    except RavenFault as fault:
        abort(args, env, target, fault, summary, t0)  # exits with EXIT_ROBOT_FAULT
    write_results(args, env, result, target, summary, t0)
    env.close()
    return summary


def make_planner(args, model, env, settings, *, step_px):
    from tissuerl.planners import make_planner as make

    ws = env.workspace_px
    return make(args.planner, model, workspace_px=ws, settings=settings, step_px=step_px)


def occlusion_cost(args, env):
    """The planner's occlusion cost from the env's view of its instruments, or None."""
    if args.occlusion == 0:
        return None
    if not hasattr(env, "instrument_view"):
        sys.exit(
            f"--occlusion {args.occlusion}: needs the sim backend (an env that knows how its "
            "instruments look: instrument_view())"
        )
    from tissuerl.planners import OcclusionCost

    return OcclusionCost(env.instrument_view(), weight=args.occlusion)


def explore(args, env, model, buffers, settings, summary: dict):
    """Model-based RL (Algorithm 1): epsilon-greedy exploration with online training."""
    from tissuerl.training import (
        Checkpointer,
        EpsilonGreedy,
        Learner,
        MBRLConfig,
        RunLog,
        load_mbrl_state,
        mbrl_state,
        plot_error_curves,
        run_mbrl,
    )
    from tissuerl.training.builders import explore_step

    mb = MBRLConfig(exploration_actions=args.budget, seed=args.seed)
    mb = dataclasses.replace(mb, explore_step_px=explore_step(env, mb.explore_step_px))
    learner = Learner.from_config(model, buffers, mb)
    xenv = make_explore_env(args, env)
    step = mb.explore_step_px
    explorer = EpsilonGreedy(
        env.num_arms, budget=mb.exploration_actions, step_px=step, seed=args.seed, frame=env.frame
    )
    if args.explore_risk is not None:  # e.g. seek the members' disagreement while exploring
        settings = dataclasses.replace(settings, risk=args.explore_risk)
        summary["explore_risk"] = args.explore_risk
    xplanner = make_planner(args, model, env, settings, step_px=step)
    ckpt = Checkpointer(args.out / "checkpoint.pt", every=args.checkpoint_every)
    resume_at = None
    if args.resume:
        resume_at, state = ckpt.load()
        load_mbrl_state(state, learner, explorer, xplanner)
        print(f"resumed at action {resume_at}", file=sys.stderr)
    log = RunLog(args.out / "logs", "explore", total=mb.exploration_actions,
                 progress=not args.no_progress, resume_at=resume_at)  # fmt: skip
    try:
        run_mbrl(xenv, learner, explorer, xplanner, mb, checkpointer=ckpt, log=log)
    except RavenFault:  # keep what was learnt: --resume continues from it
        summary.update(aborted_phase="exploration", exploration_actions=learner.actions)
        ckpt.save(mbrl_state(learner, explorer, xplanner), learner.actions)
        log.write_table()
        log.close()
        raise
    ckpt.save(mbrl_state(learner, explorer, xplanner), learner.actions)
    log.write_table()
    log.close()
    if xenv is not env:
        xenv.close()
    plot_error_curves(
        {"exploration (epsilon-greedy)": [math.nan, *log.column("error_px2")]},
        args.out / "explore_error.png",
        title="Error during exploration",
    )
    summary["exploration_actions"] = learner.actions
    return learner


def train_sac_policy(args, env, summary: dict):
    """The model-free baseline: SAC (TorchRL's) trained on the simulated task, its policy."""
    from tissuerl.training import SACConfig, train_sac

    if args.backend != "sim" or args.resume:
        raise SystemExit("--mode sac trains in simulation from scratch: --backend sim, no --resume")
    batch = {"batch_size": [args.explore_envs]} if args.explore_envs > 1 else {}
    # state observations: SAC's actions are cheap, its thousands of them need no rendering
    xenv = tissuerl.make(args.task, seed=args.seed, obs_source="state", **batch)
    run = train_sac(xenv, SACConfig(seed=args.seed), actions=args.budget,
                    progress=not args.no_progress)  # fmt: skip
    xenv.close()
    summary.update(planner="sac", training_actions=run.actions, updates=run.updates,
                   training_episodes=run.episodes, training_successes=run.successes)  # fmt: skip
    return run.policy


def run_on_task(args, env, model, buffers, planner, learner, target, summary: dict):
    """MPC on the task: LfD (Algorithm 2) pretrains first; a model-free planner learns nothing."""
    from tissuerl.training import Learner, LfDConfig, RunLog, control, run_lfd

    uses_model = model is not None
    log = RunLog(args.out / "logs", "control", total=args.max_actions,
                 progress=not args.no_progress)  # fmt: skip
    render = None if args.no_video else make_renderer(env, model if uses_model else None)
    frames: list = []  # the video so far, written if a fault stops the run
    render = render and keeping(render, frames)
    audit = None
    if summary["obs"] == "vision" and hasattr(env, "true_tissue_px"):
        from tissuerl.vision import TrackingAudit  # hidden markers, swapped labels

        audit = TrackingAudit(env.true_tissue_px)
    try:
        if args.mode == "lfd" and uses_model:
            lfd = LfDConfig(
                pretrain_steps=args.pretrain_steps, max_actions=args.max_actions, seed=args.seed
            )
            learner = Learner.from_config(model, buffers, lfd)
            summary["demo_map"] = args.demo_map
            load_demos(args, env, learner, summary)
            summary["pretrain_steps"] = lfd.pretrain_steps
            return run_lfd(env, learner, planner, lfd, target_px=target, log=log, render=render,
                           progress=not args.no_progress, watch=audit,
                           online=not args.fixed_model)  # fmt: skip
        return control(
            env,
            planner,
            max_actions=args.max_actions,
            target_px=target,
            learner=learner if uses_model and not args.fixed_model else None,
            log=log,
            render=render,
            watch=audit,
        )
    except RavenFault:
        keep_aborted(args, env, learner, log, frames, summary)
        raise
    finally:
        if audit is not None:
            summary["tracking"] = audit.summary()
        log.write_table()
        log.close()


def keeping(draw, frames: list):
    """``draw`` that also keeps every frame it draws in ``frames``."""

    def render(obs, planner):
        frames.append(draw(obs, planner))
        return frames[-1]

    return render


def keep_aborted(args, env, learner, log, frames: list, summary: dict) -> None:
    """What a fault leaves of the task phase: the video so far, the learner, the errors."""
    lfd = args.mode == "lfd" and learner is not None
    mpc = "demo_transitions" in summary or not lfd
    summary.update(aborted_phase="mpc" if mpc else "demonstrations", actions=len(log.rows))
    if log.rows:
        summary["final_error_px2"] = log.rows[-1]["error_px2"]
    if frames:
        from tissuerl.vision import write_video

        write_video(args.out / "run.mp4", frames, fps=1.0 / env.task_spec.control_period)
    if learner is not None:  # the model, its optimiser and the buffers, demonstrations included
        from tissuerl.training import Checkpointer

        Checkpointer(args.out / "learner.pt", every=0).save(
            {"learner": learner.state_dict()}, learner.actions
        )


def abort(args, env, target, fault: RavenFault, summary: dict, t0: float) -> None:
    """A robot fault stopped the run: ``summary.json`` with its cause, one line, exit 3."""
    phase = summary.get("aborted_phase")
    if env is None:
        phase = "calibration"  # connecting, then the image Jacobians
    elif phase is None:
        phase = "target sampling"
    summary.update(
        aborted=fault.cause,
        aborted_phase=phase,
        aborted_at_action=fault.steps_done or 0,
        fault=str(fault),
        fault_wall_s=fault.wall_s,
        success=False,
        target_px=None if target is None else target.tolist(),
        seed=args.seed,
        candidates=args.candidates,
        horizon=args.horizon,
        step=args.step,
        wall_s=time.perf_counter() - t0,
    )
    summary.setdefault("actions", 0)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    if env is not None:
        env.close()  # the link's last message holds the robot
    n = summary["aborted_at_action"]
    print(f"mbrl_raven: ABORTED ({fault.cause}) in {phase} after {n} robot actions: {fault}",
          file=sys.stderr)  # fmt: skip
    raise SystemExit(EXIT_ROBOT_FAULT)


def write_results(args, env, result, target, summary: dict, t0: float) -> None:
    """``error.png``, ``run.mp4`` and ``summary.json`` in ``--out``."""
    from tissuerl.training import plot_error_curves

    errors = result.errors.reshape(-1).tolist()
    plot_error_curves(
        {f"{args.mode} / {summary['planner']}": errors},
        args.out / "error.png",
        threshold_px2=float(env.episode_success_px2.reshape(-1)[0]),
        title=f"{args.mode.upper()} on the {args.backend} backend ({args.task})",
    )
    if result.frames:
        from tissuerl.vision import write_video

        write_video(args.out / "run.mp4", result.frames, fps=1.0 / env.task_spec.control_period)
    success_action = int(result.success_action.reshape(-1)[0])
    unit = env.frame.unit  # px, or mm on a task in a camera frame
    summary.update(
        {
            f"final_error_{unit}2": float(errors[-1]),
            f"initial_error_{unit}2": float(errors[0]),
            f"success_{unit}2": float(env.episode_success_px2.reshape(-1)[0]),
            f"target_floor_{unit}2": float(env.target_floor_px2.reshape(-1)[0]),
            f"target_{unit}": target.tolist(),
        },
        actions=len(errors) - 1,
        success=success_action >= 0,
        success_action=success_action,
        seed=args.seed,
        candidates=args.candidates,
        horizon=args.horizon,
        step=args.step,
        wall_s=time.perf_counter() - t0,
    )
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
