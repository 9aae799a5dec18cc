"""``poseagent trace view``: one self-contained HTML page for a trace or a folder of traces.

Per pair: both images (embedded as base64 JPEG thumbnails, so the page works offline and when
moved), the profile highlights, the ranked route with its scores, each executed candidate with
predicted and (when known) true errors and the policy's accept / continue / fallback decision,
and the latency breakdown. For several traces the page starts with an index, one row per pair,
with a client-side filter for failures and fallbacks. No network, no external JS or CSS, and
every piece of recorded text goes through :func:`html.escape` (traces hold file paths and
messages from tools, which must never become markup).
"""

from __future__ import annotations

import base64
import io
from collections.abc import Sequence
from html import escape
from pathlib import Path
from typing import Any

from poseagent.traces.run import RunSummary

THUMBNAIL_LONG_SIDE = 360

# The profile features a person looks at first (overlap, matches, motion, difficulty); whichever
# the profile holds are shown, in this order.
HIGHLIGHTS = (
    "xfeat_overlap_min",
    "xfeat_matches",
    "orb_matches",
    "xfeat_e_inlier_ratio",
    "xfeat_rotation_deg",
    "xfeat_parallax_deg",
    "flow_magnitude_median",
    "appearance_color_dist",
    "model_indoor_prob_mean",
    "difficulty",
    "degeneracy_score",
)

_CSS = """
body{font:14px/1.4 system-ui,sans-serif;margin:1.5em;color:#222;max-width:1200px}
h1{font-size:1.4em}h2{font-size:1.15em;margin-top:1.8em;border-top:1px solid #ccc;padding-top:.8em}
table{border-collapse:collapse;margin:.5em 0}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#f3f3f3}.num{text-align:right;font-variant-numeric:tabular-nums}
.views{display:flex;gap:10px;flex-wrap:wrap}.views figure{margin:0}
.views img{max-width:360px;border:1px solid #999}
.accept{color:#176b27;font-weight:600}.fallback{color:#9a5b00;font-weight:600}
.continue{color:#555}.failed,.error{color:#b00020;font-weight:600}.muted{color:#777}
.bar{display:inline-block;height:10px;background:#4a78c2;vertical-align:middle}
code{font-size:12px}
"""

_FILTER_JS = """
function applyFilter(){
  var f=document.getElementById('only-failures').checked;
  var b=document.getElementById('only-fallbacks').checked;
  var rows=document.querySelectorAll('tr.pair-row');var shown=0;
  rows.forEach(function(r){
    var keep=(!f||r.dataset.failure==='1')&&(!b||r.dataset.fallback==='1');
    r.style.display=keep?'':'none';
    var s=document.getElementById(r.dataset.section);if(s){s.style.display=keep?'':'none';}
    if(keep){shown++;}
  });
  document.getElementById('shown').textContent=shown;
}
"""


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return escape(str(value))


def _deg(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}°"


def resolve_image(
    path: str, trace_path: Path | None, data_dirs: Sequence[Path] = ()
) -> Path | None:
    """Find a recorded image: as recorded, then relative to the data folders, the trace's
    folder and the working directory (example traces record repository-relative paths)."""
    recorded = Path(path)
    candidates = [recorded]
    if not recorded.is_absolute():
        bases = [*data_dirs, *([trace_path.parent] if trace_path else []), Path.cwd()]
        if trace_path is not None:
            bases += list(trace_path.resolve().parents)
        candidates += [base / recorded for base in bases]
    for data_dir in data_dirs:
        candidates.append(data_dir / "images" / recorded.name)
    return next((c for c in candidates if c.is_file()), None)


