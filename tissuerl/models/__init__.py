"""World models: the tissue-dynamics MLP, its ensemble, and their training step."""

from __future__ import annotations

from tissuerl.models.dynamics import TissueDynamics
from tissuerl.models.ensemble import TissueDynamicsEnsemble
from tissuerl.models.normalization import Normalizer
from tissuerl.models.training import DynamicsTrainer, r2_score, velocity_targets

__all__ = [
    "TissueDynamics",
    "TissueDynamicsEnsemble",
    "Normalizer",
    "DynamicsTrainer",
    "r2_score",
    "velocity_targets",
]
