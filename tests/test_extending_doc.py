"""docs/extending.md works as written: its planner and task register and run, and the main
example picks them up through ``--import``."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "extending.md"


def blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_planner_and_task_of_the_guide_register_and_run(tmp_path) -> None:
    """A guide whose code no longer runs sends every new user into a traceback."""
    from tissuerl.envs import KinematicEnv, TissueEnv
    from tissuerl.planners import list_planners, make_planner, planner_entry
    from tissuerl.training import control

    planner_code, task_code = blocks()[:2]
    namespace: dict = {}
    exec(compile(planner_code, str(DOC), "exec"), namespace)  # noqa: S102 - our own doc
    assert "greedy" in list_planners() and not planner_entry("greedy").uses_model
    env = KinematicEnv(seed=0)
    planner = make_planner("greedy", None, workspace_px=env.workspace_px)
    target = torch.tensor(env.config.tissue_rest_px) + 6.0  # every point 6 px down-right
    result = control(env, planner, max_actions=20, target_px=target)
    assert float(result.errors[-1]) < 0.5 * float(result.errors[0]), "greedy reduces the error"
    exec(compile(task_code, str(DOC), "exec"), namespace)  # noqa: S102
    soft = namespace["env"]
    try:
        assert isinstance(soft, TissueEnv) and soft.obs_source == "vision"
        assert soft.config.workspace_half_px == 60.0 and soft.config.scene.stiffness == 5.0
    finally:
        soft.close()


def test_main_example_selects_what_an_imported_module_registers(tmp_path) -> None:
    """``--import MODULE`` makes a user's own task and planner choices of the main example."""
    (tmp_path / "my_plugin.py").write_text(
        blocks()[0]
        + "\nimport tissuerl\nfrom tissuerl.envs import KinematicConfig, KinematicEnv\n"
        + "tissuerl.register_task('toy', config=KinematicConfig(), env=KinematicEnv)\n"
    )
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]))
    args = ["--import", "my_plugin", "--task", "toy", "--planner", "greedy", "--obs", "state",
            "--no-video", "--no-progress", "--max-actions", "5", "--out", str(out)]  # fmt: skip
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "mbrl_raven.py"), *args],
        capture_output=True, text=True, timeout=300, env=env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["task"] == "toy" and summary["planner"] == "greedy"
    assert summary["final_error_px2"] < summary["initial_error_px2"]
