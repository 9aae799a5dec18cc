"""The VLM ranker over a FAKE transport: valid answers, repairs, fallbacks, the PoseAgent loop."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from agents.pose_agent import PoseAgent
from agents.vlm.fake import fake_refusal, fake_text, rate_limited, timed_out
from policies.registry import create_planner, planner_names
from policies.route import RouteContext
from policies.vlm_ranker import RankingError, VLMRanker, parse_ranking
from tools.core.pair import ImagePair

if TYPE_CHECKING:  # fixture types only; conftest is not imported at run time
    from conftest import ClientFactory, Sleeps


FAST_ESTIMATORS = ["sift", "orb_teblid"]

CANDIDATES = ["sift", "orb_teblid", "akaze"]


def _context(sample_pair) -> RouteContext:
    return RouteContext(
        pair_id="p",
        features={"orb_match_count_v0": 123.0, "quality_blur_0": None},
        candidates=CANDIDATES,
        images=[str(sample_pair.image0), str(sample_pair.image1)],
    )


def _ranking(*names: str) -> dict:  # type: ignore[type-arg]
    return fake_text(json.dumps({"ranking": list(names)}))


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("not json at all", "not JSON"),
        ('{"ranking": ["sift", "orb_teblid"', "not valid JSON"),
        ('{"order": []}', '"ranking" key'),
        ('{"ranking": ["sift", "orb_teblid", "akaze", "loftr"]}', "unknown names ['loftr']"),
        ('{"ranking": ["sift", "sift", "orb_teblid", "akaze"]}', "repeated names ['sift']"),
        ('{"ranking": ["sift"]}', "missing names ['orb_teblid', 'akaze']"),
    ],
)
def test_parse_ranking_says_what_is_wrong(text: str, problem: str) -> None:
    with pytest.raises(RankingError, match=problem.replace("[", r"\[").replace("]", r"\]")):
        parse_ranking(text, CANDIDATES)


def test_parse_ranking_accepts_fences_and_prose() -> None:
    text = 'Here:\n```json\n{"ranking": ["akaze", "sift", "orb_teblid"]}\n```'
    assert parse_ranking(text, CANDIDATES) == ["akaze", "sift", "orb_teblid"]


def test_a_valid_ranking_is_the_route(make_client: ClientFactory, sample_pair: ImagePair) -> None:
    client, transport = make_client([_ranking("akaze", "sift", "orb_teblid")])
    route = VLMRanker(client).plan(_context(sample_pair))
    assert route.route == ["akaze", "sift", "orb_teblid"] and route.reason == "VLM ranking"
    assert route.details["outcome"] == "vlm" and route.details["usage"]["calls"] == 1
    request = transport.requests[0]
    assert [b["type"] for b in request["messages"][0]["content"]] == ["image", "image", "text"]
    assert '"orb_match_count_v0":123' in request["messages"][0]["content"][2]["text"]
    assert len(route.details["images"]) == 2 and "data" not in json.dumps(route.details["images"])


def test_malformed_json_gets_one_repair_turn(
    make_client: ClientFactory, sample_pair: ImagePair
) -> None:
    client, transport = make_client(
        [fake_text("{ranking: sift"), _ranking("sift", "akaze", "orb_teblid")]
    )
    route = VLMRanker(client).plan(_context(sample_pair))
    assert route.route == ["sift", "akaze", "orb_teblid"]
    assert route.details["outcome"] == "vlm_after_repair" and "repair" in route.reason
    repair = transport.requests[1]["messages"]
    assert [m["role"] for m in repair] == ["user", "assistant", "user"]
    assert "not valid JSON" in repair[2]["content"][0]["text"]
    assert route.details["calls"][0]["error"].startswith("the answer is not valid JSON")


def test_a_partial_ranking_twice_falls_back_to_the_fixed_order(
    make_client: ClientFactory, sample_pair: ImagePair
) -> None:
    client, _ = make_client([_ranking("sift"), _ranking("sift", "akaze")])
    route = VLMRanker(client).plan(_context(sample_pair))
    assert route.route == CANDIDATES  # the fixed (candidate) order
    assert route.details["outcome"] == "fallback"
    assert "missing names ['orb_teblid']" in route.reason and route.reason.endswith("fixed order")
    assert route.details["calls"][0]["error"].endswith("missing names ['orb_teblid', 'akaze']")


def test_a_refusal_is_repaired_then_accepted(
    make_client: ClientFactory, sample_pair: ImagePair
) -> None:
    client, _ = make_client([fake_refusal(), _ranking("orb_teblid", "sift", "akaze")])
    route = VLMRanker(client).plan(_context(sample_pair))
    assert route.route[0] == "orb_teblid"
    assert "refused" in route.details["calls"][0]["error"]


def test_a_429_then_success_is_one_ranked_call(
    make_client: ClientFactory, sample_pair: ImagePair, sleeps: Sleeps
) -> None:
    client, _ = make_client([rate_limited(1.5), _ranking("akaze", "orb_teblid", "sift")])
    route = VLMRanker(client).plan(_context(sample_pair))
    assert route.route == ["akaze", "orb_teblid", "sift"] and sleeps == [1.5]
    assert route.details["calls"][0]["attempts"][0]["status"] == 429


def test_time_outs_fall_back_to_the_fixed_order(
    make_client: ClientFactory, sample_pair: ImagePair
) -> None:
    client, transport = make_client([timed_out(), timed_out(), timed_out()])
    route = VLMRanker(client).plan(_context(sample_pair))
    assert route.route == CANDIDATES and transport.calls == 3
    assert route.reason.startswith("VLM call failed") and route.details["outcome"] == "fallback"


def test_the_registry_builds_the_vlm_planner(make_client: ClientFactory) -> None:
    assert "vlm" in planner_names()
    client, _ = make_client([])
    planner = create_planner("vlm", client=client, order=["orb_teblid", "sift"])
    assert isinstance(planner, VLMRanker) and planner.config()["fallback"]["order"] == [
        "orb_teblid",
        "sift",
    ]


def test_the_registry_without_a_key_is_a_value_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ANTHROPIC_API_KEY", raising=False)
    with pytest.raises(ValueError, match="ANTHROPIC_API_KEY"):
        create_planner("vlm")


@pytest.mark.parametrize("verifier", [None, "geometric"])
def test_pose_agent_with_the_vlm_route_end_to_end(
    make_client: ClientFactory, sample_pair: ImagePair, tmp_path: Path, verifier: str | None
) -> None:
    client, _ = make_client([fake_text("no idea"), _ranking("orb_teblid", "sift")])
    agent = PoseAgent.from_pretrained(
        planner="vlm",
        verifier=verifier,
        estimators=FAST_ESTIMATORS,
        planner_options={"client": client},
    )
    trace = tmp_path / "trace.jsonl"
    result = agent.run(sample_pair, trace_path=trace)
    assert result.status == "ok" and result.route == ["orb_teblid", "sift"]
    assert result.executed[0].estimator == "orb_teblid"
    events = [json.loads(line) for line in trace.read_text().splitlines()]
    rank = next(e for e in events if e["kind"] == "decision" and e["name"] == "rank")
    assert rank["payload"]["planner"] == "vlm"
    assert rank["payload"]["details"]["outcome"] == "vlm_after_repair"
    assert rank["payload"]["details"]["usage"]["calls"] == 2
    assert "base64" not in trace.read_text() or '"data"' not in trace.read_text()
