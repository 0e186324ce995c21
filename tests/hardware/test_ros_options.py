"""The backend's configuration, and ``examples/ros_options.py`` turning flags into it."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
from pathlib import Path

import pytest

from tissuerl.hardware.env import RosBackendConfig, parse_workspace

OPTIONS = Path(__file__).resolve().parents[2] / "examples" / "ros_options.py"


@pytest.fixture(scope="module")
def ros_options():  # noqa: ANN201 - the example module
    spec = importlib.util.spec_from_file_location("ros_options", OPTIONS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def parse(ros_options, argv: list[str]) -> argparse.Namespace:  # noqa: ANN001
    parser = argparse.ArgumentParser()
    ros_options.add_ros_arguments(parser)
    parser.add_argument("--no-video", action="store_true")
    return parser.parse_args(argv)


def test_no_flags_give_the_dataclass_defaults(ros_options) -> None:  # noqa: ANN001
    args = parse(ros_options, [])
    assert ros_options.ros_config(args) == RosBackendConfig()
    assert args.demo_steps == 70 and not args.dry_run


def test_every_flag_reaches_the_config(ros_options) -> None:  # noqa: ANN001
    argv = [
        "--ros-master-uri", "http://raven:11311", "--state-topic", "/s", "--automove-topic", "/a",
        "--image-topic", "/img", "--state-version", "2016", "--marker-topic", "/m",
        "--workspace", "180,230,270,320; 372,231,462,321", "--workspace-half-px", "30",
        "--connect-timeout", "2.5", "--no-video", "--left-image-topic", "/l",
        "--right-image-topic", "/r", "--stereo-calibration", "stereo.json",
    ]  # fmt: skip
    config = ros_options.ros_config(parse(ros_options, argv))
    assert config == RosBackendConfig(
        master_uri="http://raven:11311",
        state_topic="/s",
        automove_topic="/a",
        image_topic="/img",
        left_image_topic="/l",
        right_image_topic="/r",
        stereo_calibration="stereo.json",
        state_version="2016",
        marker_topic="/m",
        workspace_px=(((180, 230), (270, 320)), ((372, 231), (462, 321))),
        workspace_half_px=30.0,
        connect_timeout_s=2.5,
        from_pixels=False,
    )
    assert config.topics.state == "/s" and config.topics.automove == "/a"
    changed = {f.name for f in dataclasses.fields(config)}
    assert all(getattr(config, n) != getattr(RosBackendConfig(), n) for n in changed)
    with pytest.raises(SystemExit, match="u_min,v_min,u_max,v_max"):
        ros_options.ros_config(parse(ros_options, ["--workspace", "1,2,3"]))


def test_config_validates() -> None:
    with pytest.raises(ValueError, match="state_version"):
        RosBackendConfig(state_version="2015")
    with pytest.raises(ValueError, match="min < max"):
        RosBackendConfig(workspace_px=(((10, 10), (5, 20)),))
    with pytest.raises(ValueError, match="positive"):
        RosBackendConfig(connect_timeout_s=0)
    hash(RosBackendConfig(workspace_px=[[[0, 0], [1, 1]]]))  # normalised to tuples: frozen


def test_workspace_text_parses_one_square_per_arm() -> None:
    assert parse_workspace("1,2,3,4") == (((1.0, 2.0), (3.0, 4.0)),)
    with pytest.raises(ValueError, match="2 boxes needed"):
        parse_workspace("1,2,3,4", 2)
