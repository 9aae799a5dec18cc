"""``poseagent profile``: a pair as JSON, a data set as a resumable profile table."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from poseagent.cli import main
from poseagent.tables.builder import read_table
from poseagent.tables.profiles import PROFILE_SCHEMA, ProfileJob, timing_column
from tools.core.dataset import load_dataset
from tools.profilers.schema import FEATURE_SCHEMA_VERSION, feature_names

TUM_K = "535.4,539.2,320.1,247.6"


def test_profile_command_prints_the_profile_as_json(
    sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pair = load_dataset(sample_dir).pairs[1]
    assert (
        main(
            [
                "profile",
                str(pair.image0),
                str(pair.image1),
                "--K0",
                TUM_K,
                "--K1",
                TUM_K,
                "--groups",
                "geometry",
            ]
        )
        == 0
    )
    profile = json.loads(capsys.readouterr().out)
    assert list(profile["features"]) == feature_names("geometry")
    assert profile["features"]["xfeat_matches"] > 100
    assert profile["schema_version"] == FEATURE_SCHEMA_VERSION
    assert profile["tools_run"] == ["profile_orb", "profile_xfeat", "profile_flow"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["a.png"], "expected two images"),
        (["a.png", "b.png"], "--K0 and --K1 are required"),
        (["missing0.png", "missing1.png", "--K0", TUM_K, "--K1", TUM_K], "image file not found"),
        (["--data", "."], "--data needs --out"),
    ],
)
def test_profile_command_reports_user_errors(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["profile", *argv]) == 2
    assert message in capsys.readouterr().err


def test_bad_groups_and_intrinsics_are_user_errors(
    sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pair = load_dataset(sample_dir).pairs[0]
    images = [str(pair.image0), str(pair.image1)]
    assert main(["profile", *images, "--K0", TUM_K, "--K1", TUM_K, "--groups", "sky"]) == 2
    assert "unknown feature group 'sky'" in capsys.readouterr().err
    assert main(["profile", *images, "--K0", "1,2", "--K1", TUM_K]) == 2
    assert "--K0: expected 4 values" in capsys.readouterr().err


def test_profile_table_is_built_from_the_schema_and_resumes(
    sample_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The builder gives its one worker every core; keep it at one thread like the other tests.
    monkeypatch.setattr("poseagent.tables.builder.os.cpu_count", lambda: 1)
    out = tmp_path / "profiles.parquet"
    argv = ["profile", "--data", str(sample_dir), "--out", str(out), "--limit", "2", "--quiet"]
    assert main(argv) == 0
    assert "2 of 54 pairs profiled" in capsys.readouterr().out
    rows = read_table(out)
    assert len(rows) == 2 and list(rows[0]) == PROFILE_SCHEMA.names
    row = rows[0]
    assert row["schema_version"] == FEATURE_SCHEMA_VERSION
    assert row["xfeat_matches"] > 100 and math.isnan(row["model_sky_ratio_0"])
    assert row[timing_column("total")] > 0
    assert json.loads(row["tool_status"])["profile_models"] == "unavailable"
    assert main(argv) == 0  # resumable: the next two pairs, none of the first two again
    assert len(read_table(out)) == 4


def test_profile_job_keys_and_columns() -> None:
    job = ProfileJob("tum")
    assert job.key_columns == ("pair_id",)
    names = PROFILE_SCHEMA.names
    assert names[:4] == ["dataset", "scene", "pair_id", "schema_version"]
    assert names[4 : 4 + len(feature_names("all"))] == feature_names("all")
    assert ProfileJob("tum", groups="scene").schema.names[
        4 : 4 + len(feature_names("scene"))
    ] == feature_names("scene")
