"""The ``CI=true`` hook of ``tests/conftest.py``: missing ROS fails a CI run, never skips it.

Each case runs a small pytest session (``pytester``) with the hooks of our conftest loaded
from the file itself, so what is tested is the hook CI runs.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

CONFTEST = Path(__file__).resolve().parent / "conftest.py"

ROS_TESTS = """
import pytest

@pytest.mark.ros
def test_needs_a_master():
    pytest.skip("needs Debian's ROS 1 packages (python3-rospy, python3-rosmaster)")

@pytest.fixture
def master():
    pytest.skip("needs Debian's ROS 1 packages (python3-rospy, python3-rosmaster)")

@pytest.mark.ros
def test_needs_the_fixture(master):
    pass

def test_unmarked_but_missing_rospy():
    pytest.importorskip("rospy_that_is_not_installed_here", reason="rospy missing")

def test_other_skip():
    pytest.skip("needs a CUDA device")

@pytest.mark.ros
@pytest.mark.xfail(reason="known", run=False)
def test_xfail_is_left_alone():
    pass

@pytest.mark.ros
def test_passes():
    pass
"""


@pytest.fixture
def session(pytester: pytest.Pytester) -> pytest.Pytester:
    pytester.makeini("[pytest]\nmarkers =\n    ros: needs ROS\n")
    pytester.makeconftest(
        f"""
import importlib.util

_spec = importlib.util.spec_from_file_location("tissuerl_tests_conftest", {str(CONFTEST)!r})
_ours = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_ours)
pytest_runtest_makereport = _ours.pytest_runtest_makereport
pytest_make_collect_report = _ours.pytest_make_collect_report
"""
    )
    pytester.makepyfile(test_ros=ROS_TESTS)
    pytester.makepyfile(
        test_msgs="""
import pytest
pytest.importorskip("genpy_not_here", reason="needs Debian's python3-genpy")

def test_md5():
    pass
""",
        test_plain="""
import pytest
pytest.importorskip("module_that_does_not_exist")

def test_x():
    pass
""",
    )
    return pytester


def test_missing_ros_fails_the_run_under_ci(session, monkeypatch):
    """With ``CI=true`` a ROS test skipped for want of ROS fails (an error in a fixture).

    Without the hook, a CI venv that lost Debian's site-packages skips all ~50 ROS tests and
    the run stays green: nobody notices the robot tests stopped running.
    """
    monkeypatch.setenv("CI", "true")
    result = session.runpytest("-rA", "test_ros.py", "test_plain.py")
    result.assert_outcomes(passed=1, failed=2, skipped=2, xfailed=1, errors=1)
    assert result.ret != 0
    result.stdout.fnmatch_lines(
        [
            "*ERROR test_ros.py::test_needs_the_fixture*",
            "*FAILED test_ros.py::test_needs_a_master*",
            "*FAILED test_ros.py::test_unmarked_but_missing_rospy*",
        ]
    )
    assert "CI=true: the ROS test test_ros.py::test_needs_the_fixture" in result.stdout.str()
    # Skips for other reasons stay skips, at run time and at collection.
    result.stdout.fnmatch_lines(["*SKIPPED*needs a CUDA device*"])
    result.stdout.fnmatch_lines(["*SKIPPED*test_plain.py*module_that_does_not_exist*"])


def test_a_module_skipped_for_want_of_ros_is_a_collection_error_under_ci(session, monkeypatch):
    """``importorskip("genpy")`` at module level skips the whole file: under CI it errors."""
    monkeypatch.setenv("CI", "true")
    result = session.runpytest("test_msgs.py")
    result.assert_outcomes(errors=1)
    assert result.ret != 0
    result.stdout.fnmatch_lines(["*CI=true: the ROS test module test_msgs.py*python3-genpy*"])


@pytest.mark.parametrize("value", [None, "false", "1"])
def test_outside_ci_missing_ros_skips(session, monkeypatch, value):
    """On a workstation without ROS the ROS tests skip (only ``CI=true`` turns them red)."""
    if value is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", value)
    result = session.runpytest()
    result.assert_outcomes(passed=1, skipped=6, xfailed=1)
    assert result.ret == 0
