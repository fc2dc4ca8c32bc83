"""Matchers: a frame against its own homography warp, batched = per pair, registry rules."""

from __future__ import annotations

import typing

import cv2
import numpy as np
import pytest
from frontend_fixtures import textured_image

from logproc.errors import FeatureError, RecipeError
from logproc.frontend.config import FeaturesConfig, MatcherName, MatchingConfig
from logproc.frontend.features import Features, make_extractor
from logproc.frontend.matching import (
    MATCHERS,
    GlueMatcher,
    Matches,
    make_matcher,
    matched_keypoints,
)

H_TRUE = np.array([[0.92, 0.07, 12.0], [-0.05, 0.95, 8.0], [1e-4, -6e-5, 1.0]])
CORNERS = np.array([[[0, 0], [319, 0], [319, 239], [0, 239]]], np.float64)


@pytest.fixture(scope="module")
def xfeat_pair() -> tuple[Features, Features]:
    image = textured_image(0)
    warped = np.asarray(cv2.warpPerspective(image, H_TRUE, (320, 240)), np.uint8)
    extractor = make_extractor(FeaturesConfig(extractor="xfeat", max_keypoints=400))
    a, b = extractor.extract_batch([image, warped])
    return a, b


def _recovered_homography(a: Features, b: Features, matches: Matches) -> tuple[float, float]:
    """(worst corner error of the RANSAC homography in px, share of matches within 3 px)."""
    pa, pb = matched_keypoints(a, b, matches)
    proj = cv2.perspectiveTransform(pa[None].astype(np.float64), H_TRUE)[0]
    precision = float(np.mean(np.linalg.norm(proj - pb, axis=1) < 3.0))
    H, _ = cv2.findHomography(pa, pb, cv2.RANSAC, 3.0)
    assert H is not None
    err = np.linalg.norm(cv2.perspectiveTransform(CORNERS, H) - cv2.perspectiveTransform(CORNERS, H_TRUE), axis=2)
    return float(err.max()), precision


def test_lighterglue_recovers_the_homography(xfeat_pair: tuple[Features, Features]) -> None:
    a, b = xfeat_pair
    matcher = make_matcher(MatchingConfig(), "xfeat")
    assert matcher.name == "lighterglue"
    matches = matcher.match(a, b)
    assert len(matches) > 100
    assert matches.indices.dtype == np.int64 and matches.scores.dtype == np.float32
    assert np.all(matches.scores > 0.1)  # min_score
    corner_error, precision = _recovered_homography(a, b, matches)
    assert corner_error < 3.0
    assert precision > 0.9


def test_nn_mutual_with_sift_recovers_the_homography() -> None:
    image = textured_image(0)
    warped = np.asarray(cv2.warpPerspective(image, H_TRUE, (320, 240)), np.uint8)
    extractor = make_extractor(FeaturesConfig(extractor="sift", max_keypoints=400))
    a, b = extractor.extract_batch([image, warped])
    matcher = make_matcher(MatchingConfig(), "sift")
    assert matcher.name == "nn-mutual"
    matches = matcher.match(a, b)
    # mutual: no index used twice on either side
    assert len(np.unique(matches.indices[:, 0])) == len(matches) == len(np.unique(matches.indices[:, 1]))
    corner_error, precision = _recovered_homography(a, b, matches)
    assert corner_error < 3.0 and precision > 0.8


