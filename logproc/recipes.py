"""Recipes: TOML configurations of the whole pipeline, validated, with named presets.

A recipe file has one table per stage (``[features]``, ``[matching]``, ``[enhance]``,
``[map]``, ``[retrieval]``, ``[global_match]``, ``[temporal]``, ``[refine]``, ``[plane]``,
``[run]``) plus top-level
``name``, ``description`` and ``extends`` (the name of a preset or a path it overrides).
Unknown keys are rejected with the list of valid ones; wrong types are rejected with the
expected type. Named presets live in ``recipes/NAME.toml`` at the repository root.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

from logproc.errors import RecipeError

RECIPES_DIR = Path(__file__).resolve().parents[1] / "recipes"


@dataclass(frozen=True)
class FeaturesConfig:
    extractor: str = "xfeat"
    max_keypoints: int = 1024
    resize_max: int = 640
    #: In-plane rotations (degrees, multiples of 90) of the query tried in global matching;
    #: needed when the mission flies the opposite heading and the extractor is not invariant.
    query_rotations_deg: tuple[int, ...] = (0,)


@dataclass(frozen=True)
class MatchingConfig:
    matcher: str = "auto"  # auto: LighterGlue for XFeat, LightGlue for ALIKED/DISK
    min_score: float = 0.1


@dataclass(frozen=True)
class EnhanceConfig:
    method: str = "none"  # none | clahe | grayworld | blur | learned
    model: str = ""  # a model file for "learned"; empty: train on the map recording
    train_epochs: int = 10
    train_max_frames: int = 500


@dataclass(frozen=True)
class MapConfig:
    #: matcher for the map's pairs: the known poses verify every match (epipolar), so the
    #: fast mutual nearest neighbour is enough here; "auto" uses [matching].matcher
    matcher: str = "auto"
    neighbours: int = 50  # temporal neighbours matched per map frame (paper: 50)
    covisible_pairs: int = 10  # extra pairs per frame chosen from the known poses (revisits)
    max_epipolar_error_px: float = 4.0
    min_track_length: int = 2
    max_reprojection_error_px: float = 4.0
    min_triangulation_angle_deg: float = 1.5
    #: keep the map frames' (enhanced) images in ``images/``: the plane stage renders them
    keep_images: bool = False


@dataclass(frozen=True)
class RetrievalConfig:
    descriptor: str = "vlad"  # vlad | mean
    num_clusters: int = 64
    top_k: int = 10  # N_r


@dataclass(frozen=True)
class GlobalMatchConfig:
    min_inliers: int = 50  # s: frames with at least this many PnP inliers become anchors
    ransac_max_error_px: float = 12.0
    min_inlier_ratio: float = 0.0
    match_batch: int = 0  # retrieved frames matched per step (0: all at once)
    early_stop_inliers: int = 0  # stop matching once a pose has this many inliers (0: never)
    #: give up on a frame once its matched map frames gave fewer 2D-3D links than this per
    #: frame on average (0: never): at that rate all retrieved frames together could not
    #: give ``min_inliers`` links, let alone inliers (checked after each batch)
    min_links_per_frame: float = 0.0
    #: PnP per group of retrieved frames that share map points, best group wins (hloc's
    #: covisibility clustering): wrong retrievals on repetitive ground do not mix in
    covisibility_clustering: bool = False


@dataclass(frozen=True)
class TemporalConfig:
    enabled: bool = True
    window: int = 30  # L
    iterations: int = 10
    max_anchors: int = 6  # nearest anchors in the window matched per frame
    map_frames: int = 3  # map frames that support the window's anchors, matched too
    #: anchors with fewer inliers than this are re-estimated with the links of their
    #: window's anchors added to their own, kept when more links agree (0: off)
    reinforce_below: int = 0


@dataclass(frozen=True)
class RefineConfig:
    enabled: bool = True
    min_inliers: int = 15
    bundle_adjust: bool = True


@dataclass(frozen=True)
class PlaneConfig:
    """Ortho-rectified matching over flat ground (see :mod:`logproc.stages.plane`)."""

    #: off | auto (when the map is flat and frames are left after global matching) | on
    mode: Literal["off", "auto", "on"] = "off"
    #: the map is flat when this share of its points lie within ``tolerance`` of one plane
    min_plane_fraction: float = 0.35
    tolerance: float = 0.03  # x median camera height above the plane
    #: ortho resolution: metres per pixel = this x median map camera height / focal length
    resolution: float = 3.0
    max_ortho_px: int = 768  # longest side of an ortho view (the resolution coarsens beyond)
    max_incidence_deg: float = 78.0  # ground seen more obliquely than this is not rendered
    map_frames: int = 5  # map frames rendered and matched per pose guess
    min_inliers: int = 50
    ransac_max_error_px: float = 6.0
    #: a tracked pose farther than this from its guess is a jump (aliasing), not a pose
    max_jump_height: float = 0.5  # x camera height
    max_jump_deg: float = 20.0
    max_gap: int = 5  # failed frames a track coasts over (constant velocity)
    #: where the search with no prior takes "up" from: the IMU's mean specific force (its
    #: axes taken as the camera's optical axes), or nowhere (tracking from anchors only)
    gravity: Literal["imu", "none"] = "imu"
    search_frames: int = 24  # most frames searched with no prior per mission
    search_stride: int = 4  # searched frames are at least this far apart
    search_candidates: int = 3  # best similarity hypotheses refined per searched frame
    #: adjust all poses jointly with matches between mission frames up to ``adjust_gap``
    #: apart (ground points on the plane), adding failed frames those matches localize
    #: (on pool_survey's tile grid, pairs 2 apart were aliased more often: 95.4 vs 92.3 % tight)
    adjust: bool = True
    adjust_gap: int = 1
    #: the gyro's rotation between consecutive frames, as a prior of this standard deviation
    #: in the adjustment (0: not used); pool_survey's IMU: 0.02 deg median error per 0.2 s
    gyro_sigma_deg: float = 0.02


@dataclass(frozen=True)
class RunConfig:
    """Inputs of ``logproc run`` (paths relative to the recipe file; empty: give them on the
    command line)."""

    map_recording: str = ""
    mission_recording: str = ""
    ground_truth: str = ""
    work_dir: str = ""


@dataclass(frozen=True)
class Recipe:
    name: str = "default"
    description: str = ""
    seed: int = 0
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    matching: MatchingConfig = field(default_factory=MatchingConfig)
    enhance: EnhanceConfig = field(default_factory=EnhanceConfig)
    map: MapConfig = field(default_factory=MapConfig)
    retrieval: RetrievalConfig = field(default_factory=RetrievalConfig)
    global_match: GlobalMatchConfig = field(default_factory=GlobalMatchConfig)
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def fingerprint(self, *sections: str) -> str:
        """Short hash of the named sections (all when none): names caches after their config."""
        data = self.to_dict()
        if sections:
            data = {s: data[s] for s in sections}
        text = json.dumps(data, sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()[:12]


T = TypeVar("T")


def preset_names() -> list[str]:
    return sorted(p.stem for p in RECIPES_DIR.glob("*.toml"))


def load_recipe(name_or_path: str | Path, overrides: dict[str, Any] | None = None) -> Recipe:
    """A preset name (``recipes/NAME.toml``) or a TOML file -> validated :class:`Recipe`."""
    data = _load_table(name_or_path, seen=())
    if overrides:
        data = _merge(data, overrides)
    data.pop("extends", None)
    return _build(Recipe, data, str(name_or_path), "")


def recipe_from_dict(data: dict[str, Any], source: str = "<dict>") -> Recipe:
    return _build(Recipe, dict(data), source, "")


def _resolve(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise RecipeError("recipe file not found", path=path)
        return path
    preset = RECIPES_DIR / f"{name_or_path}.toml"
    if not preset.is_file():
        raise RecipeError(
            f"unknown recipe {str(name_or_path)!r}",
            hint=f"use a TOML file or one of: {', '.join(preset_names())}",
        )
    return preset


def _load_table(name_or_path: str | Path, seen: tuple[Path, ...]) -> dict[str, Any]:
    path = _resolve(name_or_path)
    if path.resolve() in seen:
        raise RecipeError("recipe extends itself (cycle)", path=path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise RecipeError(f"cannot read recipe: {err}", path=path) from err
    base = data.get("extends")
    if base is None:
        return data
    if not isinstance(base, str):
        raise RecipeError("'extends' must be a recipe name or path", path=path)
    base_path = Path(base)
    if not base_path.is_absolute() and (path.parent / base).exists():
        base = str(path.parent / base)
    parent = _load_table(base, (*seen, path.resolve()))
    parent.pop("extends", None)
    parent.pop("description", None)
    return _merge(parent, data)


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _build(cls: type[T], data: dict[str, Any], source: str, prefix: str) -> T:
    assert dataclasses.is_dataclass(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    if prefix == "":
        data.pop("extends", None)
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"[{prefix.rstrip('.')}]" if prefix else "top level"
        raise RecipeError(
            f"unknown key {prefix}{unknown[0]!r} at {where}",
            path=source,
            hint=f"valid keys: {', '.join(sorted(fields))}",
        )
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        kwargs[name] = _coerce(hints[name], value, source, f"{prefix}{name}")
    return cls(**kwargs)


def _coerce(hint: Any, value: Any, source: str, key: str) -> Any:
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, dict):
            raise RecipeError(f"{key!r} must be a table", path=source)
        return _build(hint, dict(value), source, f"{key}.")
    origin = typing.get_origin(hint)
    if origin is Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            raise RecipeError(
                f"{key!r} must be one of {', '.join(map(repr, allowed))}, got {value!r}", path=source
            )
        return value
    if origin is tuple:
        (item,) = {a for a in typing.get_args(hint) if a is not Ellipsis}
        if not isinstance(value, list | tuple):
            raise RecipeError(f"{key!r} must be a list", path=source)
        return tuple(_coerce(item, v, source, key) for v in value)
    if origin in (types.UnionType, typing.Union):
        raise RecipeError(f"{key!r}: unsupported type", path=source)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float) and isinstance(value, bool):
        raise RecipeError(f"{key!r} must be a {hint.__name__}, got {value!r}", path=source)
    if not isinstance(value, hint):
        raise RecipeError(
            f"{key!r} must be a {hint.__name__}, got {type(value).__name__} {value!r}",
            path=source,
        )
    return value
