"""Tracking under image corruptions, on synthetic sequences with known marker centres.

The same checks run on rendered TissueEnv frames in ``test_env_accuracy.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from tissuerl.vision import MarkerTracker
from tissuerl.vision.synthetic import corrupt, render_scene

TISSUE = np.array([[260.0, 200.0], [380.0, 200.0], [260.0, 300.0], [380.0, 300.0]])
ROBOT = np.array([[200.0, 120.0], [440.0, 120.0]])

CORRUPTIONS = {
    "noise_sigma10": dict(noise_std=10.0),
    "brightness_0.7": dict(brightness=0.7),
    "brightness_1.3": dict(brightness=1.3),
    "blur_5x5": dict(blur=5),
    "all_at_once": dict(noise_std=10.0, brightness=0.7, blur=5),
}


def _sequence(n: int, seed: int):
    """A random walk of the markers: wrists by up to 10 px per frame, tissue by up to 5."""
    rng = np.random.default_rng(seed)
    t, r = TISSUE.copy(), ROBOT.copy()
    for _ in range(n):
        r = np.clip(r + rng.uniform(-10, 10, r.shape), ROBOT - 60, ROBOT + 60)
        t = np.clip(t + rng.uniform(-5, 5, t.shape), TISSUE - 30, TISSUE + 30)
        yield t, r, rng


@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_tracking_survives_corruption_without_label_swaps(name):
    tracker = MarkerTracker()
    tracker.reset(expected={"tissue": TISSUE, "robot": ROBOT})
    errs = []
    for t, r, rng in _sequence(40, seed=sorted(CORRUPTIONS).index(name)):
        frame = corrupt(render_scene(t, r, rng=rng), rng=rng, **CORRUPTIONS[name])
        res = tracker.track(frame)
        assert res.tracking_ok and all(v.all() for v in res.found.values())
        for key, gt in (("tissue", t), ("robot", r)):
            d = np.linalg.norm(res.positions[key][:, None] - gt[None], axis=-1)
            # No swap: every point is nearest to its own true marker.
            assert (d.argmin(axis=1) == np.arange(len(gt))).all()
            errs.extend(np.diag(d))
    errs = np.array(errs)
    assert errs.mean() <= 1.0, errs.mean()
    assert errs.max() <= 3.0, errs.max()
