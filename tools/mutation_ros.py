"""Second mutation pass for ``tissuerl/hardware/ros/link.py``: its mutants against the ROS tests.

mutmut forks one worker per mutant from a process that ran the tests once, and rospy's node
does not survive that, so the tests that need a rosmaster and the fake Raven (``*_ros.py``) are
not in mutmut's selection. This script runs them instead, one subprocess per mutant, from
inside mutmut's ``mutants/`` copy with ``MUTANT_UNDER_TEST=<name>`` (mutmut's trampolines read
it at import and run that mutant in place of the function).

ROS tests are timing-sensitive on a loaded machine, so a mutant counts as killed only when it
fails twice: the whole selection first (``-x``, stopping at the first failure), then the test
that failed, alone. A mutant whose failure does not repeat is reported ``flaky`` and not
counted. The unmutated code runs first; if it fails three times, nothing is judged.

Usage (from the repository root, after ``mutmut run "tissuerl.hardware.ros.link*"`` has built
``mutants/``; no ``PYTHONPATH``)::

    python tools/mutation_ros.py                      # every link mutant mutmut did not kill
    python tools/mutation_ros.py NAME [NAME ...]      # just these
    python tools/mutation_ros.py --out results.jsonl  # one JSON line per mutant (default
                                                      # mutants/mutation_ros.jsonl)
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "mutants"
MODULE = "tissuerl.hardware.ros.link"
SOURCE = MUTANTS / "tissuerl" / "hardware" / "ros" / "link.py"
ROBOT = "tests/hardware/test_robot_ros.py"
# The fastest ROS tests that reach connect, close, ensure_node and the sender on a real master,
# fastest and most telling first (-x stops at the first failure).
TESTS = [
    f"{ROBOT}::test_no_robot_is_a_bounded_connection_error",
    f"{ROBOT}::test_an_unreachable_master_is_a_connection_error",
    f"{ROBOT}::test_a_robot_that_sends_no_state_is_a_bounded_connection_error",
    f"{ROBOT}::test_nobody_listening_for_motion_is_a_bounded_connection_error",
    f"{ROBOT}::test_the_link_takes_the_newest_state_and_close_leaves_nothing_behind",
    f"{ROBOT}::test_connect_follows_state_in_microns",
    f"{ROBOT}::test_wrong_message_version_is_reported_not_hung",
    f"{ROBOT}::test_a_script_that_never_closes_still_exits_and_nodes_do_not_clash",
    f"{ROBOT}::test_ctrl_c_stops_motion_and_exits_cleanly",
    f"{ROBOT}::test_heartbeats_keep_the_robot_engaged",
    "tests/hardware/test_guards_ros.py::"
    "test_motion_commanded_in_a_hold_never_reaches_the_robot_after_it",
]
TIMEOUT_S = 600


def not_killed_by_mutmut() -> list[str]:
    """Link mutants that ``mutmut results`` lists (survived, no tests, ...), timeouts left out."""
    out = subprocess.run(
        ["mutmut", "results"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    names = []
    for line in out.splitlines():
        name, _, status = line.strip().rpartition(": ")
        if name.startswith(MODULE + ".") and status not in ("killed", "timeout"):
            names.append(name)
    return names


def run(mutant: str, tests: list[str]) -> tuple[str, list[str], str]:
    """Run ``tests`` against ``mutant`` ("" for none): (outcome, failed test ids, last lines)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MUTANT_UNDER_TEST"] = mutant
    cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-rfE", *tests]
    try:
        proc = subprocess.run(
            ["nice", "-n", "19", *cmd],
            cwd=MUTANTS,
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return "timeout", [], ""
    text = proc.stdout + proc.stderr
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+::\S+)", text, flags=re.M)
    tail = "\n".join([line for line in text.splitlines() if line.startswith("E ")][:3])
    if proc.returncode == 0:
        return "passed", [], ""
    return "failed", failed, tail or text[-500:]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mutants", nargs="*", help="mutant names (default: mutmut's not killed)")
    parser.add_argument("--out", type=Path, default=MUTANTS / "mutation_ros.jsonl")
    args = parser.parse_args()
    if not SOURCE.exists():
        sys.exit(f"{SOURCE} missing: run mutmut on {MODULE}* first")
    for path in {t.partition("::")[0] for t in TESTS}:
        if (MUTANTS / path).read_text() != (ROOT / path).read_text():
            sys.exit(f"mutants/{path} is older than {path}: run mutmut again to copy the tests")
    source = SOURCE.read_text()
    names = args.mutants or not_killed_by_mutmut()
    for name in names:  # a misspelt name would silently run the original code
        if f"def {name.rpartition('.')[2]}(" not in source:
            sys.exit(f"no mutant {name} in {SOURCE}")
    for attempt in range(1, 4):  # a loaded machine can fail a ROS test by chance
        outcome, failed, tail = run("", TESTS)
        if outcome == "passed":
            break
        print(f"the unmutated code failed ({attempt}/3): {failed}\n{tail}", flush=True)
    else:
        sys.exit(f"the unmutated code does not pass ({outcome}): {failed}\n{tail}")
    counts: dict[str, int] = {}
    with args.out.open("w") as out:
        for i, name in enumerate(names, 1):
            t0 = time.monotonic()
            outcome, failed, tail = run(name, TESTS)
            if outcome == "failed":
                again, _, _ = run(name, failed[:1] or TESTS)
                status = "killed" if again in ("failed", "timeout") else "flaky"
            elif outcome == "timeout":
                again, _, _ = run(name, TESTS)
                status = "killed (timeout)" if again == "timeout" else "flaky"
            else:
                status = "survived"
            counts[status] = counts.get(status, 0) + 1
            record = {"mutant": name, "status": status, "failed": failed, "error": tail}
            out.write(json.dumps(record) + "\n")
            out.flush()
            took = time.monotonic() - t0
            print(
                f"[{i}/{len(names)}] {status:16s} {took:5.0f} s  {name}  {failed[:1]}", flush=True
            )
    print(" ".join(f"{k}: {v}" for k, v in sorted(counts.items())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
