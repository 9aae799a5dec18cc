"""The VLM coding agent end to end over a FAKE transport, with real sandboxed code."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from agents.sandbox import SandboxLimits
from agents.vlm.fake import fake_refusal, fake_text, fake_tool_use, rate_limited, timed_out
from agents.vlm_coder import CoderConfig, VLMCoder, answer_to_candidate, parse_pose_answer

if TYPE_CHECKING:  # fixture types only; conftest is not imported at run time
    from conftest import ClientFactory

    from agents.vlm.fake import FakeStep
    from tools.core.pair import ImagePair

# What a model might write: SIFT, ratio test, essential matrix, recoverPose. (Written here by
# hand for the FAKE transport; it runs for real in the sandbox.)
POSE_CODE = """
import json, cv2, numpy as np
K0 = np.array(%(K0)s); K1 = np.array(%(K1)s)
g0 = cv2.imread('image0.png', cv2.IMREAD_GRAYSCALE)
g1 = cv2.imread('image1.png', cv2.IMREAD_GRAYSCALE)
sift = cv2.SIFT_create(4000)
k0, d0 = sift.detectAndCompute(g0, None); k1, d1 = sift.detectAndCompute(g1, None)
pairs = cv2.BFMatcher().knnMatch(d0, d1, k=2)
good = [m for m, n in pairs if m.distance < 0.8 * n.distance]
p0 = np.float64([k0[m.queryIdx].pt for m in good])
p1 = np.float64([k1[m.trainIdx].pt for m in good])
n0 = cv2.undistortPoints(p0.reshape(-1, 1, 2), K0, None)
n1 = cv2.undistortPoints(p1.reshape(-1, 1, 2), K1, None)
E, mask = cv2.findEssentialMat(n0, n1, np.eye(3), cv2.RANSAC, 0.999, 1e-3)
_, R, t, _ = cv2.recoverPose(E, n0, n1, np.eye(3), mask=mask)
print(json.dumps({"R": R.tolist(), "t": t.ravel().tolist()}))
"""

FAST = CoderConfig(
    max_turns=4,
    total_time_s=60.0,
    sandbox=SandboxLimits(wall_time_s=20.0, cpu_time_s=20, memory_bytes=2 * 1024**3),
)


def _echo_stdout(request: Mapping[str, Any]) -> dict[str, Any]:
    """FAKE final turn: answer with what the last run_python printed."""
    result = request["messages"][-1]["content"][0]
    assert result["type"] == "tool_result"
    stdout = json.loads(result["content"])["stdout"]
    return fake_text(f"Done. The pose is:\n{stdout}")


def _events(trace: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in trace.read_text().splitlines()]


def test_the_coder_runs_code_and_answers_a_good_pose(
    make_client: ClientFactory, sample_pair: ImagePair, tmp_path: Path
) -> None:
    code = POSE_CODE % {"K0": pair_K(sample_pair.K0), "K1": pair_K(sample_pair.K1)}
    client, transport = make_client(
        [rate_limited(0.1), fake_tool_use(code, "toolu_FAKE_1"), _echo_stdout]
    )
    trace = tmp_path / "coder.jsonl"
    result = VLMCoder(client, FAST).run(sample_pair, trace_path=trace)
    assert result.status == "ok", result.reason
    assert (
        result.e_R is not None and result.e_R < 5.0 and result.e_t is not None and result.e_t < 20.0
    )
    first = transport.requests[0]
    assert [t["name"] for t in first["tools"]] == ["run_python"]
    assert [b["type"] for b in first["messages"][0]["content"]] == ["image", "image", "text"]
    assert "535.4" in first["messages"][0]["content"][2]["text"]  # the intrinsics
    events = _events(trace)
    calls = [e for e in events if e["kind"] == "decision" and e["name"] == "llm_call"]
    assert len(calls) == 2 and calls[0]["payload"]["attempts"][0]["status"] == 429
    assert all("cost_usd" in c["payload"]["usage"] for c in calls)
    tool_result = next(e for e in events if e["kind"] == "tool_result")
    assert tool_result["output"]["exit_code"] == 0 and tool_result["output"]["isolation"]
    assert '"data"' not in trace.read_text()  # base64 images are elided from the trace


def pair_K(K: list[list[float]]) -> str:
    return json.dumps(K)


def test_the_last_turn_switches_tools_off(
    make_client: ClientFactory, sample_pair: ImagePair
) -> None:
    loop_code = "print('still working')"
    steps = [fake_tool_use(loop_code, f"toolu_FAKE_{i}") for i in range(1, 4)]
    steps.append(fake_text('{"R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0,0,0]}'))
    client, transport = make_client(steps)
    result = VLMCoder(client, FAST).run(sample_pair)
    assert transport.calls == 4
    assert transport.requests[-1]["tool_choice"] == {"type": "none"}
    assert "last turn" in transport.requests[-1]["messages"][-1]["content"][-1]["text"]
    assert result.status == "failed" and "identity/zero" in result.reason
    assert result.e_R == 180.0  # a failure scores as the worst error


@pytest.mark.parametrize(
    ("steps", "reason"),
    [
        ([fake_refusal()], "refused"),
        ([fake_text("I think the camera moved left.")], "unusable answer"),
        ([fake_text('{"R": [[1,0],[0,1]], "t": [1,0,0]}')], "3x3"),
        ([timed_out(), timed_out(), timed_out()], "VLM call failed"),
    ],
)
def test_failures_become_failed_rows(
    make_client: ClientFactory, sample_pair: ImagePair, steps: list[FakeStep], reason: str
) -> None:
    client, _ = make_client(steps)
    result = VLMCoder(client, FAST).run(sample_pair)
    assert result.status == "failed" and reason in result.reason
    assert result.estimator == "vlm_coder"


def test_parse_pose_answer_takes_the_json_in_prose() -> None:
    R, t = parse_pose_answer('Result: {"R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0.1, 0, 0]} done')
    assert R.shape == (3, 3) and t.tolist() == [0.1, 0.0, 0.0]


def test_answers_are_cleaned_into_candidates() -> None:
    c, s = np.cos(0.1), np.sin(0.1)
    rounded = np.round([[c, -s, 0], [s, c, 0], [0, 0, 1]], 3)
    candidate = answer_to_candidate(rounded, np.array([2.0, 0, 0]))
    assert candidate.ok and candidate.cam1_from_cam0 is not None
    assert candidate.cam1_from_cam0.t == [1.0, 0.0, 0.0]
    assert not answer_to_candidate(np.eye(3) * 2, np.ones(3)).ok
