from __future__ import annotations

from pathlib import Path

import pytest

from logproc.errors import RecipeError
from logproc.recipes import Recipe, load_recipe, preset_names


def test_default_preset_loads() -> None:
    assert "default" in preset_names()
    recipe = load_recipe("default")
    assert recipe.name == "default"
    assert recipe.features.extractor == "xfeat"


def test_unknown_key_rejected_with_valid_keys(tmp_path: Path) -> None:
    path = tmp_path / "r.toml"
    path.write_text('[temporal]\nwindwo = 3\n')
    with pytest.raises(RecipeError) as info:
        load_recipe(path)
    text = info.value.one_line()
    assert "windwo" in text and "window" in text and str(path) in text


def test_wrong_type_rejected(tmp_path: Path) -> None:
    path = tmp_path / "r.toml"
    path.write_text('[temporal]\nwindow = "thirty"\n')
    with pytest.raises(RecipeError, match="must be a int"):
        load_recipe(path)
    path.write_text('[temporal]\nenabled = 1\n')
    with pytest.raises(RecipeError, match="must be a bool"):
        load_recipe(path)


def test_extends_and_overrides(tmp_path: Path) -> None:
    base = tmp_path / "base.toml"
    base.write_text('name = "base"\n[temporal]\nwindow = 12\niterations = 3\n')
    child = tmp_path / "child.toml"
    child.write_text('extends = "base.toml"\nname = "child"\n[temporal]\niterations = 5\n')
    recipe = load_recipe(child, overrides={"global_match": {"min_inliers": 20}})
    assert (recipe.name, recipe.temporal.window, recipe.temporal.iterations) == ("child", 12, 5)
    assert recipe.global_match.min_inliers == 20
    assert recipe.global_match.ransac_max_error_px == 12.0  # int/float coercion kept defaults
    assert recipe.fingerprint("features") == Recipe().fingerprint("features")  # untouched: the defaults
    assert recipe.fingerprint("temporal") != load_recipe("default").fingerprint("temporal")


def test_cycle_and_unknown_preset(tmp_path: Path) -> None:
    a = tmp_path / "a.toml"
    a.write_text('extends = "a.toml"\n')
    with pytest.raises(RecipeError, match="cycle"):
        load_recipe(a)
    with pytest.raises(RecipeError, match="unknown recipe"):
        load_recipe("no-such-preset")


def test_a_choice_outside_its_values_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "r.toml"
    path.write_text('extends = "default"\n[plane]\nmode = "sometimes"\n')
    with pytest.raises(RecipeError, match=r"'plane\.mode' must be one of 'off', 'auto', 'on'"):
        load_recipe(path)
    path.write_text('extends = "default"\n[plane]\nmode = "auto"\n')
    assert load_recipe(path).plane.mode == "auto"
