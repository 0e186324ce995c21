"""tissuerl: learning-based MPC for autonomous soft-tissue manipulation.

Importing this package is light: no MuJoCo model, GL context or ROS is loaded until a
backend is used (``tissuerl.envs``, ``tissuerl.hardware``). The task registry is here too:
``tissuerl.make(name, **overrides)``, ``tissuerl.list_tasks()`` and
``tissuerl.register_task(name, config=..., env=...)`` load ``tissuerl.envs`` on first use.

Examples:
    >>> import tissuerl
    >>> env = tissuerl.make("paper", seed=0)  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

__all__ = ["__version__", "list_tasks", "make", "register_task"]

_REGISTRY = ("list_tasks", "make", "register_task")


def __getattr__(name: str) -> Any:
    if name in _REGISTRY:  # loads MuJoCo and dm_control: only when asked for
        value = getattr(importlib.import_module("tissuerl.envs.registry"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'tissuerl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
