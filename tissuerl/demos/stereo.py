"""Scripted stereo demonstrations of the 3-D task: both views in lossless video, recorded.

The expert drives the true simulator (``obs_source="state"``) of a registered 3-D task
(``"tissue3d"``, ``"tissue3d-lift"``) to the episode's target with a
:class:`~tissuerl.planners.JacobianServo` in the camera frame (it probes each wrist
coordinate, then servoes by Broyden updates), until the total error is below ``stop_mm2`` or
after ``max_actions``. One stereo pair is recorded per control period
(:class:`~tissuerl.demos.StereoRecorder`): left | right in one FFV1 frame, or each view in
a FFV1 file of its own (``layout="two_files"``), and the sidecar names the calibration
(:class:`~tissuerl.demos.views.StereoInfo`); the simulator's own transitions come back beside
it to judge what loading the video makes of it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable
from pathlib import Path

import torch
from tensordict import TensorDict

from tissuerl.demos.stereo_video import StereoDemonstration, StereoRecorder
from tissuerl.demos.views import StereoInfo

__all__ = ["StereoDemonstrator", "StereoRecording", "record_stereo_demos"]

#: The file a recording names as its calibration, beside the videos.
CALIBRATION_FILE = "stereo_calibration.json"


@dataclasses.dataclass
class StereoRecording:
    """A scripted stereo demonstration and the simulator's ground truth behind it.

    Attributes:
        demonstration: The recorded video(s) and sidecar.
        truth: The simulator's transitions, ``[T]``: ``tissue_mm`` ``[T, P, 3]``,
            ``robot_mm`` ``[T, A, 3]``, ``action`` (the wrists' actual displacement, mm),
            ``("next", ...)`` and ``target_mm``; camera frame, float32.
        commanded: The servo's commands ``[T, A, 3]``, mm.
        final_error_mm2: Total error at the end, mm².
        seconds: Wall-clock time of the recording.
    """

    demonstration: StereoDemonstration
    truth: TensorDict
    commanded: torch.Tensor
    final_error_mm2: float
    seconds: float


class StereoDemonstrator:
    """Records servoed demonstrations of a 3-D task on its true simulator.

    Args:
        task: A registered task in the camera frame (``"tissue3d"``, ``"tissue3d-lift"``).
        max_actions: Most actions per demonstration.
        stop_mm2: Stop once the total error is below this, mm².
        probe_px: The servo's probing moves, mm (the camera frame's unit).
        max_step_px: The servo's per-wrist step bound, mm.
        calibration_file: Also save the calibration beside the video (``StereoCalibration.save``)
            and name it in the sidecar (it is embedded either way).
        layout: ``"side_by_side"`` (both views in one video, ``X.mkv``) or ``"two_files"``
            (``X.left.mkv`` and ``X.right.mkv``, the sidecar ``X.mkv.json`` naming both).
        **overrides: Configuration fields of the task (as :func:`tissuerl.make` takes them).

    Raises:
        ValueError: the task is not in the camera frame, or the layout is unknown.

    Examples:
        >>> demonstrator = StereoDemonstrator("tissue3d", max_actions=60)  # doctest: +SKIP
        >>> rec = demonstrator.record("demos/stereo_000.mkv", seed=0)  # doctest: +SKIP
        >>> rec.demonstration.metadata.stereo.layout  # doctest: +SKIP
        'side_by_side'
    """

    def __init__(
        self,
        task: str = "tissue3d",
        *,
        max_actions: int = 60,
        stop_mm2: float = 1.0,
        probe_px: float = 0.5,
        max_step_px: float = 1.0,
        calibration_file: bool = True,
        layout: str = "side_by_side",
        **overrides: object,
    ) -> None:
        from tissuerl.demos.views import LAYOUTS
        from tissuerl.envs import make
        from tissuerl.frames import CAMERA

        if max_actions < 1:
            raise ValueError(f"max_actions must be >= 1, got {max_actions}")
        if layout not in LAYOUTS:
            raise ValueError(f"unknown stereo layout {layout!r}; choose one of {LAYOUTS}")
        self.layout = layout
        self.task = task
        self.env = make(task, from_pixels=True, obs_source="state", **overrides)
        if getattr(self.env, "frame", None) is not CAMERA:
            self.env.close()
            raise ValueError(
                f"task {task!r} is not seen by a stereo camera (its frame is not 'camera'); "
                "record it with record_scripted_demos"
            )
        self.max_actions = int(max_actions)
        self.stop_mm2 = float(stop_mm2)
        self.probe_px = float(probe_px)
        self.max_step_px = float(max_step_px)
        self.calibration_file = calibration_file
        self.calibration = self.env.stereo_calibration()
        self.classes = self.env.default_stereo_config().tracker.classes

    def servo(self):
        """A fresh :class:`~tissuerl.planners.JacobianServo` for this task's camera frame."""
        from tissuerl.frames import CAMERA
        from tissuerl.planners import JacobianServo

        return JacobianServo(
            probe_px=self.probe_px,
            max_step_px=self.max_step_px,
            workspace_px=self.env.workspace_px,
            frame=CAMERA,
        )

    def record(self, path: str | Path, *, seed: int) -> StereoRecording:
        """Records one demonstration to ``path`` (its video(s), sidecar, calibration file).

        Args:
            path: The demonstration to make (``X.mkv``; in two files, ``X.left.mkv`` and
                ``X.right.mkv`` beside its sidecar ``X.mkv.json``).
            seed: Seed of the episode (its target).
        """
        t0 = time.perf_counter()
        path = Path(path)
        env, cfg = self.env, self.env.config
        env.set_seed(int(seed))
        td = env.reset()
        servo = self.servo()
        servo.reset()
        cal_file = None
        if self.calibration_file:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.calibration.save(path.parent / CALIBRATION_FILE)
            cal_file = CALIBRATION_FILE
        view_h, view_w = td["pixels"].shape[:2]
        stereo = StereoInfo(
            view_width=view_w,
            view_height=view_h,
            calibration=self.calibration,
            calibration_file=cal_file,
            task=self.task,
            layout_mm={"tissue": td["tissue_mm"].numpy(), "robot": td["robot_mm"].numpy()},
            targets_mm=td["target_mm"].numpy(),
        )
        rows = {"tissue_mm": [td["tissue_mm"]], "robot_mm": [td["robot_mm"]]}
        commanded = []
        error = float(td["error_mm2"])
        recorder = StereoRecorder(
            path,
            layout=self.layout,
            fps=1.0 / cfg.control_period,
            control_period=cfg.control_period,
            classes=self.classes,
            source="scripted-sim-stereo",
            stereo=stereo,
            extra={
                "seed": int(seed),
                "frames_per_period": 1,
                "demonstrator": {
                    "planner": "JacobianServo",
                    "probe_mm": self.probe_px,
                    "max_step_mm": self.max_step_px,
                    "max_actions": self.max_actions,
                    "stop_mm2": self.stop_mm2,
                },
            },
        )
        with recorder:
            recorder.write(td["pixels"].numpy(), td["pixels_right"].numpy())
            for _ in range(self.max_actions):
                if error < self.stop_mm2:
                    break
                td = servo(td.clone(False))
                commanded.append(td["action"].clone())
                td = env.step(td)["next"]
                recorder.write(td["pixels"].numpy(), td["pixels_right"].numpy())
                rows["tissue_mm"].append(td["tissue_mm"])
                rows["robot_mm"].append(td["robot_mm"])
                error = float(td["error_mm2"])
        target = torch.as_tensor(td["target_mm"], dtype=torch.float32)
        return StereoRecording(
            demonstration=recorder.demonstration,
            truth=_truth(rows, target),
            commanded=torch.stack(commanded) if commanded else torch.zeros(0, 2, 3),
            final_error_mm2=error,
            seconds=time.perf_counter() - t0,
        )

    def close(self) -> None:
        """Frees the simulator and renderer."""
        self.env.close()

    def __enter__(self) -> StereoDemonstrator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _truth(rows: dict[str, list[torch.Tensor]], target: torch.Tensor) -> TensorDict:
    tissue = torch.stack(rows["tissue_mm"]).to(torch.float32)
    robot = torch.stack(rows["robot_mm"]).to(torch.float32)
    n = tissue.shape[0] - 1
    return TensorDict(
        {
            "tissue_mm": tissue[:-1],
            "robot_mm": robot[:-1],
            "action": robot[1:] - robot[:-1],
            "target_mm": target.expand(n, *target.shape),
            "next": {"tissue_mm": tissue[1:], "robot_mm": robot[1:]},
        },
        batch_size=[n],
    )


