"""``poseagent data convert|formats`` through ``poseagent.cli.main``."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from poseagent import cli
from poseagent.commands import COMMANDS
from tools.converters.registry import format_names
from tools.core.dataset import load_dataset


@pytest.fixture(autouse=True)
def only_data_command(monkeypatch: pytest.MonkeyPatch) -> None:
    # Other sub-commands are built by other work and may not import here; the CLI is the same.
    monkeypatch.setattr(cli, "COMMANDS", ("data",))


def test_data_is_a_registered_command() -> None:
    assert "data" in COMMANDS


def test_convert_writes_a_loadable_set_and_a_reproducible_command(
    scene, tmp_path: Path, capsys
) -> None:
    root = scene.write_kitti(tmp_path / "dataset", "00", list(scene.hand_made))
    out = tmp_path / "out"
    code = cli.main(
        [
            "data",
            "convert",
            "kitti",
            str(root),
            str(out),
            "--gaps",
            "1",
            "--stride",
            "1",
            "--image-mode",
            "hardlink",
        ]
    )
    assert code == 0
    assert "1 pairs" in capsys.readouterr().out
    dataset = load_dataset(out)
    scene.assert_hand_made(dataset, "kitti_00_000000_000001")
    source = (out / "SOURCE.md").read_text()
    command = source.split("- **Command:** `", 1)[1].split("`", 1)[0]
    words = shlex.split(command)
    assert words[:4] == ["poseagent", "data", "convert", "kitti"]
    assert "--image-mode" in words and "--max-rotation" in words  # defaults spelled out
    # Running the recorded command again reproduces the set.
    words[words.index(str(out))] = str(tmp_path / "again")
    assert cli.main(words[1:]) == 0
    assert (tmp_path / "again" / "pairs.jsonl").read_bytes() == (out / "pairs.jsonl").read_bytes()


def test_converter_errors_are_one_line_exit_2(scene, tmp_path: Path, capsys) -> None:
    root = scene.write_kitti(tmp_path / "dataset", "00", scene.cameras)
    (root / "poses" / "00.txt").write_text("1 2 3\n")
    code = cli.main(["data", "convert", "kitti", str(root), str(tmp_path / "out")])
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("poseagent data: error: ") and "00.txt:1: expected 12 values" in err
    assert cli.main(["data", "convert", "tum", str(tmp_path / "nope"), str(tmp_path / "o")]) == 2
    assert "source not found" in capsys.readouterr().err


def test_formats_come_from_the_registry(capsys) -> None:
    assert cli.main(["data", "formats"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == format_names()
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["data", "convert", "bogus", "a", "b"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'bogus'" in capsys.readouterr().err


def test_option_types_are_checked_by_argparse(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit):
        cli.main(["data", "convert", "tum", str(tmp_path), str(tmp_path / "o"), "--K", "1,2,3"])
    assert "expected 4 values" in capsys.readouterr().err


@pytest.mark.parametrize("name", format_names())
@pytest.mark.parametrize("extra", [[], ["--max-pairs", "7", "--overwrite"]])
def test_recorded_command_parses_back_to_the_same_options(name: str, extra: list[str]) -> None:
    from poseagent.commands.data import command_line

    if name == "scannet1500":
        extra = [*extra, "--size", "native"]
    parser = cli.build_parser()
    args = parser.parse_args(["data", "convert", name, "src dir", "out", *extra])
    again = parser.parse_args(shlex.split(command_line(args.format_parser, args))[1:])
    assert vars(again) == vars(args)
