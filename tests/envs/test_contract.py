"""The task contract: one battery for every backend, the action rule, the task registry.

Every backend of :class:`tissuerl.envs.TaskEnv` runs through the same checks (dm_control's
``suite_test.py`` habit): TorchRL's ``check_env_specs``, the same seed gives the same rollout,
observations change, the starting target is randomised, and the reward and episode flags are
the contract's. The kinematic toy is the backend ``docs/extending.md`` describes; it is driven
here by the paper's planner and by the model-free servo.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import tissuerl
from tissuerl.envs import (
    KinematicConfig,
    KinematicEnv,
    TaskEnv,
    TaskSpec,
    TissueConfig,
    TissueEnv,
    UnknownTaskError,
    bound_and_clip,
)
from tissuerl.frames import CAMERA
from tissuerl.models import TissueDynamics
from tissuerl.planners import JacobianServo, RandomShooting
from tissuerl.training import control

#: The kinematic toy in a camera frame: millimetres, 3-D positions.
CAMERA_TOY = KinematicConfig(
    frame=CAMERA,
    home_px=((-10.0, 0.0, 100.0), (10.0, 0.0, 100.0)),
    tissue_rest_px=((-8.0, -10.0, 100.0), (8.0, -10.0, 100.0), (-8.0, 10.0, 98.0), (8, 10, 98)),
    workspace_half_px=8.0,
    max_step_px=2.0,
    success_px2=2.0,
)

BACKENDS = {
    "tissue-state": lambda seed: TissueEnv(seed=seed),
    "tissue-vision": lambda seed: TissueEnv(seed=seed, obs_source="vision"),
    "kinematic-state": lambda seed: KinematicEnv(seed=seed),
    "kinematic-vision": lambda seed: KinematicEnv(seed=seed, obs_source="vision"),
    "kinematic-batch": lambda seed: KinematicEnv(seed=seed, batch_size=[3]),
    "kinematic-camera-state": lambda seed: KinematicEnv(CAMERA_TOY, seed=seed),
}
# every built-in task but "paper" (above), through state and vision
for _name in tissuerl.list_tasks():
    for _obs in ("state", "vision") if _name != "paper" else ():
        BACKENDS[f"task-{_name}-{_obs}"] = lambda seed, n=_name, o=_obs: tissuerl.make(
            n, seed=seed, obs_source=o
        )


def _policy(seed: int, env: TaskEnv):
    """Uniform random actions within 80 % of the env's bound, in its frame."""
    gen = torch.Generator().manual_seed(seed)
    shape = (env.num_arms, env.frame.dim)
    scale = 0.8 * env.task_spec.max_step_px

    def policy(td):
        td["action"] = (torch.rand(*td.batch_size, *shape, generator=gen) * 2 - 1) * scale
        return td

    return policy


@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_every_backend_passes_the_same_battery(backend: str) -> None:
    """A backend that breaks the contract (a spec off by a key, an unseeded draw, a frozen
    observation) fails here, before a planner or a learning loop sees it."""
    make = BACKENDS[backend]
    env, twin, other = make(0), make(0), make(1)
    f = env.frame
    try:
        check_env_specs(other)
        a = env.rollout(4, _policy(0, env), break_when_any_done=False)
        b = twin.rollout(4, _policy(0, env), break_when_any_done=False)
        # same seed, same run (two GL contexts may differ in a rotated edge's last bit)
        tol = 1e-3 if backend.endswith("vision") else 0.0
        tissue = a["next", f.tissue_key]
        torch.testing.assert_close(tissue, b["next", f.tissue_key], atol=tol, rtol=0)
        assert torch.equal(a[f.target_key], b[f.target_key])
        assert not torch.equal(a[f.target_key], other.reset()[f.target_key]), "targets random"
        assert (tissue[1:] - tissue[:-1]).abs().amax() > 0.1, "the tissue follows the wrists"
        assert torch.equal(a["next", "reward"], -a["next", f.error_key])
        err = ((tissue - a[f.target_key]) ** 2).sum((-2, -1))
        if backend.endswith("state"):  # with vision, the error stays the ground truth's
            torch.testing.assert_close(a["next", f.error_key].squeeze(-1), err)
        assert isinstance(env, TaskEnv) and env.task_spec == TaskSpec.of(env.config)
    finally:
        for e in (env, twin, other):
            e.close()


