"""ROS fixtures: a real rosmaster on a free loopback port, the fake Raven as a subprocess.

Every process started here runs in its own process group and is killed (SIGTERM, then SIGKILL)
at teardown, also when a test fails, so nothing is left running.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kill_group(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout_s)


def _rospy_available() -> bool:
    try:
        import rospy  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.fixture(scope="session")
def ros_master(tmp_path_factory: pytest.TempPathFactory):
    """A rosmaster on 127.0.0.1 for the whole session; yields its URI and sets the environment.

    Each pytest-xdist worker is a session of its own, so two workers run two masters on two
    free ports, each with its own fake Ravens (all named ``r2_control``) that never meet."""
    if not _rospy_available():
        pytest.skip("needs Debian's ROS 1 packages (python3-rospy, python3-rosmaster)")
    home = tmp_path_factory.mktemp("ros_home")
    port = _free_port()
    uri = f"http://127.0.0.1:{port}"
    env_update = {
        "ROS_MASTER_URI": uri,
        "ROS_IP": "127.0.0.1",
        "ROS_HOME": str(home),
        "ROS_LOG_DIR": str(home / "log"),
    }
    saved = {k: os.environ.get(k) for k in env_update}
    os.environ.update(env_update)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import rosmaster; rosmaster.rosmaster_main()",
            "--core",
            "-p",
            str(port),
        ],
        stdout=subprocess.DEVNULL,
        stderr=open(home / "rosmaster.err", "w"),  # noqa: SIM115
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 15.0
        while True:
            try:
                xmlrpc.client.ServerProxy(uri).getPid("/probe")
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(
                        f"rosmaster did not start: {(home / 'rosmaster.err').read_text()}"
                    ) from None
                time.sleep(0.05)
        yield uri
    finally:
        _kill_group(proc)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="session")
def ros_node(ros_master: str) -> str:
    """This test process's one ROS node (rospy allows a single ``init_node`` per process)."""
    from tissuerl.hardware.ros.link import ensure_node

    ensure_node("tissuerl_test")
    return ros_master


class FakeRavenProcess:
    """A running ``python -m tissuerl.hardware.fake`` with its JSONL log."""

    def __init__(self, proc: subprocess.Popen, log: Path, fault_pub) -> None:  # noqa: ANN001
        self.proc = proc
        self.log = log
        self._fault_pub = fault_pub

    def records(self) -> list[dict]:
        """Every line the node has logged so far."""
        lines = self.log.read_text().splitlines() if self.log.exists() else []
        out = []
        for line in lines:
            with contextlib.suppress(json.JSONDecodeError):  # a line being written
                out.append(json.loads(line))
        return out

    def commands(self, kinds: tuple[str, ...] = ("applied", "discarded")) -> list[dict]:
        """Logged commands of the given kinds."""
        return [r for r in self.records() if r.get("kind") in kinds]

    def fault(self, **fault: object) -> float:
        """Inject a fault (see ``tissuerl.hardware.fake.node``); returns when the node logged it.

        Returns:
            The node's wall time of the fault, seconds.
        """
        from std_msgs.msg import String

        n_before = len([r for r in self.records() if r.get("event") == "fault"])
        self._fault_pub.publish(String(data=json.dumps(fault)))
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            faults = [r for r in self.records() if r.get("event") == "fault"]
            if len(faults) > n_before:
                return faults[-1]["t"]
            time.sleep(0.01)
        raise TimeoutError(f"fake Raven did not acknowledge fault {fault}")


@pytest.fixture
def start_fake_raven(ros_node: str, tmp_path: Path):
    """Factory: start the fake Raven with extra CLI arguments; all are killed at teardown."""
    import rospy
    from std_msgs.msg import String

    started: list[subprocess.Popen] = []
    fault_pub = rospy.Publisher("/fake_raven/fault", String, queue_size=10)

    def start(*args: str, wait: bool = True, timeout_s: float = 30.0) -> FakeRavenProcess:
        log = tmp_path / f"fake_raven_{len(started)}.jsonl"
        err = open(tmp_path / f"fake_raven_{len(started)}.err", "w")  # noqa: SIM115
        proc = subprocess.Popen(
            [sys.executable, "-m", "tissuerl.hardware.fake", "--log", str(log), *args],
            cwd=ROOT,
            stdout=err,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        started.append(proc)
        fake = FakeRavenProcess(proc, log, fault_pub)
        if wait:
            deadline = time.monotonic() + timeout_s
            while (
                not (log.exists() and log.stat().st_size > 0)
                or fault_pub.get_num_connections() == 0
            ):
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"fake Raven did not start: {Path(err.name).read_text()}")
                time.sleep(0.02)
        return fake

    try:
        yield start
    finally:
        for proc in started:
            _kill_group(proc)
        fault_pub.unregister()


# Each arm's image square around the fake Raven's home wrists, pixels.
WORKSPACE_PX = (((182.0, 260.0), (262.0, 340.0)), ((382.0, 260.0), (462.0, 340.0)))


@pytest.fixture
def fake_raven_env(start_fake_raven):
    """``with fake_raven_env(target_offset_px, from_pixels=...) as (env, fake, truth)``: a
    RavenEnv on a fresh fake Raven with the link's image squares, the tracker labelled from
    the fake's ground truth, the target the tissue's start plus ``target_offset_px``."""
    vision = pytest.importorskip("tissuerl.vision")
    from tissuerl.hardware.control.safety import SafetyLimits
    from tissuerl.hardware.env.raven_env import RavenEnv, RavenEnvConfig
    from tissuerl.hardware.ros.camera import MarkerTopicSource, RosImageSource
    from tissuerl.hardware.ros.link import RavenLink

    @contextlib.contextmanager
    def make(target_offset_px, *, from_pixels: bool = False):
        fake = start_fake_raven()
        with RosImageSource() as camera, MarkerTopicSource() as truth:
            start = truth.markers(timeout_s=5.0)
            tracker = vision.MarkerTracker()
            tracker.reset(expected={"robot": start[:2], "tissue": start[2:]})
            # 0.25 s stale limit: a shared 2-core CI box stalls the fake's 1 kHz loop > 50 ms
            limits = SafetyLimits(
                workspace_px=WORKSPACE_PX, state_timeout_s=0.25, tracking_timeout_s=0.5
            )
            with RavenLink(limits=limits) as link:
                env = RavenEnv(
                    link,
                    camera,
                    tracker,
                    target_px=start[2:] + target_offset_px,
                    config=RavenEnvConfig(control_period=0.5),
                    from_pixels=from_pixels,
                )
                yield env, fake, truth

    return make
