"""Answer PoseAgent tool calls from the cached tables instead of running estimators.

:class:`TableExecutor` is an agentkit :class:`~agentkit.executor.ToolExecutor`:
``estimate_<name>`` is answered from the candidate table row ``(pair_id, name)``,
``profile_pair`` from the profile table row of the pair, ``verify_*`` from a table of verifier
predictions or, failing that, by running a real verifier tool on the candidate. Counterfactual
replay puts it behind the recorded trace (recorded outputs first, tables for the rest), and policy
sweeps run on it alone, so no estimator is ever re-run.

The tools' inputs hold image paths, not a pair id, so an executor answers for one pair at a time:
:meth:`TableExecutor.for_pair` returns a view bound to a pair that shares the indexed tables.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeAlias

import pyarrow as pa
import pyarrow.parquet as pq

from agentkit.errors import ToolInputError
from agentkit.executor import ToolOutcome
from agentkit.messages import ToolUseBlock
from agentkit.tool import Tool, ToolContext
from poseagent.tables.candidates import STAGES, row_pose
from poseagent.tables.journal import Row
from poseagent.tables.profiles import TIMED_STEPS, timing_column
from poseagent.traces.run import ESTIMATE_PREFIX, PROFILE_TOOL, VERIFY_PREFIX
from tools.core.candidate import PoseCandidate
from tools.core.metrics import FAILURE_ERROR_DEG
from tools.profilers.schema import feature_names
from tools.verifiers.base import VerifierTool

TableSource: TypeAlias = str | Path | pa.Table | Sequence[Row]
Predictions = Mapping[tuple[str, str], tuple[float, float]]
DEFAULT_VERIFY_TOOL = "verify_geometric"


def load_rows(source: TableSource) -> list[Row]:
    """Rows of a Parquet file, a JSONL file, an Arrow table, or rows already in memory."""
    if isinstance(source, pa.Table):
        return source.to_pylist()
    if isinstance(source, str | Path):
        path = Path(source)
        if path.suffix == ".jsonl":
            # A build journal: a killed build may leave one partial last line, which is dropped.
            lines = [line for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
            rows = []
            for number, line in enumerate(lines, start=1):
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError:
                    if number != len(lines):
                        raise
            return rows
        return pq.read_table(path).to_pylist()
    return [dict(row) for row in source]


def load_predictions(
    source: str | Path | Iterable[Row], verifier: str = "geometric"
) -> Predictions:
    """``(pair_id, estimator) → (e_R_hat, e_t_hat)`` from rows or a file.

    Rows need ``pair_id`` (or ``pair``, as in ``poseagent verify evaluate``'s
    ``predictions.csv``), ``estimator`` and ``e_R_hat``/``e_t_hat`` (or
    ``<verifier>_e_R_hat``/``<verifier>_e_t_hat``). Rows without a prediction are left out.
    """
    if isinstance(source, str | Path):
        path = Path(source)
        if path.suffix == ".csv":
            with path.open(newline="", encoding="utf-8") as handle:
                rows: list[Row] = list(csv.DictReader(handle))
        else:
            rows = load_rows(path)
    else:
        rows = list(source)
    predictions: dict[tuple[str, str], tuple[float, float]] = {}
    for row in rows:
        pair = row.get("pair_id") or row.get("pair")
        e_R = row.get("e_R_hat", row.get(f"{verifier}_e_R_hat"))
        e_t = row.get("e_t_hat", row.get(f"{verifier}_e_t_hat"))
        if pair is None or e_R in (None, "") or e_t in (None, ""):
            continue
        predictions[(str(pair), str(row["estimator"]))] = (float(e_R), float(e_t))
    return predictions


def _finite(value: Any) -> float | None:
    if value is None:
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def candidate_from_row(row: Row) -> PoseCandidate:
    """The :class:`PoseCandidate` a candidate-table row was flattened from."""
    pose = row_pose(row)
    status = str(row.get("status") or "failed")
    runtime = {
        stage: float(row[f"runtime_{stage}_s"])
        for stage in STAGES
        if row.get(f"runtime_{stage}_s") is not None
    }
    return PoseCandidate(
        estimator=str(row["estimator"]),
        status=status if pose is not None or status != "ok" else "failed",
        cam1_from_cam0=pose if status == "ok" else None,
        num_keypoints0=int(row.get("num_keypoints0") or 0),
        num_keypoints1=int(row.get("num_keypoints1") or 0),
        num_matches=int(row.get("num_matches") or 0),
        num_inliers=int(row.get("num_inliers") or 0),
        inlier_ratio=float(row.get("inlier_ratio") or 0.0),
        mean_match_score=_finite(row.get("mean_match_score")),
        runtime_s=runtime,
        total_s=float(row.get("total_s") or 0.0),
        message=str(row.get("message") or ""),
    )


def profile_output_from_row(row: Row) -> dict[str, Any]:
    """The ``profile_pair`` tool output (a PairProfile as JSON) a profile-table row holds."""
    names = [name for name in feature_names("all") if name in row]
    timings = {
        step: float(row[timing_column(step)])
        for step in TIMED_STEPS
        if row.get(timing_column(step)) is not None
    }
    status = json.loads(row.get("tool_status") or "{}")
    return {
        "features": {name: _finite(row.get(name)) for name in names},
        "tools_run": list(status),
        "timings_s": timings,
        "status": status,
        "reasons": json.loads(row.get("reasons") or "{}"),
        "groups": ["all"],
        "schema_version": int(row.get("schema_version") or 0),
    }


def _miss(message: str, **details: Any) -> ToolOutcome:
    return ToolOutcome(None, {"kind": "table_miss", "message": message, "details": details}, 0.0)


class TableExecutor:
    """A :class:`~agentkit.executor.ToolExecutor` over cached tables (see the module docstring).

    ``candidate_table`` / ``profile_table``: Parquet paths, Arrow tables or rows.
    ``verifier_predictions``: ``(pair_id, estimator) → (e_R_hat, e_t_hat)``. ``verifier``: a real
    ``verify_*`` tool run for candidates without a stored prediction. ``verify_tool``: the name
    the verifier answers to (the recorded run's verifier, so its planner finds it).
    ``pair_id``: the pair answered for (see :meth:`for_pair`).
    """

    def __init__(
        self,
        candidate_table: TableSource,
        profile_table: TableSource | None = None,
        verifier_predictions: Predictions | None = None,
        *,
        verifier: Tool[Any, Any] | None = None,
        verify_tool: str | None = None,
        pair_id: str | None = None,
    ) -> None:
        self.candidates: dict[tuple[str, str], Row] = {}
        self.estimators_by_pair: dict[str, list[str]] = {}
        for row in load_rows(candidate_table):
            key = (str(row["pair_id"]), str(row["estimator"]))
            self.candidates[key] = row
            self.estimators_by_pair.setdefault(key[0], []).append(key[1])
        self.profiles: dict[str, Row] = {}
        if profile_table is not None:
            self.profiles = {str(row["pair_id"]): row for row in load_rows(profile_table)}
        self.predictions: Predictions = dict(verifier_predictions or {})
        self.verifier = verifier
        self.verify_tool = verify_tool or (verifier.name if verifier else DEFAULT_VERIFY_TOOL)
        self.pair_id = pair_id

    # ---- binding and lookups ------------------------------------------------------------------

    def for_pair(self, pair_id: str) -> TableExecutor:
        """A view answering for ``pair_id``; the indexes are shared, not copied."""
        view = object.__new__(TableExecutor)
        view.__dict__.update(self.__dict__)
        view.pair_id = pair_id
        return view

    @property
    def pair_ids(self) -> list[str]:
        return list(self.estimators_by_pair)

    @property
    def has_verifier(self) -> bool:
        return bool(self.predictions) or self.verifier is not None

    def candidate(self, pair_id: str, estimator: str) -> PoseCandidate | None:
        row = self.candidates.get((pair_id, estimator))
        return None if row is None else candidate_from_row(row)

    def features(self, pair_id: str) -> dict[str, float | None]:
        row = self.profiles.get(pair_id)
        return {} if row is None else profile_output_from_row(row)["features"]

    @property
    def tool_names(self) -> list[str]:
        names = sorted({ESTIMATE_PREFIX + e for es in self.estimators_by_pair.values() for e in es})
        if self.profiles:
            names.append(PROFILE_TOOL)
        if self.has_verifier:
            names.append(self.verify_tool)
        return names

    # ---- ToolExecutor --------------------------------------------------------------------------

    def execute(self, call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome:
        pair_id = self.pair_id
        if pair_id is None:
            return _miss("TableExecutor is not bound to a pair: use for_pair(pair_id)")
        if call.name.startswith(ESTIMATE_PREFIX):
            return self._estimate(pair_id, call.name.removeprefix(ESTIMATE_PREFIX))
        if call.name == PROFILE_TOOL:
            row = self.profiles.get(pair_id)
            if row is None:
                return _miss(f"pair {pair_id!r} is not in the profile table", pair_id=pair_id)
            duration = float(row.get(timing_column("total")) or 0.0)
            return ToolOutcome(profile_output_from_row(row), None, duration)
        if call.name.startswith(VERIFY_PREFIX):
            return self._verify(pair_id, call, ctx)
        return _miss(f"the tables cannot answer tool '{call.name}'", tool=call.name)

    def observe(self, call: ToolUseBlock, outcome: ToolOutcome, ctx: ToolContext) -> None:
        """A call a replay answered from its recording (``agentkit.executor.ObservingExecutor``).

        A recorded verification makes its candidate known to the live verifier: the geometric
        one compares each candidate with those verified before it on the pair, and without this
        a counterfactual past the recording would judge its first new candidate as if nothing
        had run before.
        """
        if call.name.startswith(VERIFY_PREFIX):
            self._note_verified(call, ctx)

    def _note_verified(self, call: ToolUseBlock, ctx: ToolContext) -> None:
        if not isinstance(self.verifier, VerifierTool):
            return
        try:
            args = self.verifier.parse_input(call.input)
        except ToolInputError:
            return  # a malformed recorded call verified nothing
        self.verifier.note_verified(args, ctx)

    def _estimate(self, pair_id: str, estimator: str) -> ToolOutcome:
        row = self.candidates.get((pair_id, estimator))
        if row is None:
            return _miss(
                f"({pair_id!r}, {estimator!r}) is not in the candidate table",
                pair_id=pair_id,
                estimator=estimator,
            )
        candidate = candidate_from_row(row)
        output = {"candidate": candidate.model_dump(mode="json"), "correspondences": None}
        return ToolOutcome(output, None, candidate.total_s)

    def _verify(self, pair_id: str, call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome:
        candidate = dict(call.input.get("candidate") or {})
        estimator = str(candidate.get("estimator", ""))
        if candidate.get("status") != "ok" or candidate.get("cam1_from_cam0") is None:
            # The verifier contract (tools.verifiers.base): no pose scores the failure error.
            output = {
                "e_R_hat": FAILURE_ERROR_DEG,
                "e_t_hat": FAILURE_ERROR_DEG,
                "time_s": 0.0,
                "pair_time_s": 0.0,
                "verifier": "table",
                "status": "no_pose",
                "message": f"candidate status '{candidate.get('status')}': no pose to verify",
            }
            return ToolOutcome(output, None, 0.0)
        predicted = self.predictions.get((pair_id, estimator))
        if predicted is not None:
            self._note_verified(call, ctx)  # a later live verification sees it as a peer
            output = {
                "e_R_hat": predicted[0],
                "e_t_hat": predicted[1],
                "time_s": 0.0,
                "pair_time_s": 0.0,
                "verifier": "table",
                "status": "ok",
                "message": "",
            }
            return ToolOutcome(output, None, 0.0)
        if self.verifier is not None:
            return _run_tool(self.verifier, call, ctx)
        return _miss(
            f"no stored prediction for ({pair_id!r}, {estimator!r}) and no verifier to run",
            pair_id=pair_id,
            estimator=estimator,
        )


def _run_tool(tool: Tool[Any, Any], call: ToolUseBlock, ctx: ToolContext) -> ToolOutcome:
    # Through LiveExecutor so input validation, errors and timing match a live run exactly.
    from agentkit.executor import LiveExecutor
    from agentkit.tool import ToolRegistry

    executor = LiveExecutor(ToolRegistry([tool]))
    renamed = call if call.name == tool.name else call.model_copy(update={"name": tool.name})
    return executor.execute(renamed, ctx)
