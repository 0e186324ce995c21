"""Every planner on every device: the CPU here, and CUDA where one exists (skipped without)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tissuerl.models import TissueDynamics, TissueDynamicsEnsemble
from tissuerl.planners import CEM, GaussianCEM, JacobianServo, RandomShooting

DEVICES = [
    "cpu",
    pytest.param(
        "cuda",
        marks=[
            pytest.mark.cuda,
            pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device"),
        ],
    ),
]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("kind", ["rs", "rs_ensemble", "cem", "gcem", "servo"])
def test_planner_runs_on_device(kind, device, scene):
    model = TissueDynamics(seed=0)
    ws = scene["workspace"]
    planner = {
        "rs": lambda: RandomShooting(
            model, num_candidates=4000, horizon=5, workspace_px=ws, seed=0
        ),
        "rs_ensemble": lambda: RandomShooting(
            TissueDynamicsEnsemble(3, seed=0), num_candidates=1000, workspace_px=ws, seed=0
        ),
        "cem": lambda: CEM(model, num_candidates=300, workspace_px=ws, seed=0),
        "gcem": lambda: GaussianCEM(model, num_candidates=300, workspace_px=ws, seed=0),
        "servo": lambda: JacobianServo(workspace_px=ws),
    }[kind]().to(device)
    td = TensorDict(
        tissue_px=scene["tissue"], robot_px=scene["robot"], target_px=scene["tissue"] + 6.0
    )
    out = planner(td.expand(3).clone().to(device))
    assert out["action"].device.type == device and out["action"].shape == (3, 2, 2)
    if kind != "servo":
        assert planner.last_plan.device.type == device
        # Same seed, same plan on the device too.
        again = planner
        again.manual_seed(0)
        first = again(td.expand(3).clone().to(device))["action"].clone()
        again.manual_seed(0)
        torch.testing.assert_close(again(td.expand(3).clone().to(device))["action"], first)
