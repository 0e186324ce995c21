"""Guards of the link and of RavenEnv against the fake Raven, asserted from what it received.

Waits are on events (the link's hold reason, the fake's log), each with a generous deadline, so
that a loaded machine makes them slower, not wrong.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from waiting import wait_for

from tissuerl.hardware.control.safety import SafetyLimits

pytestmark = pytest.mark.ros

WORKSPACE_PX = (((182.0, 260.0), (262.0, 340.0)), ((382.0, 260.0), (462.0, 340.0)))
# A shared 2-core box can stall the fake's 1 kHz loop past the 50 ms default.
NO_CAMERA = SafetyLimits(require_tracking=False, state_timeout_s=0.25)


def moving(fake, t0: float) -> list[dict]:  # noqa: ANN001
    """Applied commands with a nonzero increment the fake logged after wall time ``t0``."""
    return [c for c in fake.commands(("applied",)) if np.any(c["incr"]) and c["t"] > t0]


def test_motion_commanded_in_a_hold_never_reaches_the_robot_after_it(start_fake_raven) -> None:
    """Pedal up, a 5 mm move commanded, pedal down again: the robot does not move. Were refused
    motion kept, the arm would jump by a move decided before the hold the moment the operator
    pressed the pedal."""
    from tissuerl.hardware.ros.link import RavenLink

    fake = start_fake_raven("--camera-rate", "0")
    with RavenLink(limits=NO_CAMERA) as link:
        fake.fault(pedal="up")
        wait_for(lambda: "PEDAL_UP" in (link.hold_reason() or ""), what="the pedal-up hold")
        t_cmd = time.time()
        link.command(np.array([[5_000.0, 0, 0], [0, -5_000.0, 0]]))
        wait_for(lambda: any("PEDAL_UP" in e.reason for e in link.events), what="a refusal")
        fake.fault(pedal="down")
        wait_for(lambda: link.hold_reason() is None, what="the hold to clear")
        n_before = link.sent_messages
        # heartbeats every 0.5 s: two of them prove the sender ran well after the hold cleared
        wait_for(lambda: link.sent_messages >= n_before + 2, what="two more messages")
        np.testing.assert_array_equal(link.pending_um(), np.zeros((2, 3)))
    assert not moving(fake, t_cmd), moving(fake, t_cmd)[:3]


@pytest.fixture
def raven_env(fake_raven_env):
    """RavenEnv on the fake Raven with the link's image squares; yields (env, fake)."""
    with fake_raven_env(8.0) as (env, fake, _):  # far from success: only a loss ends it
        env.reset()
        yield env, fake


def step(env, action) -> TensorDict:  # noqa: ANN001
    td = TensorDict({"action": torch.as_tensor(action, dtype=torch.float32)}, batch_size=())
    return env.step(td)["next"]


def test_clipped_reports_each_arm_the_bound_or_the_links_square_changed(raven_env) -> None:
    """``clipped`` is per arm and uses the link's image square: a planner that asks for more
    than the bound, or for a wrist outside the square, learns which arm did not get its move
    (without it, a model would be fitted to actions that were never carried out)."""
    env, _ = raven_env
    bound = env.config.max_step_px
    assert not step(env, [[2.0, 0.0], [0.0, 2.0]])["clipped"].any()
    assert step(env, [[0.0, 0.0], [bound + 5.0, 0.0]])["clipped"].tolist() == [False, True]
    # arm 0 is about 40 px from its square's left edge (home 222 px, square from 182 px):
    # steps within the bound reach it, and the step that would cross it is clipped
    flags = []
    for _ in range(6):
        flags.append(step(env, [[-bound, 0.0], [0.0, 0.0]])["clipped"].tolist())
        if flags[-1][0]:
            break
    assert flags[-1] == [True, False], flags
    wrist = env.camera.result.positions["robot"]
    assert wrist[0, 0] >= WORKSPACE_PX[0][0][0] - 1.0, wrist  # the wrist stayed in the square


def test_non_finite_actions_are_refused_before_anything_moves(raven_env) -> None:
    """A NaN or inf in an action (a diverged planner) raises ValueError and the robot does not
    move, instead of reaching the servo as a target it cannot reach."""
    env, fake = raven_env
    t0 = time.time()
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="non-finite action"):
            step(env, [[bad, 0.0], [0.0, 0.0]])
    time.sleep(0.05)  # let the node log anything that was sent (it logs each message it takes)
    assert not moving(fake, t0)


def test_tracking_lost_holds_the_robot_and_stops_the_episode(raven_env) -> None:
    """A wrist hidden from the camera: the step raises ``RavenTrackingLost`` and the link
    holds, so a loop stops instead of driving an arm the camera cannot see."""
    from tissuerl.hardware import RavenTrackingLost

    env, fake = raven_env
    assert not step(env, [[1.0, 0.0], [0.0, 1.0]])["truncated"].item()
    fake.fault(occlude=["wrist1"])
    with pytest.raises(RavenTrackingLost, match="wrist|robot|marker"):
        for _ in range(8):  # the tracker reports the wrist lost once its filter gives up on it
            step(env, [[2.0, 0.0], [0.0, 2.0]])
    assert "tracking lost" in (env.link.hold_reason() or ""), env.link.hold_reason()
    t_held = time.time()
    env.link.command(np.array([[500.0, 0, 0], [0, 500.0, 0]]))
    time.sleep(0.2)
    assert not moving(fake, t_held)
