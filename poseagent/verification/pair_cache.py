"""Per-pair verifier inputs cached on disk, so training and evaluation are repeatable and cheap.

The candidate tables do not store correspondences, so the profile's ORB and XFeat matches are
recomputed once per pair with the profiling tools (exactly as a run computes them) and saved;
so are the PVN backbone's tokens. Layout under the cache root (gitignored, ``runs/cache/...``)::

    <root>/<dataset>/<pair>.evidence.npz        PairEvidence (profile matches, rotations, features)
    <root>/<dataset>/<pair>.tokens-<backbone>.npz   PairTokens

Building is idempotent: pairs whose files exist are skipped, files are written atomically.
"""

from __future__ import annotations

import hashlib
import re
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from agentkit.tool import ToolContext
from tools.core.dataset import Dataset
from tools.core.images import ImageLoadError
from tools.core.pair import ImagePair
from tools.profilers import cache
from tools.profilers.base import ProfilerTool
from tools.profilers.images import load_pair
from tools.verifiers.evidence import PairEvidence, evidence_from_cache
from tools.verifiers.pvn.backbone import Backbone, PairTokens

DEFAULT_CACHE_ROOT = Path("runs/cache/verifier")


def safe_name(pair_id: str) -> str:
    """A file name for a pair id (non-file characters replaced, a hash keeps it unique)."""
    digest = hashlib.sha1(pair_id.encode()).hexdigest()[:8]
    return f"{re.sub(r'[^A-Za-z0-9._-]+', '_', pair_id)[:100]}-{digest}"


@dataclass(frozen=True)
class PairCache:
    """Paths of the cached inputs of each pair under ``root``."""

    root: Path = DEFAULT_CACHE_ROOT

    def evidence_path(self, dataset: str, pair_id: str) -> Path:
        return self.root / dataset / f"{safe_name(pair_id)}.evidence.npz"

    def tokens_path(self, dataset: str, pair_id: str, backbone: str) -> Path:
        return self.root / dataset / f"{safe_name(pair_id)}.tokens-{backbone}.npz"

    def load_evidence(self, dataset: str, pair_id: str) -> PairEvidence | None:
        path = self.evidence_path(dataset, pair_id)
        return PairEvidence.load(path) if path.is_file() else None

    def load_tokens(self, dataset: str, pair_id: str, backbone: str) -> PairTokens | None:
        path = self.tokens_path(dataset, pair_id, backbone)
        return PairTokens.load(path) if path.is_file() else None


@dataclass
class CacheReport:
    """What a :func:`build_pair_cache` call did."""

    computed: int = 0
    skipped: int = 0
    failed: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0


def compute_pair_inputs(
    pair: ImagePair, profilers: Sequence[ProfilerTool], backbone: Backbone | None
) -> tuple[PairEvidence, PairTokens | None]:
    """Decode the pair once at the profile resolution, run the profilers and the backbone.

    This is the run-time code path (the profilers write into a fresh run context; the
    backbone reads the same profile views the PVN tool reads), so cached inputs equal live ones.
    """
    ctx = ToolContext()
    images = load_pair(pair.image0, pair.image1, pair.K0_matrix, pair.K1_matrix)
    ctx.cache[cache.IMAGES] = images
    for tool in profilers:
        tool.profile(images, ctx)
    evidence = evidence_from_cache(ctx.cache)
    tokens = None
    if backbone is not None:
        view0, view1 = images.views
        tokens = backbone.pair_tokens(view0.rgb, view0.K, view1.rgb, view1.K)
    return evidence, tokens


def build_pair_cache(
    datasets: Iterable[Dataset],
    pair_cache: PairCache,
    profilers: Sequence[ProfilerTool],
    backbone: Backbone | None,
    *,
    progress: bool = True,
) -> CacheReport:
    """Compute and save every missing pair's evidence (and tokens, when ``backbone`` is given).

    An unreadable pair is recorded in the report and skipped; it does not stop the build.
    """
    report = CacheReport()
    start = time.perf_counter()
    work = [(dataset.name, pair) for dataset in datasets for pair in dataset.pairs]
    for tool in profilers:
        tool.setup()
    if backbone is not None:
        backbone.setup()
    for name, pair in tqdm(work, desc="verifier cache", disable=not progress, unit="pair"):
        evidence_path = pair_cache.evidence_path(name, pair.pair_id)
        tokens_path = (
            pair_cache.tokens_path(name, pair.pair_id, backbone.name) if backbone else None
        )
        if evidence_path.is_file() and (tokens_path is None or tokens_path.is_file()):
            report.skipped += 1
            continue
        try:
            evidence, tokens = compute_pair_inputs(pair, profilers, backbone)
        except (ImageLoadError, ValueError) as e:
            report.failed[f"{name}/{pair.pair_id}"] = str(e)
            continue
        evidence.save(evidence_path)
        if tokens is not None and tokens_path is not None:
            tokens.save(tokens_path)
        report.computed += 1
    report.seconds = time.perf_counter() - start
    return report
