"""Recipes: TOML configurations of the whole pipeline, validated, with named presets.

Each stage owns its settings (``logproc.frontend.config``, ``logproc.mapping.config``,
``logproc.localization.config``); a :class:`Recipe` composes them. A recipe file has one
table per stage (``[features]``, ``[matching]``, ``[enhance]``,
``[map]``, ``[retrieval]``, ``[global_match]``, ``[tracking]``, ``[temporal]``, ``[refine]``, ``[consensus]``,
``[imu]``, ``[plane]``,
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

from logproc.errors import LogprocError, RecipeError
from logproc.frontend.config import EnhanceConfig, FeaturesConfig, MatchingConfig, RetrievalConfig
from logproc.localization.config import (
    ConsensusConfig,
    GlobalMatchConfig,
    ImuCheckConfig,
    PlaneConfig,
    RefineConfig,
    TemporalConfig,
    TrackingConfig,
)
from logproc.mapping.config import MapConfig

RECIPES_DIR = Path(__file__).resolve().parents[1] / "recipes"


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
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    consensus: ConsensusConfig = field(default_factory=ConsensusConfig)
    imu: ImuCheckConfig = field(default_factory=ImuCheckConfig)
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
    try:
        return cls(**kwargs)
    except LogprocError as err:  # a stage config's range check
        where = f"[{prefix.rstrip('.')}] " if prefix else ""
        raise RecipeError(f"{where}{err.message}", path=source) from err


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
        # TOML has no null: an optional field given in a recipe holds its non-None type
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(options) != 1:
            raise RecipeError(f"{key!r}: unsupported type", path=source)
        return _coerce(options[0], value, source, key)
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
