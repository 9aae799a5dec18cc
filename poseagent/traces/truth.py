"""True errors for traced runs: look the pair up in a data set and score every recorded pose.

Traces never hold ground truth (the agent must not see it), so true errors are an evaluation
add-on: :class:`GroundTruth` reads ``pairs.jsonl`` of a data-set folder (``--data DIR``) or, when
none is given, the folder the trace's images live in (``<set>/images/x.png`` → ``<set>``).
A pair it cannot find simply has no true errors; nothing fails.
"""

from __future__ import annotations

from pathlib import Path

from poseagent.traces.run import RunSummary
from tools.core.dataset import DatasetFormatError, load_dataset
from tools.core.metrics import FAILURE_ERROR_DEG, pose_errors
from tools.core.pose import RelativePose


class GroundTruth:
    """``pair_id → cam1_from_cam0`` from data-set folders, loaded lazily and cached."""

    def __init__(self, data_dirs: list[Path] | None = None, *, discover: bool = True) -> None:
        self._poses: dict[str, RelativePose] = {}
        self._loaded: set[Path] = set()
        self.discover = discover
        for folder in data_dirs or []:
            self._load(folder)

    def _load(self, folder: Path) -> None:
        folder = folder.resolve()
        if folder in self._loaded:
            return
        self._loaded.add(folder)
        try:
            # check_files=False: scoring needs the poses, not the images.
            dataset = load_dataset(folder, check_files=False)
        except (DatasetFormatError, FileNotFoundError, OSError):
            return
        for pair in dataset.pairs:
            if pair.cam1_from_cam0 is not None:
                self._poses.setdefault(pair.pair_id, pair.cam1_from_cam0)

    def pose(self, summary: RunSummary) -> RelativePose | None:
        """The pair's true pose, discovering its data set from the image path if needed."""
        if summary.pair_id not in self._poses and self.discover and summary.pair_input:
            image = Path(str(summary.pair_input.get("image0", "")))
            # A relative path (the committed examples record repository-relative ones) is
            # tried from the working directory and from every folder above the trace.
            bases = [Path()]
            if not image.is_absolute() and summary.path is not None:
                bases += list(summary.path.resolve().parents)
            found = next(
                (
                    base / parent
                    for base in bases
                    for parent in list(image.parents)[:3]
                    if (base / parent / "pairs.jsonl").is_file()
                ),
                None,
            )
            if found is not None:
                self._load(found)
        return self._poses.get(summary.pair_id)

    def annotate(self, summary: RunSummary) -> bool:
        """Fill the true errors of every candidate and of the final answer; False if unknown."""
        truth = self.pose(summary)
        if truth is None:
            return False
        for candidate in summary.candidates:
            candidate.e_R, candidate.e_t = pose_errors(_pose(candidate.pose), truth)
        if summary.final is not None:
            summary.final_e_R, summary.final_e_t = pose_errors(
                _pose(summary.final.get("cam1_from_cam0")), truth
            )
        elif summary.complete:
            # A run that ended without an answer counts as a failure (DESIGN.md: never dropped).
            summary.final_e_R = summary.final_e_t = FAILURE_ERROR_DEG
        return True


def _pose(value: object) -> RelativePose | None:
    if not isinstance(value, dict):
        return None
    try:
        return RelativePose.model_validate(value)
    except ValueError:
        return None
