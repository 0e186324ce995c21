#!/usr/bin/env bash
# The CUDA tests, on a machine with a GPU: one command that fails unless every one of them ran
# and passed. Elsewhere they skip (no device), so this is the only place they are checked.
#
#   bash tests/device_check.sh            # from any folder; PYTHON=... picks the interpreter
#
# Exit status: 0 every cuda-marked test passed; 1 a test failed, errored or was skipped, or
# none was selected; 2 torch sees no CUDA device (nothing was checked).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" MUJOCO_GL="${MUJOCO_GL:-egl}"
python="${PYTHON:-python}"

if ! "$python" -c 'import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)'; then
    echo "device_check: FAIL: torch sees no CUDA device (torch.cuda.is_available() is False)," \
        "so the cuda tests would only skip; run this on a machine with a GPU" >&2
    exit 2
fi
"$python" -c 'import torch; print("device_check:", torch.cuda.get_device_name(0),
    "| torch", torch.__version__, "| CUDA", torch.version.cuda)'

report="$(mktemp -d)"
trap 'rm -rf "$report"' EXIT
status=0
"$python" -m pytest -q -m cuda -rs -p no:cacheprovider --junitxml="$report/cuda.xml" tests \
    || status=$?

"$python" - "$report/cuda.xml" "$status" <<'PY'
import sys
import xml.etree.ElementTree as ET

path, status = sys.argv[1], int(sys.argv[2])
try:
    suites = ET.parse(path).getroot()
except (OSError, ET.ParseError) as exc:
    sys.exit(f"device_check: FAIL: no pytest report ({exc}); pytest exit status {status}")
suites = suites.iter("testsuite") if suites.tag == "testsuites" else [suites]
count = {k: 0 for k in ("tests", "failures", "errors", "skipped")}
for suite in suites:
    for k in count:
        count[k] += int(suite.get(k, 0))
passed = count["tests"] - count["failures"] - count["errors"] - count["skipped"]
print(
    f"device_check: {count['tests']} cuda tests: {passed} passed, {count['failures']} failed, "
    f"{count['errors']} errors, {count['skipped']} skipped (pytest exit status {status})"
)
if count["tests"] == 0 or passed != count["tests"] or status != 0:
    sys.exit("device_check: FAIL: every cuda test must run and pass (a skip counts as a failure)")
print("device_check: OK")
PY
