"""Command-line options of the ROS backend, for the example scripts.

Not a library module: a script next to this file imports it as a sibling (Python puts the
script's folder on ``sys.path``), adds the options to its parser and turns the parsed flags into
the library's :class:`tissuerl.hardware.env.RosBackendConfig`, whose defaults it shows::

    from ros_options import add_ros_arguments, ros_config

    parser = argparse.ArgumentParser()
    add_ros_arguments(parser)
    args = parser.parse_args()
    if args.dry_run:
        raise SystemExit(run_dry(ros_config(args)))
    env = make_ros_env(ros_config(args))
    paths = record_ros_demos(env, "demos", steps=args.demo_steps)

Examples:
    >>> parser = argparse.ArgumentParser()
    >>> _ = add_ros_arguments(parser)
    >>> ros_config(parser.parse_args(["--state-version", "2016"])).state_version
    '2016'
"""

from __future__ import annotations

import argparse

from tissuerl.hardware.env.config import RosBackendConfig, parse_workspace
from tissuerl.hardware.ros.messages import STATE_VERSIONS

__all__ = ["add_ros_arguments", "ros_config"]

_D = RosBackendConfig  # defaults come from the dataclass: one source of truth


def add_ros_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``--backend ros`` options (master, topics, message version, workspace, dry run).

    Besides :class:`RosBackendConfig`'s fields: ``--demo-steps`` (the ``steps`` of
    ``record_ros_demos``) and ``--dry-run`` (call ``run_dry`` instead of running).
    """
    g = parser.add_argument_group("ROS backend (--backend ros: a Raven II/IV or the fake node)")
    g.add_argument(
        "--ros-master-uri",
        default=_D.master_uri,
        help="ROS master, e.g. http://raven:11311 (default: $ROS_MASTER_URI)",
    )
    g.add_argument("--state-topic", default=_D.state_topic, help="raven_state topic")
    g.add_argument("--automove-topic", default=_D.automove_topic, help="raven_automove topic")
    g.add_argument("--image-topic", default=_D.image_topic, help="sensor_msgs/Image topic")
    g.add_argument(
        "--left-image-topic",
        default=_D.left_image_topic,
        help="a 3-D task's stereo camera: the left view (paired with the right by stamp)",
    )
    g.add_argument(
        "--right-image-topic", default=_D.right_image_topic, help="the stereo camera's right view"
    )
    g.add_argument(
        "--stereo-calibration",
        default=_D.stereo_calibration,
        metavar="FILE",
        help="a 3-D task's StereoCalibration JSON (cv2.stereoCalibrate's result); default: the "
        "task's own simulated stereo camera, which the fake Raven renders",
    )
    g.add_argument(
        "--state-version",
        choices=sorted(STATE_VERSIONS),
        default=_D.state_version,
        help="raven_state message: 'current', or '2016' for robots on code before Sept. 2016",
    )
    g.add_argument(
        "--marker-topic",
        default=_D.marker_topic,
        help="ground-truth markers (the fake node's /fake_raven/markers), used only to label "
        "the first frame; default: wrists left to right, tissue points in raster order",
    )
    g.add_argument(
        "--workspace",
        default=None,
        help="wrist squares 'u0,v0,u1,v1;...' in pixels, one per arm (default: a square of "
        "--workspace-half-px around each wrist's start)",
    )
    g.add_argument("--workspace-half-px", type=float, default=_D.workspace_half_px, help="px")
    g.add_argument(
        "--demo-steps",
        type=int,
        default=70,
        help="control periods per robot demonstration (3 x 70 transitions pass the 200 of "
        "warm-up, so the model also learns online from the first MPC action)",
    )
    g.add_argument(
        "--connect-timeout",
        type=float,
        default=_D.connect_timeout_s,
        help="bound on each connection wait, s",
    )
    g.add_argument(
        "--dry-run",
        action="store_true",
        help="connect, check message md5s, run level and tracking; move nothing, then exit",
    )
    return parser


def ros_config(args: argparse.Namespace) -> RosBackendConfig:
    """The :class:`RosBackendConfig` of parsed :func:`add_ros_arguments` options.

    ``from_pixels`` is off when the script has a ``--no-video`` flag and it is set.

    Raises:
        SystemExit: for a malformed ``--workspace``.
    """
    try:
        workspace = parse_workspace(args.workspace) if args.workspace else None
    except ValueError as exc:
        raise SystemExit(f"--{exc}") from exc
    return RosBackendConfig(
        master_uri=args.ros_master_uri,
        state_topic=args.state_topic,
        automove_topic=args.automove_topic,
        image_topic=args.image_topic,
        left_image_topic=args.left_image_topic,
        right_image_topic=args.right_image_topic,
        stereo_calibration=args.stereo_calibration,
        state_version=args.state_version,
        marker_topic=args.marker_topic,
        workspace_px=workspace,
        workspace_half_px=args.workspace_half_px,
        connect_timeout_s=args.connect_timeout,
        from_pixels=not getattr(args, "no_video", False),
    )
