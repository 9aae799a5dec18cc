"""The viewer (in a real headless Chromium when present) and the terminal timeline."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from agentkit.trace import read_trace
from poseagent.cli import main

EXAMPLES = Path(__file__).resolve().parents[2] / "traces" / "examples"
CHROMIUM = shutil.which("chromium") or (
    "/usr/bin/chromium" if Path("/usr/bin/chromium").exists() else None
)
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def test_show_prints_route_candidates_decisions_and_answer(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["trace", "show", str(EXAMPLES / "fallback.jsonl")]) == 0
    out = capsys.readouterr().out
    assert "route 1. sift" in out
    assert "policy decision 'continue'" in out and "policy decision 'fallback'" in out
    assert "predicted (e_R" in out and "true (e_R" in out  # truth found beside the images
    final = read_trace(EXAMPLES / "fallback.jsonl").events[-1].final
    assert final is not None
    assert f"answer  ok: {final['estimator']} (fallback)" in out


def test_page_escapes_recorded_text(trace_dir: Path, tmp_path: Path) -> None:
    lines = (trace_dir / "pair0.jsonl").read_text().splitlines()
    start = json.loads(lines[0])
    start["config"]["pair_id"] = "<script>alert(1)</script>"
    lines[0] = json.dumps(start)
    trace = tmp_path / "evil.jsonl"
    trace.write_text("\n".join(lines) + "\n")
    out = tmp_path / "evil.html"
    assert main(["trace", "view", str(trace), "-o", str(out)]) == 0
    html = out.read_text()
    assert "<script>alert(1)</script>" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "http://" not in html and "https://" not in html


@pytest.mark.chromium
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_viewer_in_headless_chromium(tmp_path: Path) -> None:
    page = tmp_path / "report.html"
    assert main(["trace", "view", str(EXAMPLES), "-o", str(page)]) == 0
    assert CHROMIUM is not None
    profile = tmp_path / "chromium-profile"
    flags = [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}"]
    dom = subprocess.run(
        [*flags, "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=90
    ).stdout
    # The rendered DOM: index rows, the route, the decisions and both images of every pair.
    assert dom.count('class="pair-row"') == 3
    assert '<ol class="route"><li data-estimator="sift">' in dom
    for decision in ("accept", "continue", "fallback"):
        assert f'class="decision {decision}"' in dom
    assert dom.count('<img class="view" alt="image0" src="data:image/jpeg;base64,') == 3
    # failed.jsonl records a missing image 1: the page says so instead of a broken image.
    assert dom.count('<img class="view" alt="image1" src="data:image/jpeg;base64,') == 2
    assert "image1: image not found" in dom
    assert 'id="only-failures"' in dom and 'id="only-fallbacks"' in dom
    shot = tmp_path / "report.png"
    subprocess.run(
        [*flags, "--window-size=1200,1600", f"--screenshot={shot}", page.as_uri()],
        capture_output=True,
        timeout=90,
    )
    assert shot.is_file() and shot.stat().st_size > 10_000
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
