"""The learning loops: model-based RL (Algorithm 1) and learning from demonstration (Algorithm 2).

Small composable pieces: frozen configs with the paper's defaults, epsilon-greedy exploration
over the discrete joint moves, a :class:`Learner` (model, optimiser, buffers, counters), the
loops themselves, atomic checkpoints, per-action CSV logs and plots; and the model-free
baseline they are measured against (SAC from TorchRL: :func:`train_sac`, :class:`SACPolicy`).
"""

from __future__ import annotations

from tissuerl.training.checkpoint import Checkpointer, CheckpointError
from tissuerl.training.config import LfDConfig, MBRLConfig
from tissuerl.training.exploration import EpsilonGreedy, linear_epsilon
from tissuerl.training.learner import Learner
from tissuerl.training.logging import SCALARS, RunLog
from tissuerl.training.loops import (
    EpisodeResult,
    control,
    load_mbrl_state,
    mbrl_state,
    run_lfd,
    run_mbrl,
)
from tissuerl.training.plots import plot_error_curves
from tissuerl.training.sac import SACConfig, SACPolicy, SACRun, sac_observation, train_sac

__all__ = [
    "CheckpointError",
    "Checkpointer",
    "EpisodeResult",
    "EpsilonGreedy",
    "Learner",
    "LfDConfig",
    "MBRLConfig",
    "RunLog",
    "SACConfig",
    "SACPolicy",
    "SACRun",
    "SCALARS",
    "control",
    "linear_epsilon",
    "load_mbrl_state",
    "mbrl_state",
    "plot_error_curves",
    "run_lfd",
    "run_mbrl",
    "sac_observation",
    "train_sac",
]