def test_nn_mutual_ratio_test_removes_ambiguous_matches() -> None:
    rng = np.random.default_rng(0)
    d = rng.normal(size=(50, 32)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    kp = rng.random((50, 2)).astype(np.float32) * 100
    a = Features(kp, np.ones(50, np.float32), d, (100, 100))
    # b holds every descriptor of a twice (two equally far copies): all ambiguous for the ratio test
    offset = 1e-2 * rng.normal(size=d.shape).astype(np.float32)
    copies = [d + offset, d - offset]  # equally far: distance ratio 1
    b = Features(np.concatenate([kp, kp]), np.ones(100, np.float32), np.concatenate(copies), (100, 100))
    strict = make_matcher(MatchingConfig(matcher="nn-mutual", ratio_test=0.8), "xfeat")
    loose = make_matcher(MatchingConfig(matcher="nn-mutual", ratio_test=None), "xfeat")
    assert len(strict.match(a, b)) == 0
    plain = loose.match(a, b)
    assert len(plain) == 50
    assert np.all(plain.indices[:, 1] % 50 == plain.indices[:, 0])


@pytest.mark.parametrize("name", ["lighterglue", "nn-mutual"])
def test_match_many_equals_matching_each_pair(name: str, xfeat_pair: tuple[Features, Features]) -> None:
    a, b = xfeat_pair
    others = [b, b.subset(np.arange(0, len(b), 2)), a.subset(np.arange(300)), Features.empty(64, b.image_size), b]
    # pruning off: the per-pair reference (kornia's forward) then runs the same layers
    batched = make_matcher(MatchingConfig(matcher=name, batch_size=3, width_confidence=-1), "xfeat")
    single = make_matcher(MatchingConfig(matcher=name, batch_size=1, width_confidence=-1), "xfeat")
    many = batched.match_many(a, others)
    assert len(many) == len(others) and len(many[3]) == 0
    for other, m in zip(others, many, strict=True):
        ref = single.match(a, other)
        assert {tuple(p) for p in m.indices} == {tuple(p) for p in ref.indices}
        if len(ref):
            order_m, order_r = np.lexsort(m.indices.T), np.lexsort(ref.indices.T)
            np.testing.assert_allclose(m.scores[order_m], ref.scores[order_r], atol=1e-4)


def test_batched_lightglue_stops_early_per_pair() -> None:
    """ALIKED + LightGlue has early stopping: the batched path must decide it per pair."""
    image = textured_image(7, width=256, height=192)
    warped = np.asarray(cv2.warpPerspective(image, H_TRUE, (256, 192)), np.uint8)
    other = textured_image(8, width=256, height=192)
    extractor = make_extractor(FeaturesConfig(extractor="aliked", max_keypoints=256))
    a, b, c = extractor.extract_batch([image, warped, other])
    batched = make_matcher(MatchingConfig(batch_size=4, width_confidence=-1), "aliked")
    single = make_matcher(MatchingConfig(batch_size=1, width_confidence=-1), "aliked")
    assert isinstance(batched, GlueMatcher) and batched.net.conf.depth_confidence > 0
    for m, other_f in zip(batched.match_many(a, [b, c, b]), [b, c, b], strict=True):
        ref = single.match(a, other_f)
        assert {tuple(p) for p in m.indices} == {tuple(p) for p in ref.indices}
    assert len(single.match(a, b)) > 5 * max(1, len(single.match(a, c)))


def test_registry_and_auto_choice() -> None:
    assert set(MATCHERS) == {"lighterglue", "lightglue", "nn-mutual"}
    assert {*MATCHERS, "auto"} == set(typing.get_args(MatcherName))  # the recipe's choices
    assert make_matcher(MatchingConfig(), "sift").name == "nn-mutual"
    with pytest.raises(FeatureError) as info:
        make_matcher(MatchingConfig(matcher="lighterglue"), "aliked")
    assert "lightglue" in info.value.one_line()
    with pytest.raises(RecipeError, match="unknown matcher"):
        MatchingConfig(matcher="superglue")  # type: ignore[arg-type]


def test_descriptor_size_mismatch_is_refused(xfeat_pair: tuple[Features, Features]) -> None:
    a, _ = xfeat_pair
    wrong = Features(a.keypoints, a.scores, np.zeros((len(a), 128), np.float32), a.image_size)
    with pytest.raises(FeatureError, match="64-D"):
        make_matcher(MatchingConfig(), "xfeat").match(a, wrong)
    with pytest.raises(FeatureError, match="descriptor sizes differ"):
        make_matcher(MatchingConfig(matcher="nn-mutual"), "xfeat").match(a, wrong)


def test_keypoints_on_or_just_outside_the_border_are_accepted(xfeat_pair: tuple[Features, Features]) -> None:
    a, b = xfeat_pair
    kp = a.keypoints.copy()
    kp[:5] = [[-0.4, 10.0], [319.4, 5.0], [10.0, -0.5], [50.0, 239.5], [-0.5, -0.5]]
    shifted = Features(kp, a.scores, a.descriptors, a.image_size)
    for batch_size in (1, 2):
        matcher = make_matcher(MatchingConfig(batch_size=batch_size), "xfeat")
        assert len(matcher.match_many(shifted, [b, b])[0]) > 50


def test_nn_mutual_is_the_same_for_unit_and_scaled_descriptors(xfeat_pair: tuple[Features, Features]) -> None:
    """Unit descriptors take a shortcut; scaled ones (x3) the general distance path: same matches."""
    a, b = xfeat_pair
    matcher = make_matcher(MatchingConfig(matcher="nn-mutual", ratio_test=0.9), "xfeat")

    def scaled(f: Features) -> Features:
        return Features(f.keypoints, f.scores, 3.0 * f.descriptors, f.image_size)

    for others in ([b], [b, a.subset(np.arange(100))]):
        unit = matcher.match_many(a, others)
        general = matcher.match_many(scaled(a), [scaled(o) for o in others])
        for u, g in zip(unit, general, strict=True):
            assert len(u) > 0
            np.testing.assert_array_equal(u.indices, g.indices)
            np.testing.assert_allclose(9.0 * u.scores, g.scores, rtol=1e-4)


def test_matches_with_a_subset_reindexed_into_the_whole() -> None:
    m = Matches(np.array([[0, 1], [3, 0], [5, 2]]), np.array([0.9, 0.5, 0.7], np.float32))
    whole = m.reindexed(np.array([4, 10, 11]))
    assert whole.indices.tolist() == [[0, 10], [3, 4], [5, 11]]
    assert np.array_equal(whole.scores, m.scores)
    assert len(Matches.empty().reindexed(np.zeros(0, np.int64))) == 0
