"""Image retrieval without downloaded weights: global descriptors aggregated from local ones.

``vlad``: a vocabulary (spherical k-means) trained on the map's own local descriptors,
residuals summed per visual word, power-normalised, intra-normalised, L2-normalised, and
optionally PCA-whitened on the map. ``mean``: mean-pooled local descriptors (the baseline).
A learned global descriptor plugs in through the :class:`GlobalDescriptor` Protocol and the
:data:`DESCRIPTORS` registry. The map stores it with its database descriptors in
``retrieval.npz`` (:func:`save_retrieval`, :func:`load_retrieval`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from logproc import __version__, files
from logproc.errors import FeatureError, MapError
from logproc.frontend.features import Features

__all__ = [
    "DESCRIPTORS",
    "VLAD",
    "GlobalDescriptor",
    "MeanPool",
    "RetrievalIndex",
    "build_retrieval",
    "load_retrieval",
    "make_descriptor",
    "retrieve",
    "save_retrieval",
]

FloatArray32 = NDArray[np.float32]

RETRIEVAL_FORMAT_VERSION = 1


class GlobalDescriptor(Protocol):
    """One vector per image, comparable by dot product. Implementations: :data:`DESCRIPTORS`."""

    name: str

    def fit(self, features: Sequence[Features], seed: int) -> None:
        """Train on the map's images (a no-op for untrained descriptors)."""
        ...

    def describe(self, features: Features) -> FloatArray32:
        """(D,) float32, L2-normalised (all zeros for an image without features)."""
        ...

    def state(self) -> dict[str, NDArray[Any]]:
        """Everything needed to rebuild it: arrays only (stored without pickle)."""
        ...

    @classmethod
    def from_state(cls, state: Mapping[str, NDArray[Any]]) -> GlobalDescriptor: ...


def _l2(x: NDArray[Any], axis: int = -1) -> FloatArray32:
    norm = np.linalg.norm(x, axis=axis, keepdims=True)
    return np.asarray(x / np.maximum(norm, 1e-12), dtype=np.float32)


def _params_array(params: Mapping[str, Any]) -> NDArray[Any]:
    return np.array(json.dumps(dict(params), sort_keys=True))


def _params_from(state: Mapping[str, NDArray[Any]]) -> dict[str, Any]:
    return dict(json.loads(str(state["params"])))


def spherical_kmeans(
    x: FloatArray32, k: int, *, seed: int, iterations: int = 25
) -> FloatArray32:
    """Cluster unit vectors (N, D) into ``k`` unit centroids (k, D) by cosine similarity.

    k-means++ seeding from a seeded generator; empty clusters are re-seeded from the points
    farthest from their centroid. Deterministic for a given seed.
    """
    rng = np.random.default_rng(seed)
    n = len(x)
    if n == 0:
        raise FeatureError("cannot train a vocabulary on no descriptors")
    k = min(k, n)
    centroids = np.empty((k, x.shape[1]), np.float32)
    centroids[0] = x[rng.integers(n)]
    closest = 1.0 - x @ centroids[0]  # cosine distance to the nearest centroid so far
    for j in range(1, k):
        weights = np.maximum(closest, 0).astype(np.float64)
        total = weights.sum()
        pick = rng.choice(n, p=weights / total) if total > 0 else rng.integers(n)
        centroids[j] = x[pick]
        closest = np.minimum(closest, 1.0 - x @ centroids[j])
    for _ in range(iterations):
        sim = x @ centroids.T
        assign = sim.argmax(axis=1)
        best = sim[np.arange(n), assign]
        new = np.zeros_like(centroids)
        np.add.at(new, assign, x)
        counts = np.bincount(assign, minlength=k)
        empty = np.nonzero(counts == 0)[0]
        if len(empty):
            far = np.argsort(best)[: len(empty)]
            new[empty] = x[far]
        new = _l2(new)
        if np.allclose(new, centroids, atol=1e-6):
            centroids = new
            break
        centroids = new
    return centroids


