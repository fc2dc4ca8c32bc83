"""Matching local features of image pairs: LighterGlue / LightGlue and mutual nearest neighbours.

``match_many(query, others)`` is the localizer's hot path (one query against several map
frames). The glue matchers run the pairs as one padded batch with per-pair attention masks,
compute the query's transformer inputs once, and keep the inputs of recently seen ``others``
(map frames come back for every nearby query) in a small cache. ``nn-mutual`` is one batched
similarity product.

Usage::

    matcher = make_matcher(MatchingConfig(), extractor.name)
    matches = matcher.match(features_a, features_b)    # Matches: indices (M, 2), scores (M,)
"""

from __future__ import annotations

import weakref
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray
from torch.nn import functional

from logproc.errors import FeatureError
from logproc.frontend.config import MatchingConfig
from logproc.frontend.features import Features, resolve_device

__all__ = [
    "MATCHERS",
    "GlueMatcher",
    "Matcher",
    "Matches",
    "MatchingConfig",
    "MutualNearestNeighbour",
    "make_matcher",
    "matched_keypoints",
]


@dataclass(frozen=True, eq=False)
class Matches:
    """Matches of one image pair: ``indices`` (M, 2) int64 ``[index into a, index into b]``,
    ``scores`` (M,) float32 (match probability for the glue matchers, cosine similarity for
    ``nn-mutual``)."""

    indices: NDArray[np.int64]
    scores: NDArray[np.float32]

    def __post_init__(self) -> None:
        idx = np.ascontiguousarray(self.indices, dtype=np.int64).reshape(-1, 2)
        sc = np.ascontiguousarray(self.scores, dtype=np.float32).reshape(-1)
        if len(idx) != len(sc):
            raise FeatureError(f"matches: {len(idx)} index pairs but {len(sc)} scores")
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "scores", sc)

    def __len__(self) -> int:
        return int(self.indices.shape[0])

    @staticmethod
    def empty() -> Matches:
        return Matches(np.zeros((0, 2), np.int64), np.zeros(0, np.float32))

    def reindexed(self, b_index: NDArray[np.int64]) -> Matches:
        """These matches of ``a`` with a subset of ``b``, as indices into the whole of ``b``
        (``b_index`` (K,): the subset's indices in ``b``)."""
        return Matches(np.column_stack([self.indices[:, 0], b_index[self.indices[:, 1]]]), self.scores)


