"""Every default estimator on a rendered scene, on bad input, and in the original image frame."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from _estimator_scenes import SyntheticPair, sampson_errors

from tools.core.metrics import pose_errors
from tools.core.pair import ImagePair
from tools.estimators.registry import BUILTIN_ESTIMATORS, create_estimator

# Bad-input runs shrink everything to this side: it exercises the same resize path as full
# size, at a fraction of the cost.
SMALL_SIDE = 160
# Every built-in that runs offline (the default set plus registered non-defaults such as akaze;
# LoFTR without its weights is covered by test_loftr.py).
RUNNABLE = tuple(
    spec.name for spec in BUILTIN_ESTIMATORS if create_estimator(spec.name).availability().available
)


# > 5 s each on a shared 2-core CPU (aliked_lightglue_1024 upscales the 320x240 views to 1024).
SLOW = {"aliked_lightglue_1024"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW else n for n in RUNNABLE]
)
def test_estimator_recovers_the_rendered_pose(name: str, box_pair: SyntheticPair) -> None:
    result = create_estimator(name).estimate(
        box_pair.image0, box_pair.image1, box_pair.K0, box_pair.K1
    )
    candidate = result.candidate
    assert candidate.status == "ok", candidate.message
    e_R, e_t = pose_errors(candidate.cam1_from_cam0, box_pair.cam1_from_cam0)
    assert e_R < 2.0 and e_t < 10.0, (e_R, e_t)
    assert candidate.num_inliers >= 30
    assert 0 < candidate.inlier_ratio <= 1
    assert {"extract", "match", "solve"} <= set(candidate.runtime_s) or {"match", "solve"} <= set(
        candidate.runtime_s
    )
    assert candidate.total_s >= sum(candidate.runtime_s.values()) - 1e-6
    # correspondences are in the original pixel frame and agree with the true geometry
    assert result.correspondences is not None
    points0, points1, _, inliers = result.correspondences.arrays()
    assert len(points0) == candidate.num_matches and inliers.sum() == candidate.num_inliers
    assert (
        np.median(
            sampson_errors(
                points0[inliers],
                points1[inliers],
                box_pair.K0,
                box_pair.K1,
                box_pair.cam1_from_cam0,
            )
        )
        < 1.0
    )


@pytest.mark.parametrize("name", ["sift", "xfeat_lighterglue"])
def test_downsized_estimates_come_back_in_the_original_frame(
    name: str, box_pair: SyntheticPair
) -> None:
    # Upscale the pair 2.5x (K scaled with it): the estimator works at 320 px and must map its
    # matches back to the 800x600 originals.
    factor = 2.5
    size = (800, 600)
    images = [
        cv2.resize(image, size, interpolation=cv2.INTER_CUBIC)
        for image in (box_pair.image0, box_pair.image1)
    ]
    K = box_pair.K0.copy()
    K[:2, :2] *= factor
    K[:2, 2] = (K[:2, 2] + 0.5) * factor - 0.5
    result = create_estimator(name, long_side=320).estimate(images[0], images[1], K, K)
    assert result.candidate.status == "ok", result.candidate.message
    e_R, _ = pose_errors(result.candidate.cam1_from_cam0, box_pair.cam1_from_cam0)
    assert e_R < 2.0
    assert result.correspondences is not None
    points0, points1, _, inliers = result.correspondences.arrays()
    assert points0[:, 0].max() > 400  # original pixels, not working ones
    assert (
        np.median(sampson_errors(points0[inliers], points1[inliers], K, K, box_pair.cam1_from_cam0))
        < 2.0
    )


def test_the_seed_makes_estimates_repeatable(box_pair: SyntheticPair) -> None:
    estimator = create_estimator("orb_teblid")
    first = estimator.estimate(box_pair.image0, box_pair.image1, box_pair.K0, box_pair.K1, seed=3)
    again = estimator.estimate(box_pair.image0, box_pair.image1, box_pair.K0, box_pair.K1, seed=3)
    assert first.candidate.cam1_from_cam0 == again.candidate.cam1_from_cam0
    assert first.correspondences == again.correspondences


@pytest.fixture(scope="module")
def bad_inputs(box_pair: SyntheticPair) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """name → (image0, image1, K) for the inputs no estimator may raise on (built once)."""
    pair = box_pair
    gray = [cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) for image in (pair.image0, pair.image1)]
    rgba = [
        np.dstack([image, np.full(image.shape[:2], 255, np.uint8)])
        for image in (pair.image0, pair.image1)
    ]
    deep = [image.astype(np.uint16) * 257 for image in (pair.image0, pair.image1)]
    huge_factor = 12.5  # 4000x3000: shrunk to the working size, K scaled with it
    huge = [
        cv2.resize(image, (4000, 3000), interpolation=cv2.INTER_LINEAR)
        for image in (pair.image0, pair.image1)
    ]
    K_huge = pair.K0.copy()
    K_huge[:2, :2] *= huge_factor
    K_huge[:2, 2] = (K_huge[:2, 2] + 0.5) * huge_factor - 0.5
    flat = np.full((240, 320, 3), 128, np.uint8)
    return {
        "grayscale": (gray[0], gray[1], pair.K0),
        "rgba": (rgba[0], rgba[1], pair.K0),
        "16bit": (deep[0], deep[1], pair.K0),
        "tiny": (pair.image0[:20, :30], pair.image1[:20, :30], pair.K0),
        "huge": (huge[0], huge[1], K_huge),
        "identical": (pair.image0, pair.image0.copy(), pair.K0),
        "textureless": (flat, flat.copy(), pair.K0),
        "one_textureless": (pair.image0, flat, pair.K0),
    }


EXPECTED_STATUS = {
    "grayscale": {"ok"},
    "rgba": {"ok"},
    "16bit": {"ok"},
    "huge": {"ok"},
    "tiny": {"failed"},
    "identical": {"degenerate"},
    "textureless": {"degenerate", "failed"},
    "one_textureless": {"degenerate", "failed"},
}


@pytest.mark.parametrize("case", sorted(EXPECTED_STATUS))
@pytest.mark.parametrize("name", RUNNABLE)
def test_bad_input_gives_a_status_never_an_exception(
    name: str, case: str, bad_inputs: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
) -> None:
    image0, image1, K = bad_inputs[case]
    estimator = create_estimator(name, long_side=SMALL_SIDE)
    candidate = estimator.estimate(image0, image1, K, K).candidate
    assert candidate.status in EXPECTED_STATUS[case], (candidate.status, candidate.message)
    assert candidate.ok == (candidate.status == "ok")
    if candidate.status != "ok":
        assert candidate.message
    if case == "tiny":
        assert "smaller than 32 px" in candidate.message


def test_malformed_intrinsics_are_misuse(box_pair: SyntheticPair) -> None:
    estimator = create_estimator("sift")
    with pytest.raises(ValueError, match="K0"):
        estimator.estimate(box_pair.image0, box_pair.image1, np.eye(2), box_pair.K1)
    with pytest.raises(ValueError, match="focal"):
        estimator.estimate(box_pair.image0, box_pair.image1, box_pair.K0, np.diag([0, 1, 1.0]))


def test_estimate_pair_reads_files_and_reports_unreadable_ones(
    box_pair: SyntheticPair, tmp_path: Path
) -> None:
    path0, path1 = tmp_path / "a.png", tmp_path / "b.png"
    cv2.imwrite(str(path0), cv2.cvtColor(box_pair.image0, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(path1), cv2.cvtColor(box_pair.image1, cv2.COLOR_RGB2BGR))
    K = box_pair.K0.tolist()
    estimator = create_estimator("akaze")
    good = estimator.estimate_pair(ImagePair(pair_id="p", image0=path0, image1=path1, K0=K, K1=K))
    assert good.candidate.status == "ok"
    assert "load" in good.candidate.runtime_s
    (tmp_path / "corrupt.png").write_bytes(b"not a png")
    for broken in (tmp_path / "missing.png", tmp_path / "corrupt.png"):
        pair = ImagePair(pair_id="p", image0=path0, image1=broken, K0=K, K1=K)
        candidate = estimator.estimate_pair(pair).candidate
        assert candidate.status == "failed"
        assert str(broken) in candidate.message