def test_bound_and_clip_reports_each_arm_it_changed() -> None:
    """An action silently cut by the bound or the workspace would teach the model a move the
    robot never made; every changed arm must be reported."""
    ws = np.array([[[0.0, 0.0], [10.0, 10.0]], [[20.0, 0.0], [30.0, 10.0]]])
    wrist = np.array([[5.0, 5.0], [25.0, 5.0]])
    desired, clipped = bound_and_clip(wrist, [[2.0, -1.0], [0.0, 0.0]], 3.0, ws)
    np.testing.assert_allclose(desired, [[7.0, 4.0], [25.0, 5.0]])
    assert clipped.tolist() == [False, False]
    desired, clipped = bound_and_clip(wrist, [[4.0, 0.0], [0.0, -2.0]], 6.0, ws)
    np.testing.assert_allclose(desired, [[9.0, 5.0], [25.0, 3.0]])
    assert clipped.tolist() == [False, False]
    desired, clipped = bound_and_clip(wrist, [[9.0, 0.0], [0.0, 0.0]], 6.0, ws)  # the bound
    np.testing.assert_allclose(desired, [[10.0, 5.0], [25.0, 5.0]])  # then the workspace
    assert clipped.tolist() == [True, False]
    desired, clipped = bound_and_clip(wrist, [[0.0, 0.0], [6.0, -6.0]], 6.0, ws)  # workspace
    np.testing.assert_allclose(desired, [[5.0, 5.0], [30.0, 0.0]])
    assert clipped.tolist() == [False, True]


def test_step_reports_clipping_and_rejects_non_finite_actions() -> None:
    env = KinematicEnv(seed=0)
    td = env.reset()
    td["action"] = torch.tensor([[10.0, 0.0], [0.0, 0.0]])
    for _ in range(5):  # 50 px: the arm reaches its 45 px square's border on the fifth step
        td = env.step(td)["next"]
        td["action"] = torch.tensor([[10.0, 0.0], [0.0, 0.0]])
    assert td["clipped"].tolist() == [True, False]
    assert float(td["robot_px"][0, 0]) == pytest.approx(222.0 + 45.0)
    td["action"] = torch.tensor([[float("nan"), 0.0], [0.0, 0.0]])
    with pytest.raises(ValueError, match="non-finite action"):
        env.step(td)


def test_termination_and_truncation_follow_the_spec() -> None:
    """Success below ``success_px2`` terminates; ``max_steps`` truncates."""
    env = KinematicEnv(KinematicConfig(max_steps=3), seed=0)
    td = env.reset(TensorDict({"target_px": torch.tensor(env.config.tissue_rest_px)}, []))
    assert float(td["error_px2"]) == 0.0 and not td["done"].any()  # reset is never done
    td["action"] = torch.zeros(2, 2)
    nxt = env.step(td)["next"]
    assert nxt["terminated"].item() and nxt["done"].item()
    env.reset()  # a sampled target: far from the start
    out = env.rollout(10, _policy(0, env), break_when_any_done=True)
    assert out.shape[0] == 3 and out["next", "truncated"][-1].item()


