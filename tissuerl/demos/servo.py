"""Servo demonstrations: the model-free Jacobian servo on the simulator, as transitions.

A stand-in demonstrator for tasks without a video demonstrator yet (the 3-D task seen by a
stereo camera): its transitions go straight into a buffer, in the task's frame, with nothing
recorded or tracked. The same role as the LfD check's demonstrations
(``tests/training/test_lfd3d.py``).
"""

from __future__ import annotations

from collections.abc import Iterable

from tissuerl.data import to_transitions
from tissuerl.planners import JacobianServo

__all__ = ["record_servo_demos"]


def record_servo_demos(
    env,
    buffer,
    *,
    seeds: Iterable[int],
    max_actions: int = 60,
    probe_px: float = 0.5,
    max_step_px: float = 1.0,
    stop_fraction: float = 0.25,
) -> int:
    """One servo demonstration per episode seed of ``env`` (batch ``()``), into ``buffer``.

    Each episode runs the :class:`~tissuerl.planners.JacobianServo` from the env's reset until
    the error is below ``stop_fraction`` of the task's success threshold or ``max_actions``;
    every transition (``env.frame``'s keys, :func:`~tissuerl.data.to_transitions`) is added.

    Args:
        env: the task's env (positions from the simulator: ``obs_source="state"``).
        buffer: a replay buffer with ``extend`` (:func:`tissuerl.data.make_buffer`).
        seeds: the episodes' seeds, one demonstration each.
        max_actions: most actions per demonstration.
        probe_px: the servo's probing move, in the frame's unit (0.5 mm on a 3-D task).
        max_step_px: the servo's largest step, in the frame's unit (1 mm on a 3-D task).
        stop_fraction: a demonstration ends below this fraction of ``success_px2``.

    Returns:
        The number of transitions added.
    """
    frame = env.frame
    stop = stop_fraction * float(env.task_spec.success_px2)
    count = 0
    for seed in seeds:
        env.set_seed(int(seed))
        servo = JacobianServo(
            probe_px=probe_px, max_step_px=max_step_px, workspace_px=env.workspace_px,
            frame=frame,
        )  # fmt: skip
        obs = env.reset()
        for _ in range(max_actions):
            obs.set("action", servo(obs.clone())["action"])
            out = env.step(obs)
            buffer.extend(to_transitions(out, frame))
            count += 1
            obs = out["next"].exclude("reward", "done", "terminated", "truncated")
            if float(obs[frame.error_key]) < stop:
                break
    return count
