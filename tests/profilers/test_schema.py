"""The feature schema: names never change silently, and every consumer derives from it."""

from __future__ import annotations

import pytest

from tools.profilers.registry import PROFILERS, create_profiler, default_profilers
from tools.profilers.schema import (
    ABLATIONS,
    FEATURE_SCHEMA_VERSION,
    FEATURES,
    GROUPS,
    describe_features,
    feature_names,
    schema_hash,
    schema_tools,
    tool_feature_names,
)

# One entry per released schema version. Changing a name, group or scope changes the hash: add
# a NEW version here (and bump FEATURE_SCHEMA_VERSION), never edit an old entry, because
# committed profile tables and trained rankers were built against it.
SCHEMA_HASHES = {
    1: "936f6d44a8e20d6d",
}


def test_schema_hash_is_pinned_for_this_version() -> None:
    assert FEATURE_SCHEMA_VERSION in SCHEMA_HASHES, (
        f"schema version {FEATURE_SCHEMA_VERSION} has no pinned hash: add "
        f"{FEATURE_SCHEMA_VERSION}: '{schema_hash()}' to SCHEMA_HASHES"
    )
    assert schema_hash() == SCHEMA_HASHES[FEATURE_SCHEMA_VERSION], (
        "feature names/groups/scopes changed without a FEATURE_SCHEMA_VERSION bump "
        f"(hash now {schema_hash()})"
    )


def test_names_are_unique_snake_case_with_valid_groups() -> None:
    names = [spec.name for spec in FEATURES]
    assert len(names) == len(set(names))
    for spec in FEATURES:
        assert spec.name.isidentifier() and spec.name == spec.name.lower()
        assert spec.group in GROUPS
        assert spec.description.strip()
        assert spec.tool.startswith("profile_")


def test_ablation_sets_partition_the_non_summary_features() -> None:
    scene, geometry, every = (set(feature_names(name)) for name in ("scene", "geometry", "all"))
    assert scene and geometry and not scene & geometry
    assert every == {spec.name for spec in FEATURES}
    summary = set(feature_names("summary"))
    assert scene | geometry | summary == every
    assert {"sharpness_0", "appearance_color_dist", "scene_sky_ratio_0"} <= scene
    assert {"orb_matches", "xfeat_hf_ratio", "flow_spatial_std"} <= geometry
    assert set(ABLATIONS) == {"scene", "geometry", "all"}


def test_group_selection_keeps_schema_order_and_rejects_unknown_names() -> None:
    selected = feature_names(["geometry", "summary"])
    order = [spec.name for spec in FEATURES]
    assert selected == [name for name in order if name in selected]
    with pytest.raises(ValueError, match=r"unknown feature group 'textures' \(known: scene"):
        feature_names("textures")


def test_every_tool_output_model_matches_the_schema() -> None:
    assert set(schema_tools()) == set(PROFILERS)
    for name in PROFILERS:
        tool = create_profiler(name)
        assert tool.name == name
        assert list(tool.feature_names) == tool_feature_names(name)
        fields = tool.output_model.model_fields
        assert set(fields) == {"status", "message", *tool_feature_names(name)}
        schema = tool.output_model.model_json_schema()
        assert schema["properties"][tool.feature_names[0]]["description"]
        assert tool.spec()["input_schema"]["required"] == ["image0", "image1", "K0", "K1"]


def test_unknown_profiler_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"unknown profiler 'profile_sky' \(known: profile_q"):
        create_profiler("profile_sky")
    assert [tool.name for tool in default_profilers(scene_models=[])] == list(PROFILERS)


def test_feature_description_renders_every_selected_feature() -> None:
    text = describe_features("geometry")
    assert "### correspondence" in text and "### geometry" in text
    assert all(f"`{name}`" in text for name in feature_names("geometry"))
    assert "`sharpness_0`" not in text
