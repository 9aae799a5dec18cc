"""The LoFTR adapter: unavailable without weights; a saved random checkpoint loads and runs.

The real ``loftr_outdoor.ckpt`` is not available offline, so the loading path is exercised with
a randomly initialised LoFTR saved the way LoFTR's releases are (a Lightning checkpoint with a
``state_dict`` whose keys carry the ``matcher.`` prefix).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from _estimator_scenes import SyntheticPair
from kornia.feature import LoFTR

from tools.estimators.models import clear_model_cache
from tools.estimators.registry import create_estimator
from tools.estimators.weights import ENV_WEIGHTS

ALLOWED = {"ok", "degenerate"}


def save_random_checkpoint(path: Path, prefix: str = "matcher.") -> Path:
    torch.manual_seed(0)
    state_dict = {
        f"{prefix}{key}": value for key, value in LoFTR(pretrained=None).state_dict().items()
    }
    torch.save({"epoch": 0, "state_dict": state_dict}, path)
    return path


def test_unavailable_without_weights(box_pair: SyntheticPair) -> None:
    estimator = create_estimator("loftr")
    availability = estimator.availability()
    assert not availability.available
    assert "loftr_outdoor.ckpt" in availability.reason and ENV_WEIGHTS in availability.reason
    candidate = estimator.estimate(
        box_pair.image0, box_pair.image1, box_pair.K0, box_pair.K1
    ).candidate
    assert candidate.status == "unavailable"
    assert "loftr_outdoor.ckpt" in candidate.message


def test_random_checkpoint_from_the_weights_folder_runs(
    box_pair: SyntheticPair, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    save_random_checkpoint(tmp_path / "loftr_outdoor.ckpt")
    monkeypatch.setenv(ENV_WEIGHTS, str(tmp_path))
    clear_model_cache()
    estimator = create_estimator("loftr", long_side=96)
    assert estimator.availability().available
    result = estimator.estimate(box_pair.image0, box_pair.image1, box_pair.K0, box_pair.K1)
    assert result.candidate.status in ALLOWED, result.candidate.message
    assert "match" in result.candidate.runtime_s
    model = estimator._models
    assert isinstance(model, LoFTR) and not model.training
    clear_model_cache()


def test_explicit_bare_state_dict_loads(tmp_path: Path) -> None:
    path = tmp_path / "my_loftr.pt"
    torch.save(LoFTR(pretrained=None).state_dict(), path)
    estimator = create_estimator("loftr", weights={"matcher": path})
    assert estimator.availability().reason.endswith("(explicit path)")
    estimator.setup()
    assert isinstance(estimator._models, LoFTR) and not estimator._models.training
    clear_model_cache()


def test_checkpoint_of_another_network_is_unavailable(
    box_pair: SyntheticPair, tmp_path: Path
) -> None:
    path = tmp_path / "wrong.ckpt"
    torch.save({"state_dict": {"something.weight": torch.zeros(3)}}, path)
    estimator = create_estimator("loftr", long_side=128, weights={"matcher": path})
    candidate = estimator.estimate(
        box_pair.image0, box_pair.image1, box_pair.K0, box_pair.K1
    ).candidate
    assert candidate.status == "unavailable"
    assert "lacks" in candidate.message
