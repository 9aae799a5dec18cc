"""The versioned feature schema: the ONE list of profile feature names.

Every profiling tool's output model, the profile table's columns, the ranker's feature vector,
the VLM prompt and the docs are generated from :data:`FEATURES`. A feature is named once here
with its group, its scope and a one-line description; nothing else spells feature names by hand.

Changing, adding, removing or regrouping a feature changes :func:`schema_hash` and MUST come with
a bump of :data:`FEATURE_SCHEMA_VERSION` (``tests/profilers/test_schema.py`` pins the hash of
every version), because committed profile tables and trained rankers are only valid for the
schema they were built with.

Groups:
    ``quality``: blur, exposure, contrast, entropy, corner count and spread of each image;
    ``correspondence``: how many matches two matchers find, their confidence and overlap;
    ``appearance``: global appearance change between the views (histograms, pooled descriptors);
    ``geometry``: RANSAC model fits on the matches, rotation, parallax, scale change, flow;
    ``scene``: scene type and coarse semantic ratios (colour/gradient substitutes, real models);
    ``summary``: difficulty and degeneracy heuristics combining the groups above.

``appearance`` is its own group (DESIGN.md lists appearance change among correspondence
features) because the ablation needs it on the *scene* side: it is computed from whole-image
statistics, not from correspondences.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

FEATURE_SCHEMA_VERSION = 1
"""Bump on ANY change of names, groups or scopes (see the module docstring)."""

Group = Literal["quality", "correspondence", "appearance", "geometry", "scene", "summary"]
Scope = Literal["image0", "image1", "pair"]
"""``image0``/``image1``: a property of one image; ``pair``: a cross-view or pair property."""

GROUPS: tuple[Group, ...] = (
    "quality",
    "correspondence",
    "appearance",
    "geometry",
    "scene",
    "summary",
)

ABLATIONS: dict[str, tuple[Group, ...]] = {
    "scene": ("quality", "appearance", "scene"),
    "geometry": ("correspondence", "geometry"),
    "all": GROUPS,
}
"""The ranking ablation's feature sets. Summaries mix both sides, so only ``all`` holds them."""


@dataclass(frozen=True)
class FeatureSpec:
    """One profile feature: its stable name, group, scope, producing tool and meaning."""

    name: str
    group: Group
    scope: Scope
    tool: str
    description: str


CrossView = Literal["absdiff", "abslogratio", "mean", "min"]

_CROSS_TEMPLATES: dict[CrossView, str] = {
    "absdiff": "|{base}_1 - {base}_0|",
    "abslogratio": "|ln(({base}_1 + 1) / ({base}_0 + 1))|",
    "mean": "mean of {base}_0 and {base}_1",
    "min": "min of {base}_0 and {base}_1",
}


def _per_image(
    base: str, group: Group, tool: str, description: str, cross: CrossView | None = "absdiff"
) -> list[FeatureSpec]:
    """``base_0``, ``base_1`` and (unless ``cross`` is None) one cross-view feature."""
    scopes: tuple[tuple[int, Scope], ...] = ((0, "image0"), (1, "image1"))
    specs = [
        FeatureSpec(f"{base}_{index}", group, scope, tool, f"image {index}: {description}")
        for index, scope in scopes
    ]
    if cross is not None:
        specs.append(
            FeatureSpec(
                f"{base}_{cross}",
                group,
                "pair",
                tool,
                f"{_CROSS_TEMPLATES[cross].format(base=base)}: cross-view "
                f"{description.split(' (')[0]}",
            )
        )
    return specs


def _pair(name: str, group: Group, tool: str, description: str) -> FeatureSpec:
    return FeatureSpec(name, group, "pair", tool, description)


