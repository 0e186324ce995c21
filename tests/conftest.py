"""Shared test settings and fixtures: headless rendering, small thread pools on this 2-core
machine, scripted demonstrations recorded once per test session, under ``CI=true`` ROS tests
that fail instead of skipping when ROS is missing, and, on pytest-xdist workers, the longest
test files first (``file_durations.json``)."""

from __future__ import annotations

import collections
import json
import os
import re
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(1)

#: Python modules of Debian's ROS 1 packages that the ROS tests import or skip without.
ROS_MODULES = (
    "rospy",
    "rosmaster",
    "rosgraph",
    "roslib",
    "rosbag",
    "genpy",
    "genmsg",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "cv_bridge",
)
# A module name in a skip reason, also as its Debian package spells it (python3-sensor-msgs).
_ROS_REASON = re.compile(
    r"\bROS\b|(?<![A-Za-z0-9])(?:"
    + "|".join(name.replace("_", "[-_]") for name in ROS_MODULES)
    + r")(?![A-Za-z0-9])"
)


#: Seconds of test time per test file, measured (``--store-file-durations``): the order in
#: which pytest-xdist hands files to its workers.
FILE_DURATIONS = Path(__file__).with_name("file_durations.json")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--store-file-durations",
        action="store_true",
        help=f"write each test file's summed test time into {FILE_DURATIONS.name} at the end",
    )


def pytest_configure(config: pytest.Config) -> None:
    """Under ``--dist loadfile`` xdist hands out files by number of tests, most first (its
    ``--loadscope-reorder`` default), which puts the one-test files, our longest (a Ray
    cluster, the learning checks), last: one worker then runs them while the other idles.
    The files are handed out in collection order instead, which
    :func:`pytest_collection_modifyitems` makes longest first."""
    if getattr(config.option, "dist", "no") in ("loadfile", "loadscope"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """On an xdist worker, the test files longest first (their measured time; files not
    measured keep their place after them), the tests of a file in their order: the longest
    processing time first, so that the two workers finish together."""
    if not os.environ.get("PYTEST_XDIST_WORKER") or not FILE_DURATIONS.exists():
        return
    seconds = json.loads(FILE_DURATIONS.read_text())
    items.sort(key=lambda item: -seconds.get(item.nodeid.split("::")[0], 0.0))


_durations: collections.Counter = collections.Counter()


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller sees every worker's reports
        _durations[report.nodeid.split("::")[0]] += report.duration


def pytest_sessionfinish(session: pytest.Session) -> None:
    if session.config.getoption("store_file_durations") and not os.environ.get(
        "PYTEST_XDIST_WORKER"
    ):
        old = json.loads(FILE_DURATIONS.read_text()) if FILE_DURATIONS.exists() else {}
        old.update({path: round(s, 1) for path, s in _durations.items()})
        FILE_DURATIONS.write_text(json.dumps(dict(sorted(old.items())), indent=1) + "\n")


def _skip_reason(report: pytest.CollectReport | pytest.TestReport) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:  # (path, line, "Skipped: why")
        return str(longrepr[2])
    return str(longrepr)


def _names_ros(reason: str) -> bool:
    """Whether a skip's reason is missing ROS (``python3-sensor-msgs`` names sensor_msgs)."""
    return bool(_ROS_REASON.search(reason))


def _ci() -> bool:
    return os.environ.get("CI") == "true"


def _fail_instead(report, what: str, reason: str) -> None:
    report.outcome = "failed"
    report.longrepr = (
        f"CI=true: {what} would have been skipped ({reason}). In CI a missing ROS must fail "
        "the run, not hide ~50 tests: install Debian's ROS 1 packages (python3-rospy, "
        "python3-rosmaster, python3-genpy, python3-sensor-msgs) into the venv's view "
        "(a venv made with --system-site-packages), or deselect them with -m 'not ros'."
    )


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """Under ``CI=true``, a skip of a ``ros``-marked test (or one for want of ROS) fails."""
    outcome = yield
    report = outcome.get_result()
    if not (_ci() and report.skipped) or hasattr(report, "wasxfail"):
        return
    reason = _skip_reason(report)
    if item.get_closest_marker("ros") is not None or _names_ros(reason):
        _fail_instead(report, f"the ROS test {item.nodeid}", reason)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector):
    """Under ``CI=true``, a test module skipped at import for want of ROS is an error."""
    outcome = yield
    report = outcome.get_result()
    if _ci() and report.skipped:
        reason = _skip_reason(report)
        if _names_ros(reason):
            _fail_instead(report, f"the ROS test module {collector.nodeid}", reason)


@pytest.fixture(scope="session")
def scripted_demos(tmp_path_factory) -> list[Path]:
    """Three scripted demonstrations (seed 0), shared by the training and example tests, and
    recorded once for all pytest-xdist workers (under a file lock in their common temp dir)."""
    from filelock import FileLock

    from tissuerl.demos import record_scripted_demos

    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the workers' basetemps are siblings
    folder = root / "scripted_demos"
    with FileLock(str(root / "scripted_demos.lock")):
        paths = sorted(folder.glob("demo_*.mkv")) if folder.exists() else []
        if len(paths) == 3 and all(Path(f"{p}.json").exists() for p in paths):
            return paths
        return record_scripted_demos(folder, num_demos=3, seed=0)
