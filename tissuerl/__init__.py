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

from tissuerl._lazy import lazy_exports

__version__ = "0.1.0"

__all__ = ["__version__", "list_tasks", "make", "register_task"]

# The registry loads MuJoCo and dm_control: only when one of its names is asked for.
_WHERE = {name: "envs.registry" for name in ("list_tasks", "make", "register_task")}

__getattr__, __dir__ = lazy_exports(__name__, _WHERE, _WHERE)