def matched_keypoints(a: Features, b: Features, matches: Matches) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The matched pixels: (M, 2) in ``a`` and (M, 2) in ``b``."""
    return a.keypoints[matches.indices[:, 0]], b.keypoints[matches.indices[:, 1]]


class Matcher(Protocol):
    """Matches the local features of image pairs. Implementations: :data:`MATCHERS`."""

    name: str

    def match(self, a: Features, b: Features) -> Matches: ...

    def match_many(self, a: Features, others: Sequence[Features]) -> list[Matches]:
        """``a`` against each of ``others`` (batched where possible)."""
        ...


# --- mutual nearest neighbour ----------------------------------------------------------


class MutualNearestNeighbour:
    """Mutual nearest neighbours with Lowe's ratio test, for any descriptor (one batched product)."""

    name = "nn-mutual"

    def __init__(self, config: MatchingConfig, features: str = "") -> None:
        self.config = config
        self.device = resolve_device(config.device)

    def match(self, a: Features, b: Features) -> Matches:
        return self.match_many(a, [b])[0]

    @torch.inference_mode()
    def match_many(self, a: Features, others: Sequence[Features]) -> list[Matches]:
        results: list[Matches] = [Matches.empty() for _ in others]
        todo = [i for i, o in enumerate(others) if len(o) and len(a)]
        if not todo:
            return results
        for o in others:
            if o.descriptor_dim != a.descriptor_dim:
                raise FeatureError(
                    f"descriptor sizes differ: {a.descriptor_dim} and {o.descriptor_dim}",
                    hint="match features of one extractor",
                )
        dev = self.device
        q = torch.from_numpy(a.descriptors).to(dev)  # (M, D)
        n_max = max(len(others[i]) for i in todo)
        db = torch.zeros((len(todo), n_max, a.descriptor_dim), device=dev)
        valid = torch.zeros((len(todo), n_max), dtype=torch.bool, device=dev)
        for row, i in enumerate(todo):
            n = len(others[i])
            db[row, :n] = torch.from_numpy(others[i].descriptors).to(dev)
            valid[row, :n] = True
        # One product S = q.d (K, M, N). For a row, the nearest neighbour maximises
        # R = S - |d|^2 / 2 (|q - d|^2 = |q|^2 - 2 R); for a column, S - |q|^2 / 2. Unit
        # descriptors (every extractor here) skip the norm terms.
        S = torch.matmul(q, db.transpose(1, 2))
        qn2 = q.square().sum(-1)
        dn2 = db.square().sum(-1)
        unit = bool(torch.allclose(qn2, torch.ones_like(qn2), atol=1e-3)) and bool(
            torch.allclose(dn2[valid], torch.ones_like(dn2[valid]), atol=1e-3)
        )
        padded = not bool(valid.all())
        nn21 = (S if unit else S - 0.5 * qn2[None, :, None]).argmax(dim=1)  # (K, N)
        R = S if unit else S - 0.5 * dn2[:, None, :]  # unit: R is S, changed in place below
        if padded:
            R.masked_fill_(~valid[:, None, :], float("-inf"))
        best, nn12 = R.max(dim=2)  # (K, M)
        similarity = best if unit else S.gather(2, nn12[..., None])[..., 0]
        m_index = torch.arange(q.shape[0], device=dev)[None].expand_as(nn12)
        keep = nn21.gather(1, nn12) == m_index
        if self.config.ratio_test is not None and n_max >= 2:
            R.scatter_(2, nn12[..., None], float("-inf"))
            second = R.max(dim=2).values
            # squared distances; with unit descriptors |d|^2 = 1 was left out of R
            offset = qn2[None] + (1.0 if unit else 0.0)
            d1 = (offset - 2 * best).clamp_min(0)
            d2 = offset - 2 * second  # +inf when there is no second neighbour (padding)
            keep &= d1 < self.config.ratio_test**2 * d2
        if self.config.min_similarity is not None:
            keep &= similarity > self.config.min_similarity
        keep_np = keep.cpu().numpy()
        nn12_np = nn12.cpu().numpy()
        sim_np = similarity.float().cpu().numpy()
        for row, i in enumerate(todo):
            idx0 = np.nonzero(keep_np[row])[0]
            results[i] = Matches(np.stack([idx0, nn12_np[row, idx0]], axis=1), sim_np[row, idx0])
        return results


# --- LightGlue / LighterGlue -------------------------------------------------------------

#: glue name -> features -> (weight file, kornia LightGlue preset name)
_GLUE_WEIGHTS: Mapping[str, Mapping[str, tuple[str, str]]] = {
    "lighterglue": {"xfeat": ("xfeat-lighterglue", "xfeat")},
    "lightglue": {"aliked": ("aliked-lightglue", "aliked"), "disk": ("disk-lightglue", "disk")},
}


def _glue_features(extractor_name: str) -> str:
    """Which LightGlue weights fit an extractor (the rotation-invariant ALIKED uses ALIKED's)."""
    return "aliked" if extractor_name.startswith("aliked") else extractor_name


