"""Shared test settings: headless rendering and small thread pools on this 2-core machine."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

torch.set_num_threads(1)
