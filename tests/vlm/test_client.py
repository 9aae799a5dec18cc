"""The client: model configuration, retries and backoff, images, usage and cost; FAKE transport."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from agentkit.messages import Base64Source, Message
from agents.vlm import client as client_module
from agents.vlm.client import (
    DEFAULT_MODEL,
    MODEL_ENV,
    AnthropicTransport,
    MissingAPIKeyError,
    TransportError,
    VLMCallError,
    VLMClient,
    VLMConfig,
    estimate_cost,
    image_block,
    price_for,
    resolve_model,
)
from agents.vlm.fake import fake_text, rate_limited, server_error, timed_out
from tools.core.pair import ImagePair

if TYPE_CHECKING:  # fixture types only; conftest is not imported at run time
    from conftest import ClientFactory, Sleeps


def test_model_comes_from_flag_then_env_then_the_one_default(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv(MODEL_ENV, raising=False)
    assert resolve_model(None) == DEFAULT_MODEL
    monkeypatch.setenv(MODEL_ENV, "claude-from-env")
    assert resolve_model(None) == "claude-from-env"
    assert resolve_model("claude-from-flag") == "claude-from-flag"
    assert VLMConfig().model == "claude-from-env"


def test_the_default_model_name_is_written_once() -> None:
    root = Path(__file__).resolve().parents[2]
    sources = [
        *root.glob("agents/**/*.py"),
        *root.glob("policies/*.py"),
        *root.glob("poseagent/**/*.py"),
    ]
    holders = [p for p in sources if DEFAULT_MODEL in p.read_text(encoding="utf-8")]
    assert holders == [Path(client_module.__file__).resolve()]


def test_a_429_then_success_waits_for_retry_after(
    make_client: ClientFactory, sleeps: Sleeps
) -> None:
    client, transport = make_client([rate_limited(retry_after=2.5), fake_text("hello")])
    response = client.complete(system="s", messages=[Message.user("hi")])
    assert response.text == "hello" and transport.calls == 2
    assert sleeps == [2.5]
    assert [a.get("kind") for a in response.attempts] == ["rate_limit", None]
    assert response.model == "claude-test-FAKE"


def test_server_errors_back_off_exponentially_then_give_up(
    make_client: ClientFactory, sleeps: Sleeps
) -> None:
    client, transport = make_client([server_error(500), server_error(529), server_error(503)])
    with pytest.raises(VLMCallError, match="after 3 attempt"):
        client.complete(system="s", messages=[Message.user("hi")])
    assert sleeps == [1.0, 2.0] and transport.calls == 3


def test_time_outs_are_retried_and_the_per_call_timeout_is_passed(
    make_client: ClientFactory,
) -> None:
    client, transport = make_client([timed_out(), fake_text("ok")], timeout_s=7.0)
    assert client.complete(system="s", messages=[Message.user("hi")]).text == "ok"
    assert transport.timeouts == [7.0, 7.0]


def test_client_errors_are_not_retried(make_client: ClientFactory) -> None:
    bad = TransportError("client", "HTTP 400: FAKE bad request", status=400)
    client, transport = make_client([bad, fake_text("never")])
    with pytest.raises(VLMCallError, match="HTTP 400"):
        client.complete(system="s", messages=[Message.user("hi")])
    assert transport.calls == 1


def test_usage_and_cost_are_recorded_and_summed(make_client: ClientFactory) -> None:
    client, _ = make_client([fake_text("a", tokens=(1000, 100)), fake_text("b", tokens=(2000, 0))])
    first = client.complete(system="s", messages=[Message.user("hi")])
    client.complete(system="s", messages=[Message.user("hi")])
    price_in, price_out = price_for("claude-test")
    assert first.usage.cost_usd == pytest.approx((1000 * price_in + 100 * price_out) / 1e6)
    assert client.usage.calls == 2 and client.usage.input_tokens == 3000
    assert first.record()["usage"]["output_tokens"] == 100
    assert estimate_cost("claude-sonnet-4-5", 1e6, 0) == 3.0


def test_images_are_downscaled_base64_jpeg(sample_pair: ImagePair) -> None:
    block, sent = image_block(sample_pair.image0, long_side=200)
    assert isinstance(block.source, Base64Source) and block.source.media_type == "image/jpeg"
    assert max(sent.width, sent.height) == 200 and (sent.original_width, sent.original_height) == (
        640,
        480,
    )
    _, native = image_block(sample_pair.image0, long_side=4000)
    assert (native.width, native.height) == (640, 480)  # never upscaled


def test_the_request_holds_images_as_base64_blocks(
    make_client: ClientFactory, sample_pair: ImagePair
) -> None:
    client, transport = make_client([fake_text("ok")])
    block, _ = client.image(sample_pair.image0)
    client.complete(system="sys", messages=[Message.user(block, "what is this?")])
    request = transport.requests[0]
    assert request["system"] == "sys" and request["model"] == "claude-test"
    content = request["messages"][0]["content"]
    assert content[0]["type"] == "image" and content[0]["source"]["type"] == "base64"


def test_missing_api_key_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ANTHROPIC_API_KEY", raising=False)
    with pytest.raises(MissingAPIKeyError, match="ANTHROPIC_API_KEY is not set"):
        VLMClient.from_env()


def test_the_api_key_never_reaches_config_or_records(monkeypatch: pytest.MonkeyPatch) -> None:
    secret = "sk-ant-FAKE-never-log-me"
    monkeypatch.setenv("ANTHROPIC_API_KEY", secret)
    client = VLMClient.from_env("claude-test")  # builds the SDK client; sends nothing
    assert isinstance(client.transport, AnthropicTransport)
    assert secret not in repr(client.config.record()) and secret not in repr(vars(client.transport))