def load_lightglue(glue: str, features: str, device: torch.device, **overrides: Any) -> Any:
    """A kornia ``LightGlue`` with the wheel's weights for ``features``, in eval mode.

    Built with ``features=None`` and the preset's architecture passed explicitly, so kornia
    downloads nothing and no class-wide default is changed.
    """
    from kornia.feature import LightGlue

    from logproc.models.weights import weight_path

    try:
        weight_name, preset = _GLUE_WEIGHTS[glue][features]
    except KeyError:
        known = ", ".join(f"{g} ({', '.join(f)})" for g, f in _GLUE_WEIGHTS.items())
        raise FeatureError(
            f"no {glue} weights for {features!r} features", hint=f"available: {known}"
        ) from None
    conf = {k: v for k, v in LightGlue.features[preset].items() if k != "weights"}
    conf.update({k: v for k, v in overrides.items() if v is not None})
    path = weight_path(weight_name)
    net = LightGlue(None, **conf)
    try:
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as err:
        raise FeatureError(f"cannot read the weight file: {err}", path=path) from err
    # xfeat-lighterglue.pt also holds the extractor ("extractor.*") and nests the matcher
    # under "matcher."; older LightGlue files name layers "self_attn.i" / "cross_attn.i".
    renamed: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        if key.startswith("extractor."):
            continue
        key = key.removeprefix("matcher.")
        for i in range(net.conf.n_layers):
            key = key.replace(f"self_attn.{i}.", f"transformers.{i}.self_attn.")
            key = key.replace(f"cross_attn.{i}.", f"transformers.{i}.cross_attn.")
        renamed[key] = value
    # strict=False: some files carry stale buffers (disk_lightglue.pth: log_assignment.i.r);
    # every learned parameter must be there, though.
    result = net.load_state_dict(renamed, strict=False)
    params = dict(net.named_parameters())
    missing = [k for k in result.missing_keys if k in params]
    if missing:
        raise FeatureError(
            f"the weight file does not fit {glue} for {features}: it lacks {', '.join(missing[:3])}",
            path=path,
        )
    return net.eval().to(device)


def _inside(f: Features) -> NDArray[np.float32]:
    """Keypoints clipped into the image: kornia's LightGlue refuses any outside it (e.g. a
    sub-pixel keypoint at -0.3, or one rotated back from a rotated copy of the image)."""
    high = np.array([f.image_size[0] - 1, f.image_size[1] - 1], np.float32)
    return np.clip(f.keypoints, 0.0, high)


@dataclass
class _Prepared:
    """An image's transformer inputs: projected descriptors (1, N, C), rotary encoding (2, 1, 1, N, h)."""

    desc: torch.Tensor
    encoding: torch.Tensor
    keypoints: torch.Tensor  # (1, N, 2) pixels