class VLAD:
    """VLAD (Jégou et al. 2010) with intra-normalisation (Arandjelović & Zisserman 2013).

    ``num_clusters`` visual words trained on at most ``max_train_descriptors`` map
    descriptors (16 by default: maps of tens to hundreds of frames retrieve better with a
    small vocabulary, see ``benchmarks/features_retrieval.py``); ``power`` (signed power normalisation exponent, 1 = off);
    ``residual_norm`` normalises each residual before summing (Delhumeau et al. 2013), so
    a few strong residuals do not dominate a word; ``pca_dim`` (``None`` = off) PCA-whitens
    onto at most that many dimensions (bounded by the number of map images - 1).
    """

    name: str = "vlad"

    def __init__(
        self,
        num_clusters: int = 16,
        *,
        power: float = 0.5,
        residual_norm: bool = True,
        pca_dim: int | None = None,
        max_train_descriptors: int = 100_000,
        iterations: int = 25,
    ) -> None:
        self.params: dict[str, Any] = {
            "num_clusters": int(num_clusters),
            "power": float(power),
            "residual_norm": bool(residual_norm),
            "pca_dim": None if pca_dim is None else int(pca_dim),
            "max_train_descriptors": int(max_train_descriptors),
            "iterations": int(iterations),
        }
        self.centroids: FloatArray32 | None = None
        self.pca_mean: FloatArray32 | None = None
        self.pca_projection: FloatArray32 | None = None  # (V, P), whitening folded in

    def fit(self, features: Sequence[Features], seed: int) -> None:
        descs = [f.descriptors for f in features if len(f)]
        if not descs:
            raise FeatureError("cannot train a VLAD vocabulary: the map images have no features")
        pool = _l2(np.concatenate(descs))
        rng = np.random.default_rng(seed)
        limit = self.params["max_train_descriptors"]
        if len(pool) > limit:
            pool = pool[np.sort(rng.choice(len(pool), limit, replace=False))]
        self.centroids = spherical_kmeans(
            pool, self.params["num_clusters"], seed=seed, iterations=self.params["iterations"]
        )
        self.pca_mean = self.pca_projection = None
        pca_dim = self.params["pca_dim"]
        if pca_dim:
            raw = np.stack([self._aggregate(f) for f in features])
            mean = raw.mean(axis=0)
            # economy SVD of the (N, V) centred matrix: N << V for a map
            _, sing, vt = np.linalg.svd(raw - mean, full_matrices=False)
            keep = int(min(pca_dim, max(1, len(raw) - 1), int((sing > 1e-6).sum()) or 1))
            var = sing[:keep] ** 2 / max(1, len(raw) - 1)
            # regularised whitening: a tiny map would otherwise blow up noise directions
            scale = 1.0 / np.sqrt(var + 0.1 * var.mean())
            self.pca_mean = mean.astype(np.float32)
            self.pca_projection = (vt[:keep].T * scale).astype(np.float32)

    def _aggregate(self, features: Features) -> FloatArray32:
        if self.centroids is None:
            raise FeatureError("the VLAD vocabulary is not trained", hint="call fit() first")
        k, d = self.centroids.shape
        if len(features) == 0:
            return np.zeros(k * d, np.float32)
        if features.descriptor_dim != d:
            raise FeatureError(
                f"the VLAD vocabulary is for {d}-D descriptors, got {features.descriptor_dim}-D",
                hint="use the extractor the map was built with",
            )
        x = _l2(features.descriptors)
        assign = (x @ self.centroids.T).argmax(axis=1)
        residuals = x - self.centroids[assign]
        if self.params["residual_norm"]:
            residuals = _l2(residuals)
        v = np.zeros((k, d), np.float32)
        np.add.at(v, assign, residuals)
        power = self.params["power"]
        if power != 1.0:
            v = np.sign(v) * np.abs(v) ** power
        v = _l2(v)  # intra-normalisation: each word weighs the same
        return _l2(v.reshape(-1))

    def describe(self, features: Features) -> FloatArray32:
        v = self._aggregate(features)
        if self.pca_projection is not None and self.pca_mean is not None:
            if not v.any():
                return np.zeros(self.pca_projection.shape[1], np.float32)
            v = _l2((v - self.pca_mean) @ self.pca_projection)
        return v

    def state(self) -> dict[str, NDArray[Any]]:
        if self.centroids is None:
            raise FeatureError("the VLAD vocabulary is not trained", hint="call fit() first")
        state: dict[str, NDArray[Any]] = {
            "params": _params_array(self.params),
            "centroids": self.centroids,
        }
        if self.pca_projection is not None and self.pca_mean is not None:
            state["pca_mean"] = self.pca_mean
            state["pca_projection"] = self.pca_projection
        return state

    @classmethod
    def from_state(cls, state: Mapping[str, NDArray[Any]]) -> VLAD:
        params = _params_from(state)
        desc = cls(
            params["num_clusters"],
            power=params["power"],
            residual_norm=params["residual_norm"],
            pca_dim=params["pca_dim"],
            max_train_descriptors=params["max_train_descriptors"],
            iterations=params["iterations"],
        )
        desc.centroids = np.asarray(state["centroids"], dtype=np.float32)
        if "pca_projection" in state:
            desc.pca_mean = np.asarray(state["pca_mean"], dtype=np.float32)
            desc.pca_projection = np.asarray(state["pca_projection"], dtype=np.float32)
        return desc