def thumbnail_data_uri(path: Path, long_side: int = THUMBNAIL_LONG_SIDE) -> str | None:
    """A ``data:image/jpeg;base64,...`` thumbnail, or None when the file cannot be decoded."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as opened:
            image = opened.convert("RGB")
        image.thumbnail((long_side, long_side))
        buffer = io.BytesIO()
        image.save(buffer, format="JPEG", quality=82)
    except (OSError, UnidentifiedImageError, ValueError):
        return None
    return "data:image/jpeg;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def _images(summary: RunSummary, data_dirs: Sequence[Path]) -> str:
    figures = []
    for key in ("image0", "image1"):
        recorded = str((summary.pair_input or {}).get(key, ""))
        found = resolve_image(recorded, summary.path, data_dirs) if recorded else None
        uri = thumbnail_data_uri(found) if found else None
        if uri:
            body = f'<img class="view" alt="{key}" src="{uri}">'
        else:
            body = f'<div class="muted view-missing">{key}: image not found</div>'
        figures.append(
            f'<figure data-image="{key}">{body}<figcaption><code>{escape(recorded)}</code>'
            "</figcaption></figure>"
        )
    return f'<div class="views">{"".join(figures)}</div>'


def _profile(summary: RunSummary) -> str:
    if summary.profile is None:
        reason = summary.profile_error or "no profiling tool in this run"
        return f'<p class="muted">Profile: {escape(reason)}</p>'
    features = summary.profile.get("features") or {}
    shown = [(name, features[name]) for name in HIGHLIGHTS if name in features]
    if not shown:
        shown = [(k, v) for k, v in features.items() if v is not None][:8]
    cells = "".join(
        f"<tr><th>{escape(k)}</th><td class='num'>{_fmt(v)}</td></tr>" for k, v in shown
    )
    missing = sum(v is None for v in features.values())
    note = f"{len(features)} features, {missing} not computable"
    return (
        f'<h3>Profile highlights</h3><table class="profile">{cells}</table>'
        f'<p class="muted">{escape(note)}; profiling took {_fmt(summary.profile_duration_s)} s</p>'
    )


def _route(summary: RunSummary) -> str:
    if summary.rank is None:
        return '<p class="muted">No route was planned.</p>'
    scores = summary.scores
    executed = {c.estimator for c in summary.candidates}
    items = "".join(
        f'<li data-estimator="{escape(name)}">{escape(name)} '
        f'<span class="muted">score {_fmt(scores.get(name))}'
        f"{'' if name in executed else ', not run'}</span></li>"
        for name in summary.route
    )
    planner = escape(str(summary.rank.payload.get("planner", "")))
    return (
        f'<h3>Route <span class="muted">({planner})</span></h3><ol class="route">{items}</ol>'
        f'<p class="muted">{escape(summary.rank.reason)}</p>'
    )


def _candidates(summary: RunSummary) -> str:
    decisions = dict(enumerate(summary.policy))
    rows = []
    chosen = summary.policy[-1].payload.get("chosen") if summary.policy else None
    for i, c in enumerate(summary.candidates):
        decision = decisions.get(i)
        kind = decision.name if decision else "–"
        verdict = kind
        if decision and kind != "continue" and chosen is not None:
            verdict += " → answer" if chosen == i else f" → answer is #{chosen + 1}"
        reason = escape(decision.reason) if decision else ""
        rows.append(
            f'<tr class="candidate" data-estimator="{escape(c.estimator)}">'
            f"<td>{i + 1}</td><td>{escape(c.estimator)}</td>"
            f'<td class="{escape(c.status)}">{escape(c.status)}</td>'
            f"<td class='num'>{_fmt(c.signals.get('num_inliers'))}</td>"
            f"<td class='num'>{_deg(c.e_R_hat)}</td><td class='num'>{_deg(c.e_t_hat)}</td>"
            f"<td class='num'>{_deg(c.e_R)}</td><td class='num'>{_deg(c.e_t)}</td>"
            f"<td class='num'>{_fmt(c.duration_s)}</td>"
            f'<td class="decision {escape(kind)}">{escape(verdict)}</td><td>{reason}</td></tr>'
        )
    if not rows:
        return '<p class="muted">No estimator ran.</p>'
    head = (
        "<tr><th>#</th><th>estimator</th><th>status</th><th>inliers</th><th>pred. e_R</th>"
        "<th>pred. e_t</th><th>true e_R</th><th>true e_t</th><th>s</th><th>decision</th>"
        "<th>reason</th></tr>"
    )
    policy = summary.policy_config
    note = (
        f"tau_R={policy.get('tau_R')}, tau_t={policy.get('tau_t')}, K={policy.get('K')}; "
        f"verifier {summary.planner_config.get('verify_tool') or 'none'}"
    )
    return (
        f'<h3>Candidates</h3><table class="candidates">{head}{"".join(rows)}</table>'
        f'<p class="muted">{escape(note)}</p>'
    )


def _answer(summary: RunSummary) -> str:
    if not summary.complete:
        return '<p class="error">Incomplete trace: the run was cut off before run_end.</p>'
    final = summary.final
    if final is None:
        return (
            f'<p class="error">No answer: the run ended with status {escape(summary.status)}.</p>'
        )
    status = str(final.get("status"))
    true = ""
    if summary.final_e_R is not None:
        true = f"; true error e_R {_deg(summary.final_e_R)}, e_t {_deg(summary.final_e_t)}"
    return (
        f'<p class="answer"><b>Answer:</b> <span class="{escape(status)}">{escape(status)}</span>'
        f" — {escape(str(final.get('estimator')))} "
        f'(<span class="{escape(str(final.get("decision")))}">'
        f"{escape(str(final.get('decision')))}</span>): {escape(str(final.get('reason')))}"
        f"{escape(true)}</p>"
    )


def _latency(summary: RunSummary) -> str:
    latency = {k: v for k, v in summary.latency.items() if k != "total"}
    total = summary.latency.get("total") or sum(latency.values()) or 1.0
    rows = "".join(
        f"<tr><th>{escape(name)}</th><td class='num'>{seconds:.3f}</td>"
        f'<td><span class="bar" style="width:{max(1, int(300 * seconds / total))}px">'
        "</span></td></tr>"
        for name, seconds in sorted(latency.items(), key=lambda kv: -kv[1])
    )
    return (
        f'<h3>Latency <span class="muted">(total {total:.3f} s)</span></h3>'
        f'<table class="latency">{rows}</table>'
    )


def render_section(summary: RunSummary, anchor: str, data_dirs: Sequence[Path] = ()) -> str:
    """The HTML section of one run."""
    title = escape(summary.pair_id or summary.run_id or str(summary.path))
    return (
        f'<section class="pair" id="{anchor}"><h2>{title}</h2>'
        f'<p class="muted">trace <code>{escape(str(summary.path or ""))}</code>, '
        f"run {escape(summary.run_id)}</p>"
        f"{_images(summary, data_dirs)}{_answer(summary)}{_route(summary)}"
        f"{_candidates(summary)}{_profile(summary)}{_latency(summary)}</section>"
    )


def _index(summaries: Sequence[RunSummary]) -> str:
    rows = []
    for i, s in enumerate(summaries):
        final = s.final or {}
        rows.append(
            f'<tr class="pair-row" data-section="pair-{i}" '
            f'data-failure="{int(s.is_failure)}" data-fallback="{int(s.is_fallback)}">'
            f'<td><a href="#pair-{i}">{escape(s.pair_id or str(s.path))}</a></td>'
            f'<td class="{escape(s.answer_status)}">{escape(s.answer_status)}</td>'
            f'<td class="{escape(str(s.last_decision))}">{escape(str(s.last_decision or "–"))}</td>'
            f"<td>{escape(str(final.get('estimator', '–')))}</td>"
            f"<td>{len(s.candidates)}</td><td class='num'>{_deg(s.final_e_max)}</td>"
            f"<td class='num'>{_fmt(s.latency.get('total'))}</td></tr>"
        )
    failures = sum(s.is_failure for s in summaries)
    fallbacks = sum(s.is_fallback for s in summaries)
    return (
        '<div class="filters"><label><input type="checkbox" id="only-failures" '
        f'onchange="applyFilter()"> only failures ({failures})</label> '
        '<label><input type="checkbox" id="only-fallbacks" onchange="applyFilter()"> '
        f"only fallbacks ({fallbacks})</label> — showing <span id='shown'>{len(summaries)}</span>"
        f" of {len(summaries)}</div>"
        '<table class="index"><tr><th>pair</th><th>status</th><th>decision</th>'
        "<th>answer</th><th>estimators run</th><th>true error</th><th>total s</th></tr>"
        f"{''.join(rows)}</table>"
    )


def render_page(
    summaries: Sequence[RunSummary],
    *,
    title: str = "PoseAgent traces",
    data_dirs: Sequence[Path] = (),
) -> str:
    """The whole page: an index (for more than one trace) and one section per trace."""
    sections = "".join(render_section(s, f"pair-{i}", data_dirs) for i, s in enumerate(summaries))
    index = _index(summaries) if len(summaries) > 1 else ""
    script = f"<script>{_FILTER_JS}</script>" if len(summaries) > 1 else ""
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        # No network at all: the policy forbids anything not inline in this file.
        "<meta http-equiv='Content-Security-Policy' content=\"default-src 'none'; "
        "img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'\">"
        f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{escape(title)}</h1>{index}{sections}{script}</body></html>\n"
    )


def write_page(
    summaries: Sequence[RunSummary],
    out: str | Path,
    *,
    title: str = "PoseAgent traces",
    data_dirs: Sequence[Path] = (),
) -> Path:
    """Render and write the page; returns its path."""
    target = Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(render_page(summaries, title=title, data_dirs=data_dirs), encoding="utf-8")
    return target
