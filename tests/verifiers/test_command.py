"""``poseagent verify``: cache → train → pair on two pairs of the bundled sample."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from poseagent.cli import main


def _two_pair_set(sample_dir: Path, folder: Path) -> Path:
    """A data set of the sample's first two pairs, images referenced by absolute path."""
    folder.mkdir()
    lines = (sample_dir / "pairs.jsonl").read_text().splitlines()[:2]
    records = []
    for line in lines:
        record = json.loads(line)
        for field in ("image0", "image1"):
            record[field] = str((sample_dir / record[field]).resolve())
        records.append(json.dumps(record))
    (folder / "pairs.jsonl").write_text("\n".join(records) + "\n")
    return folder


def test_cache_train_and_verify_one_pair(
    sample_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _two_pair_set(sample_dir, tmp_path / "tiny")
    cache_root, model = tmp_path / "cache", tmp_path / "model" / "verifier_geometric.json"
    assert (
        main(["verify", "cache", "--data", str(data), "--cache", str(cache_root), "--quiet"]) == 0
    )
    assert "2 pairs computed" in capsys.readouterr().out
    assert len(list(cache_root.glob("tiny/*.evidence.npz"))) == 2
    assert len(list(cache_root.glob("tiny/*.tokens-xfeat.npz"))) == 2
    # Idempotent: a second run computes nothing.
    assert (
        main(["verify", "cache", "--data", str(data), "--cache", str(cache_root), "--quiet"]) == 0
    )
    assert "0 pairs computed, 2 already cached" in capsys.readouterr().out

    # Without tables the default (table candidates only) has nothing to learn from: it says so.
    no_tables = ["--tables", str(tmp_path / "no_tables"), "--out", str(model), "--quiet"]
    common = ["verify", "train", "--data", str(data), "--cache", str(cache_root)]
    assert main(common + no_tables) == 2
    assert "--synthetic-per-pair" in capsys.readouterr().err
    assert not model.exists()

    assert (
        main(
            [
                "verify",
                "train",
                "--data",
                str(data),
                "--cache",
                str(cache_root),
                "--tables",
                str(tmp_path / "no_tables"),
                "--out",
                str(model),
                "--synthetic-per-pair",
                "12",
            ]
        )
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    assert summary["pairs"] == 2 and summary["rows_by_kind"] == {"synthetic": 24}
    assert model.with_name("verifier_geometric.rot.ubj").is_file()

    pair = json.loads((data / "pairs.jsonl").read_text().splitlines()[0])
    R = ",".join(str(v) for row in pair["T_0to1"][:3] for v in row[:3])
    t = ",".join(str(row[3]) for row in pair["T_0to1"][:3])
    K = ",".join(str(v) for row in pair["K0"] for v in row)
    assert (
        main(
            [
                "verify",
                "pair",
                pair["image0"],
                pair["image1"],
                "--K0",
                K,
                "--K1",
                K,
                "--R",
                R,
                "--t",
                t,
                "--model",
                str(model),
            ]
        )
        == 0
    )
    output = json.loads(capsys.readouterr().out)
    assert output["status"] == "ok" and output["e_R_hat"] >= 0


def test_unknown_set_and_verifier_are_named(
    sample_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["verify", "cache", "--data", str(sample_dir), "--sets", "nope"]) == 2
    assert "unknown sets ['nope']" in capsys.readouterr().err
    assert (
        main(
            [
                "verify",
                "pair",
                "a",
                "b",
                "--K0",
                "1,1,0,0",
                "--K1",
                "1,1,0,0",
                "--R",
                "1,0,0,0,1,0,0,0,1",
                "--t",
                "1,0,0",
                "--verifier",
                "magic",
            ]
        )
        == 2
    )
    assert "unknown verifier 'magic' (known: geometric, pvn)" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("R", "t", "message"),
    [
        ("1,2,3,4,5,6,7,8,9", "1,0,0", "--R: not a rotation matrix"),
        ("1,0,0,0,1,0,0,0,-1", "1,0,0", "--R: not a rotation matrix"),  # a reflection
        ("1,0,0,0,1,0,0,0,1", "0,0,0", "--t: needs a finite, nonzero translation"),
    ],
)
def test_a_candidate_that_is_not_a_pose_is_refused(
    R: str, t: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # Rounded rotations are projected back onto SO(3); these are wrong inputs, not rounding.
    argv = ["verify", "pair", "a", "b", "--K0", "1,1,0,0", "--K1", "1,1,0,0", "--R", R, "--t", t]
    assert main(argv) == 2
    assert message in capsys.readouterr().err