class MeanPool:
    """Mean of the L2-normalised local descriptors, L2-normalised: the untrained baseline."""

    name: str = "mean"

    def __init__(self) -> None:
        self.params: dict[str, Any] = {}

    def fit(self, features: Sequence[Features], seed: int) -> None:
        return None

    def describe(self, features: Features) -> FloatArray32:
        if len(features) == 0:
            return np.zeros(features.descriptor_dim, np.float32)
        return _l2(_l2(features.descriptors).mean(axis=0))

    def state(self) -> dict[str, NDArray[Any]]:
        return {"params": _params_array(self.params)}

    @classmethod
    def from_state(cls, state: Mapping[str, NDArray[Any]]) -> MeanPool:
        return cls()


#: descriptor name -> class. Explicit registry: a learned descriptor is one line here.
DESCRIPTORS: Mapping[str, type[GlobalDescriptor]] = {
    "vlad": VLAD,
    "mean": MeanPool,
}


def make_descriptor(name: str, **params: Any) -> GlobalDescriptor:
    """An untrained descriptor of ``name`` with its parameters."""
    try:
        cls = DESCRIPTORS[name]
    except KeyError:
        raise FeatureError(
            f"unknown global descriptor {name!r}", hint=f"use one of {', '.join(DESCRIPTORS)}"
        ) from None
    try:
        return cls(**params)
    except TypeError as err:
        raise FeatureError(f"bad parameters for the {name} descriptor: {err}") from err


def retrieve(
    query: NDArray[Any], database: NDArray[Any], k: int
) -> tuple[NDArray[np.int64], FloatArray32]:
    """The ``k`` most similar database rows for each query row, by dot product.

    query (Q, D), database (N, D) -> indices (Q, k') int64 and scores (Q, k') float32, best
    first, ``k' = min(k, N)``; ties go to the lower database index.
    """
    q = np.atleast_2d(np.asarray(query, dtype=np.float32))
    db = np.atleast_2d(np.asarray(database, dtype=np.float32))
    if q.shape[1] != db.shape[1]:
        raise FeatureError(f"query descriptors are {q.shape[1]}-D, the database's {db.shape[1]}-D")
    k = max(0, min(int(k), len(db)))
    sim = q @ db.T
    if k == 0:
        return np.zeros((len(q), 0), np.int64), np.zeros((len(q), 0), np.float32)
    # lexsort: primary key -similarity, secondary the index (stable, deterministic ties)
    order = np.argsort(-sim, axis=1, kind="stable")[:, :k]
    return order.astype(np.int64), np.take_along_axis(sim, order, axis=1).astype(np.float32)


