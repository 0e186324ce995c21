"""The module paths of ``tissuerl.hardware`` before its split still import, warn and re-export."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

from tissuerl.hardware._moved import MOVED

# (old module, a name it exported, the new module)
CASES = [
    ("servo", "VisualServo", "control.servo"),
    ("safety", "SafetyMonitor", "control.safety"),
    ("safety", "RunLevel", "control.safety"),
    ("messages", "load_raven_messages", "ros.messages"),
    ("messages", "RunLevel", "control.safety"),
    ("graph", "probe_publishers", "ros.graph"),
    ("robot", "RavenLink", "ros.link"),
    ("camera", "RosImageSource", "ros.camera"),
    ("camera", "decode_image", "vision.images"),
    ("dry_run", "DryRunReport", "ros.dry_run"),
    ("fake_raven", "FakeRaven", "fake.node"),
    ("fake_world", "FakeWorld", "fake.kinematic_world"),
    ("sim_world", "SimWorld", "fake.sim_world"),
    ("raven_env", "TrackedCamera", "env.raven_env"),
    ("robot_demos", "record_ros_demos", "env.demos"),
    ("backend", "make_ros_env", "env.backend"),
    ("backend", "RosTaskEnv", "env.backend"),
]


def _fresh_import(name: str):  # noqa: ANN202 - a module
    sys.modules.pop(name, None)
    return importlib.import_module(name)


def test_every_old_path_is_covered() -> None:
    assert {f"tissuerl.hardware.{old}" for old, _, _ in CASES} == set(MOVED)


@pytest.mark.parametrize(("old", "name", "new"), CASES)
def test_old_path_warns_and_gives_the_same_object(old: str, name: str, new: str) -> None:
    pytest.importorskip("torchrl")
    root = "tissuerl." if new.startswith("vision") else "tissuerl.hardware."
    expected = getattr(importlib.import_module(root + new), name)
    with pytest.warns(DeprecationWarning, match=rf"tissuerl\.hardware\.{old} moved to "):
        module = _fresh_import(f"tissuerl.hardware.{old}")
    assert getattr(module, name) is expected
    assert name in dir(module) or name in module.__all__


def test_private_names_are_forwarded_too() -> None:
    from tissuerl.hardware.ros import link

    with pytest.warns(DeprecationWarning):
        old = _fresh_import("tissuerl.hardware.robot")
    assert old._whole is link._whole
    with pytest.raises(AttributeError):
        _ = old.no_such_name


def test_old_backend_keeps_its_argparse_options_deprecated() -> None:
    import argparse

    from tissuerl.hardware.env import RosBackendConfig

    with pytest.warns(DeprecationWarning):
        backend = _fresh_import("tissuerl.hardware.backend")
    parser = argparse.ArgumentParser()
    with pytest.warns(DeprecationWarning, match="examples/ros_options.py"):
        backend.add_ros_arguments(parser)
    args = parser.parse_args(["--state-version", "2016", "--workspace", "1,2,3,4;5,6,7,8"])
    assert args.demo_steps == 70 and not args.dry_run
    from tissuerl.hardware.env._cli import config_from_namespace

    with pytest.warns(DeprecationWarning, match="RosBackendConfig"):
        config = config_from_namespace(args)
    assert config == RosBackendConfig(
        state_version="2016", workspace_px=(((1, 2), (3, 4)), ((5, 6), (7, 8)))
    )


@pytest.mark.parametrize("module", ["tissuerl.hardware.fake", "tissuerl.hardware.fake_raven"])
def test_the_fake_node_runs_from_its_new_and_old_path(module: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "usage: python -m tissuerl.hardware.fake " in proc.stdout
    assert ("moved to tissuerl.hardware.fake.node" in proc.stderr) == module.endswith("raven")