MATCH_GEOMETRY_FIELDS: dict[str, str] = {
    "h_inlier_ratio": "homography RANSAC inliers / matches",
    "f_inlier_ratio": "fundamental-matrix RANSAC inliers / matches",
    "e_inlier_ratio": "essential-matrix RANSAC inliers / matches (with K; a pure rotation's "
    "inliers count too)",
    "e_inliers": "essential-matrix RANSAC inlier count (as e_inlier_ratio)",
    "hf_ratio": "homography inliers / fundamental inliers (near 1: plane or pure rotation)",
    "planarity": "fraction of essential inliers that the homography also explains",
    "rotation_deg": "rotation angle recovered from the essential matrix (from the best-fit pure "
    "rotation when that explains the matches as well), degrees",
    "forward_motion": "|t_z| of the unit translation recovered from E (1: along the optical "
    "axis; NaN for a pure rotation)",
    "parallax_deg": "median angle between matched bearings after the best-fit pure rotation, "
    "degrees (baseline heuristic; about 0 for pure rotation)",
    "scale_change": "|log2| of the median ratio of distances between matched inlier pairs",
    "disparity": "median matched-point displacement / image-0 diagonal",
}
"""Statistics :func:`tools.profilers.two_view.two_view_stats` computes on any match set."""


def _match_geometry(prefix: str, tool: str, matcher: str) -> list[FeatureSpec]:
    return [
        _pair(f"{prefix}_{field}", "geometry", tool, f"{matcher}: {description}")
        for field, description in MATCH_GEOMETRY_FIELDS.items()
    ]


def _quality() -> list[FeatureSpec]:
    tool = "profile_quality"
    return [
        *_per_image(
            "sharpness",
            "quality",
            tool,
            "log10(1 + variance of the Laplacian) of the gray image (lower: blurrier)",
        ),
        *_per_image("brightness_mean", "quality", tool, "mean gray level in [0, 1]"),
        *_per_image("brightness_std", "quality", tool, "std of the gray level in [0, 1]"),
        *_per_image("contrast", "quality", tool, "gray std / gray mean (RMS contrast)"),
        *_per_image("entropy", "quality", tool, "entropy of the 256-bin gray histogram, bits"),
        *_per_image(
            "fast_count",
            "quality",
            tool,
            "FAST corner count (threshold 20, non-max suppression)",
            cross="abslogratio",
        ),
        *_per_image(
            "fast_uniformity",
            "quality",
            tool,
            "normalised entropy of FAST corners over an 8x8 grid (1: even spread, "
            "0: none or one cell)",
        ),
    ]


def _orb() -> list[FeatureSpec]:
    tool = "profile_orb"
    return [
        _pair(
            "orb_keypoints_min",
            "correspondence",
            tool,
            "ORB keypoints in the image with fewer (1000 asked)",
        ),
        _pair("orb_matches", "correspondence", tool, "ORB Hamming cross-check match count"),
        _pair("orb_match_ratio", "correspondence", tool, "ORB matches / orb_keypoints_min"),
        _pair(
            "orb_overlap_min",
            "correspondence",
            tool,
            "min over images of the occupied fraction of an 8x8 grid by ORB RANSAC inliers",
        ),
        *_match_geometry("orb", tool, "ORB matches"),
        _pair(
            "orb_keypoint_scale_ratio",
            "geometry",
            tool,
            "|log2| of the median size ratio of matched ORB inlier keypoints (pyramid scale)",
        ),
    ]


def _xfeat() -> list[FeatureSpec]:
    tool = "profile_xfeat"
    return [
        _pair(
            "xfeat_keypoints_min", "correspondence", tool, "XFeat keypoints in the image with fewer"
        ),
        _pair("xfeat_matches", "correspondence", tool, "XFeat mutual-nearest-neighbour matches"),
        _pair("xfeat_match_ratio", "correspondence", tool, "XFeat matches / xfeat_keypoints_min"),
        _pair(
            "xfeat_conf_mean",
            "correspondence",
            tool,
            "mean descriptor cosine similarity of XFeat matches (match confidence)",
        ),
        _pair("xfeat_conf_std", "correspondence", tool, "std of XFeat match confidence"),
        _pair(
            "xfeat_conf_high_frac",
            "correspondence",
            tool,
            "fraction of XFeat matches with confidence >= 0.9",
        ),
        *_per_image(
            "xfeat_overlap",
            "correspondence",
            tool,
            "visual overlap: occupied fraction of an 8x8 grid by confident XFeat matches "
            "(RANSAC inliers with confidence >= 0.8)",
            cross="min",
        ),
        *_match_geometry("xfeat", tool, "XFeat matches"),
    ]


