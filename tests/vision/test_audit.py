"""The tracking audit: swapped labels and hidden markers against a ground truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from tissuerl.vision import TrackingAudit, swapped_labels

TRUE = np.array([[100.0, 100.0], [130.0, 100.0], [100.0, 200.0], [300.0, 300.0]])


def test_a_label_on_another_marker_is_swapped_and_a_drifting_one_is_not():
    tracked = TRUE.copy()
    tracked[[0, 1]] = TRUE[[1, 0]]
    assert swapped_labels(tracked, TRUE).tolist() == [True, True, False, False]
    drift = TRUE + np.array([14.0, 0.0])  # 14 px off, still nearer its own marker
    assert not swapped_labels(drift, TRUE).any()
    drift[0] = [116.0, 100.0]  # now nearer marker 1 than its own
    assert swapped_labels(drift, TRUE).tolist() == [True, False, False, False]


def test_batches_and_bad_shapes():
    both = np.stack([TRUE, TRUE[[1, 0, 2, 3]]])
    assert swapped_labels(both, np.stack([TRUE, TRUE])).any(-1).tolist() == [False, True]
    with pytest.raises(ValueError, match=r"\[\.\.\., P, 2\]"):
        swapped_labels(TRUE, TRUE[:3])


def _obs(tracked, found):
    found = torch.tensor(found)
    return TensorDict(
        tissue_px=torch.tensor(tracked, dtype=torch.float32),
        tissue_found=found,
        batch_size=found.shape[:-1],
    )


def test_the_audit_counts_hidden_marker_frames_swapped_frames_and_the_worst_error():
    truth = {"now": TRUE}
    audit = TrackingAudit(lambda: truth["now"])
    audit(_obs(TRUE, [True] * 4))
    hidden = TRUE.copy()
    hidden[2] += [0.0, 9.0]  # the filter's guess under a shaft
    audit(_obs(hidden, [True, True, False, False]))
    audit(_obs(TRUE[[1, 0, 2, 3]], [True] * 4))
    assert audit.summary() == {"frames": 3, "hidden": 2, "swapped": 1, "worst_px": 30.0}


def test_over_a_batch_each_envs_labels_are_judged_against_its_own_markers():
    # env 1's markers are env 0's, moved: its labels are right for it, wrong for env 0
    truth = np.stack([TRUE, TRUE + 500.0])
    audit = TrackingAudit(lambda: truth)
    audit(_obs(truth, np.ones((2, 4), bool)))
    assert audit.summary()["swapped"] == 0
    audit(_obs(truth[:, [1, 0, 2, 3]], np.ones((2, 4), bool)))
    assert audit.summary()["swapped"] == 1
