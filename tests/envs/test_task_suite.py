"""The built-in task suite: every task stays physical and is what it says.

The contract's shared battery runs every task (``tests/envs/test_contract.py``) and
``benchmarks/task_cards.py`` measures each one's difficulty (a cheap run of it is in
``tests/examples``). Here each task is checked for what must hold whatever the numbers: no
inverted or exploded tissue over 1,000 random 10 px actions, every planner driving it, and the
mechanism that makes it the task it claims to be.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import tissuerl
from tissuerl.envs import TissueConfig, TissueEnv, task_entry
from tissuerl.envs.floor import settle_many, target_floor
from tissuerl.envs.suite import PAPER

BUILTIN = tissuerl.list_tasks()


def _random_policy(seed: int, key: str = "robot_px", bound: float = 10.0):
    gen = torch.Generator().manual_seed(seed)

    def policy(td):
        td["action"] = (torch.rand(td[key].shape, generator=gen) * 2 - 1) * bound
        return td

    return policy


def test_the_paper_task_is_exactly_todays() -> None:
    """Keep "paper" exactly as it is: its configuration is the defaults, field for field."""
    entry = task_entry("paper")
    assert entry.config == TissueConfig() == PAPER
    assert entry.env is TissueEnv and dict(entry.env_kwargs) == {}
    assert entry.demo_task is None


@pytest.mark.parametrize("name", BUILTIN)
def test_every_planner_drives_every_task(name: str) -> None:
    """Each registered planner (model-based ones with an untrained model, an ensemble for
    those that need one) makes moves the task accepts, within its workspace."""
    from tissuerl.planners import PlannerSettings, list_planners, make_planner, planner_entry
    from tissuerl.training.builders import make_learner_parts, model_members

    env = tissuerl.make(name, seed=5, obs_source="state")
    f = env.frame
    step = env.task_spec.step_schedule
    settings = PlannerSettings(num_candidates=64, horizon=3, seed=0, step_px=step, frame=f)
    for planner_name in list_planners():
        members = model_members(planner_name)
        model, _ = make_learner_parts(
            env.num_points, env.num_arms, seed=0, members=members, frame=f
        )
        model = model if planner_entry(planner_name).uses_model else None
        planner = make_planner(
            planner_name, model, workspace_px=env.workspace_px, settings=settings
        )
        # one episode: with grasp jitter (heterogeneous) the workspace moves at a reset
        td = env.rollout(3, policy=planner)
        assert torch.isfinite(td["next", f.tissue_key]).all()
        assert td["action"].shape[-1] == f.dim
        ws = env.workspace_px
        robot = td["next", f.robot_key]
        assert ((robot >= ws[:, 0] - 1e-3) & (robot <= ws[:, 1] + 1e-3)).all(), planner_name
    env.close()


def test_every_task_names_a_registered_planner() -> None:
    """``TaskEntry.planner`` (``mbrl_raven.py --planner``'s default on the task): the paper's
    random shooting on the planar tasks, Gaussian CEM on the 3-D ones, each registered."""
    from tissuerl.planners import list_planners

    for name in BUILTIN:
        expected = "gaussian-cem" if name.startswith("tissue3d") else "random"
        assert task_entry(name).planner == expected, name
        assert task_entry(name).planner in list_planners()


@pytest.mark.slow
@pytest.mark.parametrize("name", BUILTIN)
def test_no_task_inverts_or_explodes_over_1000_random_actions(name: str) -> None:
    """1,000 uniformly random actions up to 10 px (500 on each of two tissues stepped side by
    side; most push the wrists against their workspace walls): the env raises
    TissueSimulationError on a folded element or diverged physics, and the markers must stay
    in the image. The 3-D tasks take 2 x 150 actions up to their 2 mm bound (their physics
    costs 3x the planar one's), and their markers must stay in both views."""
    env = tissuerl.make(name, seed=21, batch_size=[2], obs_source="state", max_steps=1000)
    f, spec = env.frame, env.task_spec
    planar = f.dim == 2
    steps, bound = (500, 10.0) if planar else (150, spec.max_step_px)
    td = env.rollout(steps, _random_policy(21, f.robot_key, bound), break_when_any_done=False)
    views = ["tissue_px"] if planar else ["tissue_px_left", "tissue_px_right"]
    assert torch.isfinite(td["next", f.tissue_key]).all()
    for key in views:
        tissue = td["next", key]
        assert (tissue[..., 0] > 0).all() and (tissue[..., 0] < spec.image_width - 1).all()
        assert (tissue[..., 1] > 0).all() and (tissue[..., 1] < spec.image_height - 1).all()
    if planar:
        assert min(t.sim.min_area_ratio() for t in env.tasks) > 0
    env.close()


# -- unreachable targets and their floors --------------------------------------------------------
def test_settle_many_is_the_serial_settle() -> None:
    env = TissueEnv(seed=0)
    task = env.tasks[0]
    ws = task.workspace_px
    wrists = np.random.default_rng(0).uniform(ws[:, 0], ws[:, 1], size=(3, *ws[:, 0].shape))
    import mujoco.rollout

    with mujoco.rollout.Rollout(nthread=2) as pool:
        batched = settle_many(task, wrists, pool)
    serial = np.stack([task.settled_tissue(w) for w in wrists])
    np.testing.assert_allclose(batched, serial, atol=1e-9)


def test_floor_of_a_reachable_target_is_zero_and_per_point_targets_have_one() -> None:
    """The optimiser finds the placement behind a settled target (floor ~0), and targets drawn
    per point are mostly not reachable together (floor well above 0)."""
    env = TissueEnv(seed=0)
    task = env.tasks[0]
    reachable = env.sample_target(5, draw="settled").double().numpy()
    assert target_floor(task, reachable).floor_px2 < 1.0
    floors = [
        target_floor(task, env.sample_target(s, draw="per_point").double().numpy()).floor_px2
        for s in (6, 7, 8)
    ]
    assert min(floors) > 20.0, floors


def test_unreachable_task_judges_success_against_the_floor() -> None:
    """At the floor's placement the error is the floor (far above 50 px²), yet the episode
    succeeds; a target of the paper's kind on the paper task would not."""
    env = tissuerl.make("unreachable", seed=0)
    td = env.reset()
    floor = float(env.target_floor_px2)
    assert floor > 50.0
    assert float(env.episode_success_px2) == pytest.approx(floor + 50.0)
    best = target_floor(env.tasks[0], td["target_px"].double().numpy())
    # walk the wrists to the floor's placement in 10 px moves, then let the tissue settle
    for _ in range(30):
        move = torch.as_tensor(best.wrist_px - env.tasks[0].sim.wrist_px(), dtype=torch.float32)
        td["action"] = move.clamp(-10, 10)
        td = env.step(td)["next"]
        if bool(td["terminated"]):
            break
    assert bool(td["terminated"]) and float(td["error_px2"]) > 50.0
    paper = tissuerl.make("paper", seed=0)
    out = paper.reset(TensorDict({"target_px": td["target_px"]}, []))
    assert float(paper.episode_success_px2) == 50.0 and float(out["error_px2"]) > 50.0
