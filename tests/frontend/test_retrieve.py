"""Retrieval: VLAD and mean pooling find the right frame, top-k search, retrieval.npz round trip."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from logproc.errors import FeatureError, MapError
from logproc.frontend.config import FeaturesConfig
from logproc.frontend.features import Features, make_extractor
from logproc.frontend.retrieve import (
    DESCRIPTORS,
    VLAD,
    MeanPool,
    build_retrieval,
    load_retrieval,
    retrieve,
    save_retrieval,
    spherical_kmeans,
)


def feats(kp: Any, scores: Any, desc: Any, size: tuple[int, int]) -> Features:
    """Features from float arrays of any precision."""
    f32 = np.float32
    return Features(np.asarray(kp, f32), np.asarray(scores, f32), np.asarray(desc, f32), size)


def synthetic_places(
    n_places: int, seed: int, *, dim: int = 32, words: int = 24, per_image: int = 200
) -> tuple[list[Features], list[Features]]:
    """Database and query images of ``n_places`` places. Every place has its own variant of
    each visual word (the word plus a place-specific offset) and its own word proportions;
    every image draws its own noisy descriptors from them."""
    rng = np.random.default_rng(seed)
    vocab = rng.normal(size=(words, dim))
    vocab /= np.linalg.norm(vocab, axis=1, keepdims=True)
    variants = vocab[None] + 0.35 * rng.normal(size=(n_places, words, dim)) / np.sqrt(dim)
    mixes = rng.dirichlet(np.full(words, 0.5), size=n_places)

    def image(place: int) -> Features:
        w = rng.choice(words, size=per_image, p=mixes[place])
        d = variants[place, w] + 0.25 * rng.normal(size=(per_image, dim)) / np.sqrt(dim)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        kp = rng.random((per_image, 2)) * 100
        return feats(kp, np.ones(per_image), d, (100, 100))

    return [image(p) for p in range(n_places)], [image(p) for p in range(n_places)]


@pytest.mark.parametrize("name", ["vlad", "mean"])
def test_retrieval_finds_the_right_place(name: str) -> None:
    db, queries = synthetic_places(20, seed=1)
    index = build_retrieval(db, [f"p{i}" for i in range(20)], name, seed=0)
    top, scores = index.query(queries, k=5)
    assert top.shape == (20, 5) and scores.shape == (20, 5)
    assert np.all(np.diff(scores, axis=1) <= 1e-6)
    recall1 = float(np.mean(top[:, 0] == np.arange(20)))
    assert recall1 >= 0.95
    np.testing.assert_allclose(np.linalg.norm(index.descriptors, axis=1), 1.0, atol=1e-5)


def test_vlad_beats_mean_pooling_when_places_share_the_average() -> None:
    """Two places with the same mean descriptor but different words: only VLAD tells them apart."""
    rng = np.random.default_rng(3)
    dim = 16
    basis = np.eye(dim)

    def image(words: list[int]) -> Features:
        w = rng.choice(words, size=120)
        d = basis[w] + 0.15 * rng.normal(size=(120, dim))
        d = np.concatenate([d, -d])  # every direction and its opposite: the mean is ~0 for all
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return feats(rng.random((240, 2)) * 50, np.ones(240), d, (50, 50))

    places = [[0, 1], [2, 3], [4, 5], [6, 7]]
    db = [image(p) for p in places]
    queries = [image(p) for p in places]
    vlad = build_retrieval(db, list("abcd"), "vlad", seed=0, num_clusters=16)
    mean = build_retrieval(db, list("abcd"), "mean")
    vlad_top, _ = vlad.query(queries, 1)
    mean_top, _ = mean.query(queries, 1)
    assert np.all(vlad_top[:, 0] == np.arange(4))
    assert np.mean(mean_top[:, 0] == np.arange(4)) < 1.0


def test_retrieval_on_extracted_features_of_warped_images() -> None:
    rng = np.random.default_rng(0)
    images = []
    for _ in range(6):
        noise = rng.random((240, 320)).astype(np.float32)
        base = np.zeros_like(noise)
        for sigma in (1.0, 3.0, 8.0):
            base += cv2.GaussianBlur(noise, (0, 0), sigma) * sigma
        gray = np.asarray(cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX), dtype=np.uint8)
        images.append(gray)
    H = np.array([[0.95, 0.05, 6.0], [-0.04, 0.97, 4.0], [5e-5, 0.0, 1.0]])
    extractor = make_extractor(FeaturesConfig(extractor="xfeat", max_keypoints=256))
    db = extractor.extract_batch(images)
    queries = extractor.extract_batch([np.asarray(cv2.warpPerspective(i, H, (320, 240)), np.uint8) for i in images])
    index = build_retrieval(db, [str(i) for i in range(6)], "vlad", seed=0, num_clusters=16)
    top, _ = index.query(queries, 1)
    assert np.all(top[:, 0] == np.arange(6))


def test_retrieve_topk_order_ties_and_clipping() -> None:
    db = np.array([[1, 0], [0, 1], [1, 0], [0.6, 0.8]], np.float32)
    q = np.array([[1, 0], [0, 1]], np.float32)
    idx, sc = retrieve(q, db, 3)
    assert idx.dtype == np.int64 and sc.dtype == np.float32
    assert idx[0].tolist() == [0, 2, 3]  # the tie goes to the lower index
    assert idx[1].tolist() == [1, 3, 0]
    idx, _ = retrieve(q, db, 30)
    assert idx.shape == (2, 4)  # k clipped to the database size
    with pytest.raises(FeatureError, match="-D"):
        retrieve(np.zeros((1, 3), np.float32), db, 1)


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    db, queries = synthetic_places(8, seed=2)
    names = [f"{1700000000000000000 + i}" for i in range(8)]
    for name, params in [("vlad", {"num_clusters": 8, "pca_dim": 4}), ("mean", {})]:
        index = build_retrieval(db, names, name, seed=0, **params)
        path = tmp_path / f"{name}.npz"
        save_retrieval(path, index.descriptor, index.descriptors, index.names)
        assert path.stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600
        loaded = load_retrieval(path)
        assert loaded.names == names and loaded.descriptor.name == name
        np.testing.assert_array_equal(loaded.descriptors, index.descriptors)
        for q in queries[:3]:
            np.testing.assert_allclose(loaded.descriptor.describe(q), index.descriptor.describe(q), atol=1e-6)
        with np.load(path, allow_pickle=False) as data:  # no pickled objects inside
            assert "db_descriptors" in data.files
    assert not list(tmp_path.glob("*.tmp"))


def test_pca_whitening_reduces_dimensions_and_still_retrieves() -> None:
    db, queries = synthetic_places(12, seed=4)
    index = build_retrieval(db, [str(i) for i in range(12)], "vlad", seed=0, num_clusters=16, pca_dim=8)
    assert index.descriptors.shape == (12, 8)
    top, _ = index.query(queries, 3)
    assert np.mean(np.any(top == np.arange(12)[:, None], axis=1)) >= 0.9


def test_kmeans_is_seeded_and_vlad_checks_its_inputs(tmp_path: Path) -> None:
    x = np.random.default_rng(0).normal(size=(500, 8)).astype(np.float32)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    np.testing.assert_array_equal(spherical_kmeans(x, 6, seed=3), spherical_kmeans(x, 6, seed=3))
    vlad = VLAD(4)
    with pytest.raises(FeatureError, match="not trained"):
        vlad.describe(feats(x[:5, :2], np.ones(5), x[:5], (10, 10)))
    vlad.fit([feats(np.zeros((500, 2)), np.ones(500), x, (10, 10))], seed=0)
    with pytest.raises(FeatureError, match="8-D"):
        vlad.describe(feats(np.zeros((3, 2)), np.ones(3), np.ones((3, 4)), (10, 10)))
    assert not vlad.describe(Features.empty(8, (10, 10))).any()
    assert set(DESCRIPTORS) == {"vlad", "mean"} and DESCRIPTORS["mean"] is MeanPool
    bad = tmp_path / "retrieval.npz"
    bad.write_bytes(b"junk")
    with pytest.raises(MapError, match="cannot read"):
        load_retrieval(bad)
    with pytest.raises(MapError, match="no retrieval index"):
        load_retrieval(tmp_path / "missing.npz")