@dataclass
class RetrievalIndex:
    """A trained global descriptor with the descriptors of the database (map) images."""

    descriptor: GlobalDescriptor
    descriptors: FloatArray32  # (N, D)
    names: list[str]

    def query(self, features: Sequence[Features], k: int) -> tuple[NDArray[np.int64], FloatArray32]:
        """Top-``k`` database indices and scores for each query image."""
        q = np.stack([self.descriptor.describe(f) for f in features]) if features else None
        if q is None:
            return np.zeros((0, 0), np.int64), np.zeros((0, 0), np.float32)
        return retrieve(q, self.descriptors, k)


def build_retrieval(
    features: Sequence[Features],
    names: Sequence[str],
    descriptor: str | GlobalDescriptor = "vlad",
    *,
    seed: int = 0,
    **params: Any,
) -> RetrievalIndex:
    """Train ``descriptor`` on the map images' features and describe them all."""
    if len(features) != len(names):
        raise FeatureError(f"{len(features)} feature sets but {len(names)} names")
    desc = make_descriptor(descriptor, **params) if isinstance(descriptor, str) else descriptor
    desc.fit(features, seed)
    db = np.stack([desc.describe(f) for f in features]) if features else np.zeros((0, 0), np.float32)
    return RetrievalIndex(desc, db.astype(np.float32), list(names))


def save_retrieval(
    path: str | Path,
    descriptor: GlobalDescriptor,
    db_descriptors: NDArray[Any],
    names: Sequence[str],
) -> None:
    """Write ``retrieval.npz`` (no pickles): via a temporary file, renamed when complete."""
    path = Path(path)
    db = np.asarray(db_descriptors, dtype=np.float32)
    if len(db) != len(names):
        raise MapError(f"{len(db)} database descriptors but {len(names)} names", path=path)
    arrays: dict[str, NDArray[Any]] = {
        "format_version": np.array(RETRIEVAL_FORMAT_VERSION),
        "logproc_version": np.array(__version__),
        "descriptor_name": np.array(descriptor.name),
        "db_descriptors": db,
        "names": np.array(list(names), dtype=str),
    }
    for key, value in descriptor.state().items():
        arrays[f"state.{key}"] = np.asarray(value)
    with files.atomic_output(path) as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]


def load_retrieval(path: str | Path) -> RetrievalIndex:
    """Read ``retrieval.npz`` written by :func:`save_retrieval`."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except FileNotFoundError:
        raise MapError("no retrieval index", path=path, hint="build the map first") from None
    except (OSError, ValueError) as err:
        raise MapError(f"cannot read the retrieval index ({err})", path=path, hint="rebuild the map") from err
    try:
        version = int(arrays["format_version"])
        name = str(arrays["descriptor_name"])
        db = np.asarray(arrays["db_descriptors"], dtype=np.float32)
        names = [str(n) for n in arrays["names"]]
    except KeyError as err:
        raise MapError(f"the retrieval index lacks {err}", path=path, hint="rebuild the map") from None
    if version != RETRIEVAL_FORMAT_VERSION:
        raise MapError(
            f"retrieval index format {version}, this logproc reads {RETRIEVAL_FORMAT_VERSION}",
            path=path,
            hint="rebuild the map",
        )
    if name not in DESCRIPTORS:
        raise MapError(
            f"unknown global descriptor {name!r} in the retrieval index",
            path=path,
            hint=f"this logproc knows {', '.join(DESCRIPTORS)}",
        )
    state = {k.removeprefix("state."): v for k, v in arrays.items() if k.startswith("state.")}
    descriptor = DESCRIPTORS[name].from_state(state)
    return RetrievalIndex(descriptor, db, names)
