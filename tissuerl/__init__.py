"""tissuerl: learning-based MPC for autonomous soft-tissue manipulation.

Importing this package is light: no MuJoCo model, GL context or ROS is loaded until a
backend is used (``tissuerl.envs``, ``tissuerl.hardware``).
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