def _flow() -> list[FeatureSpec]:
    tool = "profile_flow"
    return [
        _pair(
            "flow_magnitude_median",
            "geometry",
            tool,
            "median Farneback flow magnitude at 160 px / image diagonal (inner 80% of the "
            "field; Farneback fails beyond ~5% of the diagonal, see flow_warp_residual)",
        ),
        _pair(
            "flow_magnitude_p90",
            "geometry",
            tool,
            "90th percentile of the Farneback flow magnitude / image diagonal",
        ),
        _pair(
            "flow_spatial_std",
            "geometry",
            tool,
            "spatial spread of the flow field / diagonal: RMS deviation from the median flow "
            "of the 90% closest vectors (0 for a uniform shift, large for rotation about the "
            "axis, zoom or parallax)",
        ),
        _pair(
            "flow_warp_residual",
            "geometry",
            tool,
            "mean |I0 - I1 warped by the flow| in [0, 1] (occlusion, appearance change, "
            "flow failure)",
        ),
    ]


def _appearance() -> list[FeatureSpec]:
    tool = "profile_appearance"
    return [
        _pair(
            "appearance_color_dist",
            "appearance",
            tool,
            "1 - Bhattacharyya coefficient of the hue-saturation histograms",
        ),
        _pair(
            "appearance_gist_dist",
            "appearance",
            tool,
            "cosine distance of 4x4-cell gradient-orientation histograms (layout change)",
        ),
        _pair(
            "appearance_thumbnail_dist",
            "appearance",
            tool,
            "1 - normalised cross-correlation of 32x24 gray thumbnails",
        ),
        _pair(
            "appearance_xfeat_dist",
            "appearance",
            tool,
            "cosine distance of mean-pooled XFeat descriptors (NaN without XFeat)",
        ),
    ]


def _scene() -> list[FeatureSpec]:
    tool = "profile_scene"
    return [
        *_per_image(
            "scene_sky_ratio",
            "scene",
            tool,
            "fraction of pixels in smooth bright or blue regions hanging from the top "
            "border (sky substitute)",
        ),
        *_per_image(
            "scene_vegetation_ratio",
            "scene",
            tool,
            "fraction of textured green pixels (excess-green cue; vegetation substitute)",
        ),
        *_per_image(
            "scene_textureless_ratio",
            "scene",
            tool,
            "fraction of pixels with local gray std below 3 levels at 320 px",
        ),
        *_per_image(
            "scene_outdoor_score",
            "scene",
            tool,
            "heuristic outdoor likelihood in [0, 1] from sky, vegetation and lighting cues "
            "(uncalibrated)",
            cross="mean",
        ),
    ]


def _models() -> list[FeatureSpec]:
    tool = "profile_models"
    return [
        *_per_image(
            "model_indoor_prob",
            "scene",
            tool,
            "indoor probability from a user-supplied scene classifier, e.g. CLIP (NaN when absent)",
            cross="mean",
        ),
        *_per_image(
            "model_sky_ratio",
            "scene",
            tool,
            "sky pixel fraction from a user-supplied segmenter, e.g. SegFormer (NaN when absent)",
            cross=None,
        ),
        *_per_image(
            "model_vegetation_ratio",
            "scene",
            tool,
            "vegetation pixel fraction from a user-supplied segmenter (NaN when absent)",
            cross=None,
        ),
        *_per_image(
            "model_building_ratio",
            "scene",
            tool,
            "building pixel fraction from a user-supplied segmenter (NaN when absent)",
            cross=None,
        ),
        *_per_image(
            "model_dynamic_ratio",
            "scene",
            tool,
            "person/vehicle pixel fraction from a user-supplied segmenter (NaN when absent)",
            cross=None,
        ),
        _pair(
            "model_embedding_dist",
            "appearance",
            tool,
            "cosine distance of global embeddings from a user-supplied backbone, e.g. DINOv2 "
            "(NaN when absent)",
        ),
    ]