class GlueMatcher:
    """LightGlue-family matcher (kornia implementation) with batched ``match_many``."""

    def __init__(self, config: MatchingConfig, glue: str, features: str) -> None:
        self.name = glue
        self.features = features
        self.config = config
        self.device = resolve_device(config.device)
        self.net = load_lightglue(
            glue,
            _glue_features(features),
            self.device,
            depth_confidence=config.depth_confidence,
            width_confidence=config.width_confidence,
            filter_threshold=config.min_score,
            mp=config.mixed_precision,
        )
        self.descriptor_dim = int(self.net.conf.input_dim)
        self.batch_size = config.batch_size or (1 if self.device.type == "cpu" else 16)
        # id(features) -> (weak reference, prepared inputs); LRU order
        self._cache: OrderedDict[int, tuple[weakref.ref[Features], _Prepared]] = OrderedDict()

    # -- inputs --------------------------------------------------------------------------
    def _check(self, f: Features) -> None:
        if f.descriptor_dim != self.descriptor_dim:
            raise FeatureError(
                f"{self.name} for {self.features} takes {self.descriptor_dim}-D descriptors, "
                f"got {f.descriptor_dim}-D",
                hint="match features of the extractor the matcher was made for",
            )

    def _prepare(self, f: Features) -> _Prepared:
        from kornia.feature.lightglue import normalize_keypoints

        kpts = torch.from_numpy(_inside(f)).to(self.device)[None]
        size = torch.tensor([f.image_size], device=self.device, dtype=torch.float32)
        normalized = normalize_keypoints(kpts, size)
        desc = torch.from_numpy(f.descriptors).to(self.device)[None]
        desc = self.net.input_proj(desc)
        encoding = self.net.posenc(normalized.to(self.net.posenc.Wr.weight.dtype))
        return _Prepared(desc, encoding, kpts)

    def _prepared(self, f: Features) -> _Prepared:
        if self.config.cache_size <= 0:
            return self._prepare(f)
        key = id(f)
        hit = self._cache.get(key)
        if hit is not None and hit[0]() is f:
            self._cache.move_to_end(key)
            return hit[1]
        prepared = self._prepare(f)
        self._cache[key] = (weakref.ref(f), prepared)
        while len(self._cache) > self.config.cache_size:
            self._cache.popitem(last=False)
        return prepared

    # -- matching ------------------------------------------------------------------------
    def match(self, a: Features, b: Features) -> Matches:
        return self.match_many(a, [b])[0]

    @torch.inference_mode()
    def match_many(self, a: Features, others: Sequence[Features]) -> list[Matches]:
        self._check(a)
        for o in others:
            self._check(o)
        results = [Matches.empty() for _ in others]
        todo = [i for i, o in enumerate(others) if len(o) and len(a)]
        if not todo:
            return results
        if self.batch_size == 1:
            for i in todo:
                results[i] = self._match_kornia(a, others[i])
            return results
        with torch.autocast(device_type=self.device.type, enabled=self.config.mixed_precision):
            query = self._prepare(a)
            for start in range(0, len(todo), self.batch_size):
                chunk = todo[start : start + self.batch_size]
                batch = [self._prepared(others[i]) for i in chunk]
                for i, m in zip(chunk, self._forward_batch(query, batch), strict=True):
                    results[i] = m
        return results

    def _match_kornia(self, a: Features, b: Features) -> Matches:
        """One pair through kornia's own ``LightGlue.forward`` (with its point pruning)."""
        dev = self.device

        def data(f: Features) -> dict[str, torch.Tensor]:
            return {
                "keypoints": torch.from_numpy(_inside(f)).to(dev)[None],
                "descriptors": torch.from_numpy(f.descriptors).to(dev)[None],
                "image_size": torch.tensor([f.image_size], device=dev, dtype=torch.float32),
            }

        out = self.net({"image0": data(a), "image1": data(b)})
        return Matches(out["matches"][0].cpu().numpy(), out["scores"][0].float().cpu().numpy())

    def _forward_batch(self, query: _Prepared, batch: list[_Prepared]) -> list[Matches]:
        """The query against B images in one pass: image 1 is padded to the longest, masked.

        Follows kornia's ``LightGlue._forward`` (same layers, same assignment and filter), with
        a per-pair mask instead of one length for the whole batch, early stopping decided per
        pair (a pair that stops leaves the batch), and no point pruning.
        """
        from kornia.feature.lightglue import filter_matches

        net = self.net
        B = len(batch)
        m = query.desc.shape[1]
        lengths = [p.desc.shape[1] for p in batch]
        n = max(lengths)
        dev = query.desc.device
        desc1 = query.desc.new_zeros((B, n, query.desc.shape[2]))
        enc1 = query.encoding.new_zeros((2, B, 1, n, query.encoding.shape[-1]))
        valid1 = torch.zeros((B, n), dtype=torch.bool, device=dev)
        for k, p in enumerate(batch):
            desc1[k, : lengths[k]] = p.desc[0]
            enc1[:, k, :, : lengths[k]] = p.encoding[:, 0]
            valid1[k, : lengths[k]] = True
        desc0 = query.desc.expand(B, -1, -1)
        enc0 = query.encoding.expand(-1, B, -1, -1, -1)
        active = torch.arange(B, device=dev)  # batch rows still running
        out: list[Matches | None] = [None] * B
        n_layers = net.conf.n_layers
        do_early_stop = net.conf.depth_confidence > 0
        lengths_t = torch.tensor(lengths, device=dev, dtype=torch.float32)

        def finish(rows: torch.Tensor, layer: int, d0: torch.Tensor, d1: torch.Tensor, v1: torch.Tensor) -> None:
            scores = self._log_assignment(layer, d0, d1, v1)
            m0, _, mscores0, _ = filter_matches(functional.pad(scores, (0, 1, 0, 1)), net.conf.filter_threshold)
            m0_np = m0.cpu().numpy()
            s_np = mscores0.float().cpu().numpy()
            for j, k in enumerate(rows.tolist()):
                idx0 = np.nonzero(m0_np[j] > -1)[0]
                out[k] = Matches(np.stack([idx0, m0_np[j, idx0]], axis=1), s_np[j, idx0])

        for i in range(n_layers):
            v1 = valid1[active]
            mask1 = v1[:, None, :, None]  # (B, 1, N, 1): heads broadcast
            layer = net.transformers[i]
            if i == 0:
                # the query's self-attention does not depend on the pair: once, then shared
                desc0 = layer.self_attn(desc0[:1], enc0[:, :1]).expand(len(active), -1, -1)
            else:
                desc0 = layer.self_attn(desc0, enc0)
            desc1 = layer.self_attn(desc1, enc1, mask1 & mask1.transpose(-1, -2))
            cross = torch.ones((len(active), 1, m, 1), dtype=torch.bool, device=dev) & mask1.transpose(-1, -2)
            desc0, desc1 = layer.cross_attn(desc0, desc1, cross)
            if i == n_layers - 1:
                finish(active, i, desc0, desc1, v1)
                break
            if do_early_stop:
                token0, token1 = net.token_confidence[i](desc0, desc1)
                threshold = net.confidence_thresholds[i]
                unconfident = (token0 < threshold).sum(-1) + ((token1 < threshold) & v1).sum(-1)
                ratio = 1.0 - unconfident.float() / (m + lengths_t[active])
                stop = ratio > net.conf.depth_confidence
                if bool(stop.any()):
                    finish(active[stop], i, desc0[stop], desc1[stop], v1[stop])
                    keep = ~stop
                    if not bool(keep.any()):
                        break
                    active, desc0, desc1 = active[keep], desc0[keep], desc1[keep]
                    enc0, enc1 = enc0[:, keep], enc1[:, keep]
        return [o if o is not None else Matches.empty() for o in out]

    def _log_assignment(self, layer: int, desc0: torch.Tensor, desc1: torch.Tensor, valid1: torch.Tensor) -> torch.Tensor:
        """kornia's ``MatchAssignment`` + ``sigmoid_log_double_softmax``, padded columns excluded.

        Returns (B, M, N) log assignment scores (dustbins left out), ``-inf`` at padding.
        """
        head = self.net.log_assignment[layer]
        mdesc0, mdesc1 = head.final_proj(desc0), head.final_proj(desc1)
        d = mdesc0.shape[-1]
        sim = torch.einsum("bmd,bnd->bmn", mdesc0 / d**0.25, mdesc1 / d**0.25)
        z0, z1 = head.matchability(desc0), head.matchability(desc1)
        pad = ~valid1[:, None, :]
        scores0 = functional.log_softmax(sim.masked_fill(pad, float("-inf")), 2)
        scores1 = functional.log_softmax(sim, 1)  # over image 0, which has no padding
        certainties = functional.logsigmoid(z0) + functional.logsigmoid(z1).transpose(1, 2)
        return (scores0 + scores1 + certainties).masked_fill(pad, float("-inf"))


