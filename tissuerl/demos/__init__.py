"""Demonstrations: recorded as lossless video plus a JSON sidecar, loaded from the video alone.

The paper's learning from demonstration: experts teleoperate, the camera view is recorded, and
the learner sees only the video. Here:

- :class:`TeleopSession` drives both simulated arms from the keyboard in a live window while
  recording; :class:`ScriptedDemonstrator` and :func:`record_scripted_demos` do the same
  without a person (an operator-like Jacobian controller on the true simulator);
  :func:`record_servo_demos` puts the Jacobian servo's transitions on a task without a video
  demonstrator yet (the 3-D task) straight into a buffer.
- :class:`DemoRecorder` / :func:`record_source` record any frame source; a demonstration is a
  FFV1 ``.mkv`` (bit-exact pixels) and a ``.mkv.json`` sidecar (:class:`DemoMetadata`).
- :func:`load_demonstrations` tracks every frame, samples one per control period and
  extends a torchrl replay buffer with transitions (``tissue_px``, ``robot_px``, ``action``
  = wrist displacement, ``("next", ...)``), dropping and counting those that touch an
  occluded or possibly swapped marker; ROS 1 bags (:class:`BagDemonstration`) load the same.
- :func:`demo_homography`: for demonstrations recorded by another camera, the homography of
  the tissue plane into this camera's images (``load_demonstrations(..., homography=H)``).
- Stereo demonstrations of the 3-D task: :func:`record_stereo_demos` /
  :class:`StereoDemonstrator` record both views side by side in one FFV1 video
  (:func:`join_views`) or, with ``layout="two_files"``, one FFV1 video per view, with a
  sidecar naming the stereo calibration (:class:`StereoInfo`) and, in two files, both views'
  files; :class:`StereoRecorder` records any camera's pairs so, and
  :class:`StereoDemonstration` reads either layout back as verified ``(left, right)`` pairs;
  :func:`load_stereo_demonstrations` tracks them in 3-D and stores camera-frame transitions
  (``tissue_mm``, ``robot_mm``, ``action`` in mm) in a ``MixedReplayBuffer(frame=CAMERA)``.

Names load from their submodules on first use, so ``import tissuerl.demos`` stays light and
loading demonstrations does not build a simulator or open a window.

Examples:
    >>> from tissuerl.demos import record_scripted_demos, load_demonstrations  # doctest: +SKIP
    >>> paths = record_scripted_demos("demos", num_demos=3, seed=0)  # doctest: +SKIP
    >>> summary = load_demonstrations(paths, buffer)  # doctest: +SKIP
"""

from __future__ import annotations

from tissuerl._lazy import lazy_exports

__all__ = [
    "BagDemonstration",
    "DemoError",
    "DemoMetadata",
    "DemoRecorder",
    "DemoSummary",
    "Demonstration",
    "FileSummary",
    "KeyMap",
    "NoDisplayError",
    "ScriptedConfig",
    "ScriptedDemonstrator",
    "ScriptedOperator",
    "ScriptedRecording",
    "SimCamera",
    "SimDriver",
    "StereoDemonstration",
    "StereoDemonstrator",
    "StereoInfo",
    "StereoRecorder",
    "StereoRecording",
    "TeleopSession",
    "UnverifiedDemoWarning",
    "demo_homography",
    "demo_to_bag",
    "error_over_time",
    "frame_checksum",
    "homography_error",
    "join_views",
    "load_demonstrations",
    "load_stereo_demonstrations",
    "plot_error",
    "record_scripted_demos",
    "record_servo_demos",
    "record_source",
    "record_stereo_demos",
    "sidecar_path",
    "split_views",
    "spread_goals",
    "write_bag",
    "write_sidecar_for_bag",
]

_WHERE = {
    "BagDemonstration": "rosbag",
    "DemoError": "metadata",
    "DemoMetadata": "metadata",
    "DemoRecorder": "video",
    "DemoSummary": "loading",
    "Demonstration": "video",
    "FileSummary": "loading",
    "KeyMap": "teleop",
    "NoDisplayError": "teleop",
    "ScriptedConfig": "operator",
    "ScriptedDemonstrator": "scripted",
    "ScriptedOperator": "operator",
    "ScriptedRecording": "scripted",
    "SimCamera": "simdrive",
    "SimDriver": "simdrive",
    "StereoDemonstration": "stereo_video",
    "StereoDemonstrator": "stereo",
    "StereoInfo": "views",
    "StereoRecorder": "stereo_video",
    "StereoRecording": "stereo",
    "TeleopSession": "teleop",
    "UnverifiedDemoWarning": "metadata",
    "frame_checksum": "metadata",
    "demo_homography": "reframe",
    "demo_to_bag": "rosbag",
    "error_over_time": "inspect",
    "homography_error": "reframe",
    "join_views": "views",
    "load_demonstrations": "loading",
    "load_stereo_demonstrations": "stereo_loading",
    "plot_error": "inspect",
    "record_scripted_demos": "scripted",
    "record_servo_demos": "servo",
    "record_source": "video",
    "record_stereo_demos": "stereo",
    "sidecar_path": "metadata",
    "split_views": "views",
    "spread_goals": "operator",
    "write_bag": "rosbag",
    "write_sidecar_for_bag": "rosbag",
}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, __all__)
