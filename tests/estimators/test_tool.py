"""``estimate_<name>`` tools: schema, run, correspondences stashed in the run cache."""

from __future__ import annotations

from pathlib import Path

import cv2
import pytest
from _estimator_scenes import SyntheticPair

from agentkit.errors import ToolInputError
from agentkit.tool import ToolContext
from tools.estimators.registry import DEFAULT_ESTIMATORS
from tools.estimators.tool import (
    EstimateInput,
    EstimateOutput,
    EstimateTool,
    correspondences_key,
    estimator_tools,
)


def parse(tool: EstimateTool, raw: dict[str, object]) -> EstimateInput:
    args = tool.parse_input(raw)
    assert isinstance(args, EstimateInput)
    return args


@pytest.fixture
def pair_files(box_pair: SyntheticPair, tmp_path: Path) -> dict[str, object]:
    paths = []
    for index, image in enumerate((box_pair.image0, box_pair.image1)):
        path = tmp_path / f"view{index}.png"
        cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        paths.append(str(path))
    return {
        "image0": paths[0],
        "image1": paths[1],
        "K0": box_pair.K0.tolist(),
        "K1": box_pair.K1.tolist(),
    }


def test_tools_are_named_after_the_registry() -> None:
    tools = estimator_tools()
    assert [tool.name for tool in tools] == [f"estimate_{name}" for name in DEFAULT_ESTIMATORS]
    for tool in tools:
        spec = tool.spec()
        assert spec["input_schema"]["required"] == ["image0", "image1", "K0", "K1"]
        assert "Traits:" in spec["description"]


def test_run_stashes_correspondences_and_omits_them_by_default(
    pair_files: dict[str, object],
) -> None:
    tool = estimator_tools(["sift"])[0]
    ctx = ToolContext(seed=0)
    args = parse(tool, pair_files)
    output = tool.run(args, ctx)
    assert isinstance(tool.check_output(output), EstimateOutput)
    assert output.candidate.status == "ok"
    assert output.correspondences is None
    stashed = ctx.cache[correspondences_key("sift")]
    assert len(stashed.points0) == output.candidate.num_matches
    asked = tool.run(parse(tool, {**pair_files, "return_correspondences": True}), ctx)
    assert asked.correspondences == stashed  # same input and seed: the same matches


def test_missing_image_is_a_failed_candidate(pair_files: dict[str, object], tmp_path: Path) -> None:
    tool = estimator_tools(["akaze"])[0]
    args = parse(tool, {**pair_files, "image1": str(tmp_path / "gone.png")})
    output = tool.run(args, ToolContext())
    assert output.candidate.status == "failed"
    assert "gone.png" in output.candidate.message


@pytest.mark.parametrize(
    "bad",
    [
        {"K0": [[1, 0], [0, 1]]},
        {"K1": [[0, 0, 1], [0, 1, 1], [0, 0, 1]]},
        {"image0": 3},
        {"extra": True},
    ],
)
def test_bad_arguments_are_rejected_before_running(
    pair_files: dict[str, object], bad: dict[str, object]
) -> None:
    tool = estimator_tools(["sift"])[0]
    with pytest.raises(ToolInputError):
        tool.parse_input({**pair_files, **bad})


def test_the_run_seed_reaches_the_solver(pair_files: dict[str, object]) -> None:
    tool: EstimateTool = estimator_tools(["orb_teblid"])[0]
    args = parse(tool, pair_files)
    first = tool.run(args, ToolContext(seed=5)).candidate
    again = tool.run(args, ToolContext(seed=5)).candidate
    assert first.cam1_from_cam0 == again.cam1_from_cam0
