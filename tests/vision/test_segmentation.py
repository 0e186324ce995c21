"""Segmentation: sub-pixel centroids, area limits and frame validation."""

from __future__ import annotations

import numpy as np
import pytest

from tissuerl.vision import ColorClass, ImageFormatError, Segmenter, TrackerConfig
from tissuerl.vision.synthetic import GREEN_RGB, draw_disc, render_scene

TISSUE = np.array([[260.0, 200.0], [380.0, 200.0], [260.0, 300.0], [380.0, 300.0]])
ROBOT = np.array([[200.0, 120.0], [440.0, 120.0]])


def _rows(a: np.ndarray) -> np.ndarray:
    """Rows in raster order (by v, then u), to compare unlabelled detections."""
    return a[np.lexsort((a[:, 0], a[:, 1]))]


def _errors(seg: Segmenter, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    errs = []
    for _ in range(n):
        t = TISSUE + rng.uniform(-20, 20, TISSUE.shape)
        r = ROBOT + rng.uniform(-20, 20, ROBOT.shape)
        blobs = seg.detect(render_scene(t, r, rng=rng))
        for name, gt in (("tissue", t), ("robot", r)):
            c = blobs[name].centroids
            assert len(c) == len(gt)
            errs.extend(np.linalg.norm(gt[:, None] - c[None], axis=-1).min(axis=1))
    return np.array(errs)


def test_weighted_centroid_is_subpixel_on_antialiased_discs():
    errs = _errors(Segmenter(TrackerConfig()), 40, seed=0)
    assert errs.mean() < 0.08 and errs.max() < 0.3


def test_weighted_centroid_beats_the_papers_contour_mean():
    weighted = _errors(Segmenter(TrackerConfig(centroid="weighted")), 30, seed=1)
    contour = _errors(Segmenter(TrackerConfig(centroid="contour_mean")), 30, seed=1)
    binary = _errors(Segmenter(TrackerConfig(centroid="moments")), 30, seed=1)
    assert weighted.mean() < 0.6 * contour.mean()
    assert weighted.mean() < 0.6 * binary.mean()
    assert contour.mean() < 0.5  # the paper's estimate still works, just less precisely


@pytest.mark.parametrize("downscale", [1, 2])
def test_downscale_finds_the_same_blobs(downscale):
    frame = render_scene(TISSUE + 0.3, ROBOT - 0.2)
    blobs = Segmenter(TrackerConfig(downscale=downscale)).detect(frame)
    np.testing.assert_allclose(_rows(blobs["tissue"].centroids), TISSUE + 0.3, atol=0.15)
    np.testing.assert_allclose(_rows(blobs["robot"].centroids), ROBOT - 0.2, atol=0.15)


def test_specks_and_large_distractors_are_ignored():
    frame = render_scene(TISSUE, ROBOT)
    draw_disc(frame, np.array([320.0, 250.0]), 2.0, GREEN_RGB)  # ~13 px: a speck
    draw_disc(frame, np.array([560.0, 400.0]), 25.0, GREEN_RGB)  # ~2000 px: a distractor
    blobs = Segmenter(TrackerConfig()).detect(frame)
    assert len(blobs["tissue"]) == 4
    assert np.linalg.norm(blobs["tissue"].centroids - [320.0, 250.0], axis=1).min() > 50
    # The limits are what rejects them: widen them and both come back.
    wide = TrackerConfig(
        classes=(ColorClass("tissue", 6, ((42, 110, 70), (78, 255, 255)), 5.0, 5000.0),)
    )
    assert len(Segmenter(wide).detect(frame)["tissue"]) == 6


def test_search_near_predictions_matches_full_search():
    frame = render_scene(TISSUE + 0.37, ROBOT)
    seg = Segmenter(TrackerConfig())
    full = seg.detect(frame)["tissue"].centroids
    near = seg.detect(frame, near={"tissue": TISSUE + 3.0})["tissue"].centroids
    np.testing.assert_allclose(_rows(near), _rows(full), atol=1e-9)
    # A prediction with no marker near it makes the class fall back to the full search.
    far = seg.detect(frame, near={"tissue": TISSUE + 80.0})["tissue"].centroids
    np.testing.assert_allclose(_rows(far), _rows(full), atol=1e-9)


def test_hue_ranges_may_wrap_with_two_boxes():
    red = ColorClass("red", 1, (((0, 120, 80), (8, 255, 255)), ((172, 120, 80), (179, 255, 255))))
    frame = np.full((100, 120, 3), 40, np.uint8)
    draw_disc(frame, np.array([50.5, 40.25]), 6.0, (255, 0, 30))  # hue ~ 177
    blobs = Segmenter(TrackerConfig(classes=(red,))).detect(frame)
    np.testing.assert_allclose(blobs["red"].centroids, [[50.5, 40.25]], atol=0.1)
    with pytest.raises(ValueError, match="split a wrapping range"):
        ColorClass("red", 1, (((172, 120, 80), (8, 255, 255)),))


@pytest.mark.parametrize(
    ("frame", "match"),
    [
        (np.zeros((48, 64, 3), np.float32), "dtype float32"),
        (np.zeros((48, 64), np.uint8), r"shape \(48, 64\)"),
        (np.zeros((48, 64, 4), np.uint8), r"shape \(48, 64, 4\)"),
        (np.zeros((0, 64, 3), np.uint8), "non-empty"),
        ([[0, 0, 0]], "got list"),
    ],
)
def test_bad_frames_raise_naming_what_was_expected(frame, match):
    with pytest.raises(ImageFormatError, match=match) as info:
        Segmenter(TrackerConfig()).detect(frame)
    assert "HxWx3" in str(info.value)
