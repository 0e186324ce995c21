"""Deprecated: the ROS backend's command line as the library had it before 0.2.

The options now live in ``examples/ros_options.py`` (``add_ros_arguments`` and
``ros_config(args) -> RosBackendConfig``); the library takes a :class:`RosBackendConfig`.
This module keeps ``tissuerl.hardware.backend.add_ros_arguments`` and an
``argparse.Namespace`` passed to ``make_ros_env``/``run_dry`` working for one release.
"""

from __future__ import annotations

import argparse
import warnings

from tissuerl.hardware.env.config import RosBackendConfig, parse_workspace
from tissuerl.hardware.ros.messages import STATE_VERSIONS

__all__ = ["add_ros_arguments", "config_from_namespace"]

_D = RosBackendConfig  # the defaults, read from the dataclass


def add_ros_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Deprecated: use ``add_ros_arguments`` of ``examples/ros_options.py``."""
    warnings.warn(
        "tissuerl.hardware.backend.add_ros_arguments is deprecated: copy examples/ros_options.py "
        "(add_ros_arguments, ros_config) into your script and pass a RosBackendConfig",
        DeprecationWarning,
        stacklevel=2,
    )
    g = parser.add_argument_group("ROS backend (--backend ros: a Raven II/IV or the fake node)")
    g.add_argument("--ros-master-uri", default=None, help="default: $ROS_MASTER_URI")
    g.add_argument("--state-topic", default=_D.state_topic)
    g.add_argument("--automove-topic", default=_D.automove_topic)
    g.add_argument("--image-topic", default=_D.image_topic)
    g.add_argument("--state-version", choices=sorted(STATE_VERSIONS), default=_D.state_version)
    g.add_argument("--marker-topic", default=None)
    g.add_argument("--workspace", default=None, help="'u0,v0,u1,v1;...' pixels, one per arm")
    g.add_argument("--workspace-half-px", type=float, default=_D.workspace_half_px)
    g.add_argument("--demo-steps", type=int, default=70, help="control periods per demo")
    g.add_argument("--connect-timeout", type=float, default=_D.connect_timeout_s, help="s")
    g.add_argument("--dry-run", action="store_true", help="check only; move nothing")
    return parser


def config_from_namespace(args: argparse.Namespace) -> RosBackendConfig:
    """Deprecated: a :class:`RosBackendConfig` from the old options (plus ``no_video``)."""
    warnings.warn(
        "passing an argparse.Namespace to make_ros_env/run_dry is deprecated: pass a "
        "RosBackendConfig (examples/ros_options.py: ros_config(args))",
        DeprecationWarning,
        stacklevel=4,
    )
    return RosBackendConfig(
        master_uri=args.ros_master_uri,
        state_topic=args.state_topic,
        automove_topic=args.automove_topic,
        image_topic=args.image_topic,
        state_version=args.state_version,
        marker_topic=args.marker_topic,
        workspace_px=parse_workspace(args.workspace) if args.workspace else None,
        workspace_half_px=args.workspace_half_px,
        connect_timeout_s=args.connect_timeout,
        from_pixels=not getattr(args, "no_video", False),
    )