def _exact_model(env: KinematicEnv) -> TissueDynamics:
    """The toy's exact dynamics as a TissueDynamics without hidden layers."""
    jac = env.true_jacobian()
    s, r = jac.shape
    model = TissueDynamics(s // 2, r // 2, hidden_sizes=(), seed=0)
    with torch.no_grad():
        weight = torch.zeros(s, s + 2 * r)
        weight[:, s + r :] = jac
        model.net[0].weight.copy_(weight)
        model.net[0].bias.zero_()
    return model


@pytest.mark.parametrize("planner_name", ["random", "jacobian"])
def test_kinematic_backend_is_driven_by_the_planners(planner_name: str) -> None:
    """The extending guide's backend works with the paper's planner and the servo baseline."""
    env = KinematicEnv(seed=0)
    target = env.sample_target(5)
    if planner_name == "random":
        planner = RandomShooting(
            _exact_model(env), num_candidates=2000, horizon=5, workspace_px=env.workspace_px,
            seed=0,
        )  # fmt: skip
    else:
        planner = JacobianServo(max_step_px=5.0, workspace_px=env.workspace_px)
    result = control(env, planner, max_actions=80, target_px=target)
    assert float(result.errors[0]) > 500.0, "a target far enough to need planning"
    assert int(result.success_action) > 0, result.errors.reshape(-1)[-5:]


def test_registry_makes_lists_and_registers_tasks() -> None:
    """``tissuerl.make`` applies configuration overrides and env options; a user's task is
    one call away; a wrong name says what exists."""
    assert "paper" in tissuerl.list_tasks()
    env = tissuerl.make("paper", workspace_half_px=30.0, seed=0)
    try:
        assert isinstance(env, TissueEnv) and env.config.workspace_half_px == 30.0
        assert env.config == TissueConfig(workspace_half_px=30.0)
        ws = env.workspace_px
        torch.testing.assert_close(ws[:, 1] - ws[:, 0], torch.full((2, 2), 60.0))
    finally:
        env.close()
    with pytest.raises(UnknownTaskError, match="paper"):
        tissuerl.make("no-such-task")
    with pytest.raises(TypeError, match="unknown overrides"):
        tissuerl.make("paper", stifness=3.0)
    tissuerl.register_task("toy-test", config=KinematicConfig(), env=KinematicEnv, overwrite=True)
    toy = tissuerl.make("toy-test", coupling=((1.0, 0.0),) * 4, batch_size=[2], seed=0)
    assert isinstance(toy, KinematicEnv) and toy.batch_size == torch.Size([2])
    assert toy.config.coupling == ((1.0, 0.0),) * 4
    with pytest.raises(ValueError, match="registered already"):
        tissuerl.register_task("toy-test", config=KinematicConfig(), env=KinematicEnv)


def test_import_tissuerl_stays_light() -> None:
    """``import tissuerl`` loads no simulator (the registry loads it on first use)."""
    import subprocess
    import sys

    code = "import sys, tissuerl; print('mujoco' in sys.modules, 'rospy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("make", [lambda: KinematicEnv(seed=0), lambda: TissueEnv(seed=0)])
def test_clipped_is_reported_per_step_in_a_rollout(make) -> None:
    """Each step's ``clipped`` is that step's: the flags once shared one buffer, so every step
    of a rollout showed the last step's (and a model trained on them saw wrong labels)."""
    env = make()

    def push_right(td):
        td["action"] = torch.tensor([[10.0, 0.0], [0.0, 0.0]])
        return td

    out = env.rollout(5, push_right)  # the square's border is 45 px away: the fifth clips
    assert out["next", "clipped"][:, 0].tolist() == [False, False, False, False, True]
    assert not out["next", "clipped"][:, 1].any()
    last = env.step(push_right(out[-1]["next"].clone()))["next"]
    assert last["clipped"].tolist() == [True, False]
    env.reset()  # a new episode must not rewrite what an earlier step returned
    assert last["clipped"].tolist() == [True, False]
    env.close()


def test_a_backend_reporting_lost_truncates_the_episode() -> None:
    """``_read``'s ``"lost"`` flags end an episode (``truncated``, never ``terminated``): a
    backend that can no longer observe its tissue stops a rollout instead of feeding a planner
    stale positions."""

    class Blind(KinematicEnv):
        def _read(self):
            out = super()._read()
            out["lost"] = self._steps >= 2  # the camera is gone from the second step on
            return out

    env = Blind(seed=0)
    out = env.rollout(10, _policy(0, env), break_when_any_done=True)
    assert out.shape[0] == 2
    assert out["next", "truncated"][:, 0].tolist() == [False, True]
    assert not out["next", "terminated"].any()