def _summary() -> list[FeatureSpec]:
    tool = "profile_summary"
    return [
        _pair(
            "difficulty",
            "summary",
            tool,
            "heuristic difficulty in [0, 1]: mean of low overlap, large rotation, appearance "
            "change, few inliers and blur terms",
        ),
        _pair(
            "degeneracy_homography",
            "summary",
            tool,
            "min(1, hf_ratio) of the best matcher: a plane or a pure rotation explains it",
        ),
        _pair(
            "degeneracy_low_parallax",
            "summary",
            tool,
            "exp(-parallax_deg / 1 degree): translation direction is ill-posed near 1",
        ),
        _pair(
            "degeneracy_few_matches",
            "summary",
            tool,
            "1 - min(1, max essential inliers over matchers / 100)",
        ),
        _pair("degeneracy_score", "summary", tool, "max of the three degeneracy terms"),
        _pair(
            "rotation_disagreement_deg",
            "summary",
            tool,
            "angle between the ORB and XFeat essential-matrix rotations, degrees (estimator "
            "disagreement)",
        ),
    ]


FEATURES: tuple[FeatureSpec, ...] = (
    *_quality(),
    *_orb(),
    *_xfeat(),
    *_flow(),
    *_appearance(),
    *_scene(),
    *_models(),
    *_summary(),
)
"""Every feature, in the fixed column order of profile tables and ranker vectors."""

FEATURES_BY_NAME: dict[str, FeatureSpec] = {spec.name: spec for spec in FEATURES}

assert len(FEATURES_BY_NAME) == len(FEATURES), "duplicate feature names in the schema"


def _resolve_groups(groups: str | Iterable[str]) -> tuple[Group, ...]:
    """Accept an ablation name (``scene``/``geometry``/``all``), a group name, or a list."""
    names = [groups] if isinstance(groups, str) else list(groups)
    resolved: list[Group] = []
    for name in names:
        if name in ABLATIONS:
            resolved.extend(ABLATIONS[name])
        elif name in GROUPS:
            resolved.append(name)
        else:
            known = ", ".join([*ABLATIONS, *(g for g in GROUPS if g not in ABLATIONS)])
            raise ValueError(f"unknown feature group '{name}' (known: {known})")
    return tuple(dict.fromkeys(resolved))


def feature_names(groups: str | Iterable[str] = "all") -> list[str]:
    """Feature names of the given groups or ablation sets, in schema order.

    >>> feature_names("geometry")[:2]
    ['orb_keypoints_min', 'orb_matches']
    """
    wanted = set(_resolve_groups(groups))
    return [spec.name for spec in FEATURES if spec.group in wanted]


def tool_feature_names(tool: str) -> list[str]:
    """Feature names a profiling tool produces, in schema order."""
    names = [spec.name for spec in FEATURES if spec.tool == tool]
    if not names:
        known = ", ".join(sorted({spec.tool for spec in FEATURES}))
        raise ValueError(f"no features for tool '{tool}' (known: {known})")
    return names


def schema_tools() -> list[str]:
    """Tools that produce features, in schema order."""
    return list(dict.fromkeys(spec.tool for spec in FEATURES))


def schema_hash(specs: Sequence[FeatureSpec] = FEATURES) -> str:
    """SHA-256 (first 16 hex digits) of the ordered (name, group, scope) list.

    Descriptions are left out on purpose: rewording one does not invalidate tables or rankers.
    """
    payload = json.dumps([[spec.name, spec.group, spec.scope] for spec in specs])
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def describe_features(groups: str | Iterable[str] = "all") -> str:
    """A Markdown list of the features by group, for prompts and docs."""
    lines = []
    wanted = _resolve_groups(groups)
    for group in wanted:
        lines.append(f"### {group}")
        lines.extend(
            f"- `{spec.name}` ({spec.scope}): {spec.description}"
            for spec in FEATURES
            if spec.group == group
        )
    return "\n".join(lines)