# --- registry ----------------------------------------------------------------------------


def _glue(name: str) -> Callable[[MatchingConfig, str], Matcher]:
    def build(config: MatchingConfig, features: str) -> Matcher:
        return GlueMatcher(config, name, features)

    return build


#: matcher name -> constructor. Explicit registry: a new matcher is one line here.
MATCHERS: Mapping[str, Callable[[MatchingConfig, str], Matcher]] = {
    "lighterglue": _glue("lighterglue"),
    "lightglue": _glue("lightglue"),
    "nn-mutual": MutualNearestNeighbour,
}

#: extractor -> the matcher ``auto`` picks
AUTO_MATCHER: Mapping[str, str] = {
    "xfeat": "lighterglue",
    "aliked": "lightglue",
    "aliked-n16rot": "lightglue",
    "disk": "lightglue",
    "sift": "nn-mutual",
}


def make_matcher(config: MatchingConfig, extractor_name: str, *, name: str = "auto") -> Matcher:
    """The matcher for features of ``extractor_name``: ``name``, else ``config.matcher``;
    ``auto`` picks the glue trained for the extractor."""
    if name == "auto":
        name = config.matcher
    if name == "auto":
        name = AUTO_MATCHER.get(extractor_name, "nn-mutual")
    if name not in MATCHERS:
        raise FeatureError(f"unknown matcher {name!r}", hint=f"use auto or one of {', '.join(MATCHERS)}")
    if name in _GLUE_WEIGHTS and _glue_features(extractor_name) not in _GLUE_WEIGHTS[name]:
        fits = [g for g, f in _GLUE_WEIGHTS.items() if _glue_features(extractor_name) in f]
        raise FeatureError(
            f"{name} has no weights for {extractor_name} features",
            hint=f"use {' or '.join([*fits, 'nn-mutual'])}",
        )
    return MATCHERS[name](config, extractor_name)
