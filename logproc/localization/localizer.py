"""What localization loads once: the map, its retrieval index, the networks, the ground plane."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from logproc.errors import LocalizationError
from logproc.frontend import retrieve
from logproc.frontend.enhance.apply import Enhancer, recipe_enhancer
from logproc.frontend.feature_cache import FeatureCache
from logproc.frontend.features import Extractor, config_fingerprint, make_extractor
from logproc.frontend.matching import Matcher, make_matcher
from logproc.localization.tracking import MapPoints
from logproc.mapping.store import Map, open_map
from logproc.recipes import Recipe

if TYPE_CHECKING:
    from logproc.localization.plane.ground import GroundPlane


@dataclass
class Localizer:
    """The map and the networks a mission is localized with.

    Picklable parts (``the_map``, ``index``) can be shipped to workers and the rest rebuilt
    there with :meth:`from_parts`."""

    recipe: Recipe
    the_map: Map
    index: retrieve.RetrievalIndex
    extractor: Extractor
    matcher: Matcher
    enhancer: Enhancer | None
    #: in-plane rotations (degrees) of each mission frame whose features are extracted
    variants: list[int]
    #: the map's ground plane when the plane stage can run on it, else None and why not
    ground: GroundPlane | None = None
    ground_missing_why: str = ""
    #: the map's points as tracking and densifying match them (None when both are off)
    points: MapPoints | None = None

    @staticmethod
    def load(map_dir: Path, recipe: Recipe, *, mission: Path, cache_dir: Path, quiet: bool) -> Localizer:
        the_map = open_map(map_dir)
        index = retrieve.load_retrieval(Path(map_dir) / "retrieval.npz")
        return Localizer.from_parts(recipe, the_map, index, mission=mission, cache_dir=cache_dir, quiet=quiet)

    @staticmethod
    def from_parts(
        recipe: Recipe, the_map: Map, index: retrieve.RetrievalIndex, *, mission: Path, cache_dir: Path, quiet: bool
    ) -> Localizer:
        from logproc.localization.plane.phase import ground_of

        check_compatible(the_map, recipe)
        # Map and mission must see the same enhancer: features are compared across them.
        map_model = the_map.info.get("enhancer", {}).get("model") if recipe.enhance.method == "learned" else None
        ground, why = ground_of(the_map, recipe.plane, recipe.seed) if recipe.plane.mode != "off" else (None, "plane stage off")
        return Localizer(
            recipe=recipe,
            the_map=the_map,
            index=index,
            extractor=make_extractor(recipe.features),
            matcher=make_matcher(recipe.matching, recipe.features.extractor),
            enhancer=recipe_enhancer(recipe.enhance, [mission], cache_dir, seed=recipe.seed, quiet=quiet, model=map_model),
            variants=sorted({v % 360 for v in recipe.features.query_rotations_deg} | {0}),
            ground=ground,
            ground_missing_why=why,
            points=MapPoints.of(the_map) if recipe.tracking.enabled or recipe.global_match.densify_frames > 0 else None,
        )

    def feature_cache_name(self, chunk: int | None = None) -> str:
        """The mission feature cache's file name for this recipe and enhancer."""
        return feature_cache_name(self.recipe, chunk, enhancer=self.enhancer)

    def feature_cache(self, path: Path, *, overwrite: bool) -> FeatureCache:
        config = self.recipe.features
        return FeatureCache(path, config_fingerprint(config), mode="w" if overwrite else "a", config=config.to_dict())


def check_compatible(the_map: Map, recipe: Recipe) -> None:
    """Refuse a recipe whose front end differs from the one the map was built with."""
    for section, keys in (("features", ("extractor", "max_keypoints", "resize_max")), ("enhance", ("method",))):
        built = the_map.config.get(section, {})
        wanted = recipe.to_dict()[section]
        for key in keys:
            if built.get(key) == wanted[key]:
                continue
            raise LocalizationError(
                f"the map was built with {section}.{key} = {built.get(key)!r}, the recipe asks for {wanted[key]!r}",
                path=the_map.directory,
                hint="rebuild the map with this recipe, or use the recipe the map was built with",
            )


def feature_cache_name(recipe: Recipe, chunk: int | None = None, *, enhancer: Enhancer | None = None) -> str:
    """The mission feature cache's file name, after its configuration (and chunk).

    A learned ``enhancer``'s description (its model file's hash included) is part of the name:
    the recipe names no model when the map trains its own, and a map rebuilt with another
    model must not reuse features of images the old one enhanced.
    """
    stem = f"features-{recipe.fingerprint('features', 'enhance')}"
    if enhancer is not None and recipe.enhance.method == "learned":
        described = json.dumps(enhancer.describe(), sort_keys=True).encode()
        stem += f"-enhancer{hashlib.sha256(described).hexdigest()[:8]}"
    return f"{stem}.h5" if chunk is None else f"{stem}-chunk{chunk:04d}.h5"