def record_stereo_demos(
    task: str = "tissue3d",
    seeds: Iterable[int] = (0, 1, 2),
    out_dir: str | Path = "demos",
    *,
    max_actions: int = 60,
    stop_mm2: float = 1.0,
    calibration_file: bool = True,
    layout: str = "side_by_side",
    prefix: str = "stereo",
    verbose: bool = False,
) -> list[StereoRecording]:
    """Records one stereo demonstration per seed (``{prefix}_{seed:03d}.mkv`` in ``out_dir``;
    in two files ``{prefix}_{seed:03d}.left.mkv``, ``.right.mkv`` and the sidecar
    ``{prefix}_{seed:03d}.mkv.json``).

    Args:
        task: A registered task in the camera frame.
        seeds: Episode seeds (each its own target).
        out_dir: Folder for the videos, sidecars and the calibration file.
        max_actions: Most actions per demonstration.
        stop_mm2: Stop a demonstration below this total error, mm².
        calibration_file: Save ``stereo_calibration.json`` in ``out_dir`` and name it in
            each sidecar (the calibration is embedded either way).
        layout: ``"side_by_side"`` (one video) or ``"two_files"`` (one per view).
        prefix: File name prefix.
        verbose: Print one line per demonstration.

    Returns:
        The recordings, with the simulator's transitions.
    """
    out_dir = Path(out_dir)
    recordings = []
    with StereoDemonstrator(
        task,
        max_actions=max_actions,
        stop_mm2=stop_mm2,
        calibration_file=calibration_file,
        layout=layout,
    ) as demo:
        for seed in seeds:
            rec = demo.record(out_dir / f"{prefix}_{int(seed):03d}.mkv", seed=int(seed))
            if verbose:
                m = rec.demonstration.metadata
                files = ", ".join(str(f) for f in rec.demonstration.files)
                print(
                    f"{files}: {rec.truth.shape[0]} actions, {m.num_frames} "
                    f"stereo pairs, final error {rec.final_error_mm2:.2f} mm^2, "
                    f"{rec.seconds:.1f} s"
                )
            recordings.append(rec)
    return recordings
