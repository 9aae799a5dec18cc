"""KITTI odometry (``sequences/NN/image_C/*.png``, ``calib.txt``, ``poses/NN.txt``) → pairs.

``poses/NN.txt`` has one line per frame: the 3×4 row-major pose of the left grey camera (cam0) as
camera-to-world, world = cam0 of frame 0. ``calib.txt`` holds the rectified projection matrices
``P0..P3 = K [I | t_c]`` (all cameras share cam0's orientation after rectification), so
``K = P_c[:, :3]`` and ``cam_c_from_cam0 = [I | K⁻¹ P_c[:, 3]]``. For camera 0 this is the
identity; for another camera the relative pose is conjugated by that fixed offset. Then
``T_0to1 = inv(T_w_c1) @ T_w_c0``.

``SRC`` is the data-set root holding ``sequences/`` (and ``poses/``), or one sequence folder
``sequences/NN`` (poses then default to ``../../poses/NN.txt``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tools.converters.common import (
    CommonOptions,
    ConversionResult,
    ConverterError,
    PairDraft,
    SourceImage,
    SourceInfo,
    at,
    data_lines,
    expect_tokens,
    frame_pairs,
    int_list,
    invert_rigid,
    parse_floats,
    relative_from_world_from_cam,
    require_dir,
    require_file,
    rigid_matrix,
    write_dataset,
)
from tools.core.argtypes import positive_int

NAME = "kitti"
TITLE = "KITTI odometry (poses/NN.txt + calib.txt)"
LICENCE = "KITTI is CC BY-NC-SA 3.0 (non-commercial; cite Geiger et al., CVPR 2012)."


@dataclass(frozen=True)
class KittiOptions:
    """KITTI-specific options; ``sequences=None`` means every sequence that has a poses file."""

    sequences: tuple[str, ...] | None = None
    camera: int = 0
    gaps: tuple[int, ...] = (1, 2, 4)
    stride: int = 5
    poses: Path | None = None


def read_calibration(path: Path, camera: int) -> tuple[np.ndarray, np.ndarray]:
    """``(K, cam_c_from_cam0)`` of camera ``camera`` from a KITTI ``calib.txt``."""
    key = f"P{camera}"
    for number, line in data_lines(path):
        name, _, rest = line.partition(":")
        if name.strip() != key:
            continue
        where = at(path, number)
        tokens = rest.split()
        expect_tokens(tokens, 12, where, f"{key}: 3x4 row-major projection matrix")
        P = parse_floats(tokens, where, key).reshape(3, 4)
        K = P[:, :3].copy()
        if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
            raise ConverterError(f"{where}: {key}[:, :3] is not a pinhole matrix: {K.tolist()}")
        offset = np.eye(4)
        offset[:3, 3] = np.linalg.solve(K, P[:, 3])
        return K, offset
    raise ConverterError(f"{path}: no line '{key}:' (camera {camera} projection matrix)")


def read_poses(path: Path) -> list[tuple[np.ndarray, str]]:
    """``poses/NN.txt`` as a list of ``(world_from_cam0 4×4, origin)``, one per frame."""
    require_file(path, "KITTI poses file")
    poses = []
    for number, line in data_lines(path):
        where = at(path, number)
        tokens = line.split()
        expect_tokens(tokens, 12, where, "3x4 row-major camera-to-world pose")
        poses.append((rigid_matrix(parse_floats(tokens, where), where), where))
    if not poses:
        raise ConverterError(f"{path}: no poses")
    return poses


def _layout(src: Path, options: KittiOptions) -> list[tuple[str, Path, Path]]:
    """``(sequence, sequence folder, poses file)`` for each sequence to convert."""
    root = require_dir(src, "KITTI odometry folder")
    if (root / "calib.txt").is_file():
        # One sequence folder: .../sequences/NN
        poses_dir = options.poses or root.parent.parent / "poses"
        return [(root.name, root, poses_dir / f"{root.name}.txt")]
    sequences_dir = require_dir(root / "sequences", "KITTI 'sequences' folder")
    poses_dir = options.poses or root / "poses"
    if options.sequences is not None:
        names = list(options.sequences)
        for name in names:
            require_dir(sequences_dir / name, f"KITTI sequence {name}")
    else:
        names = sorted(
            p.name
            for p in sequences_dir.iterdir()
            if p.is_dir() and (poses_dir / f"{p.name}.txt").is_file()
        )
        if not names:
            raise ConverterError(
                f"{sequences_dir}: no sequence has a poses file in {poses_dir} "
                "(ground truth exists for sequences 00-10 only)"
            )
    return [(name, sequences_dir / name, poses_dir / f"{name}.txt") for name in names]


def collect(src: Path, options: KittiOptions) -> tuple[list[PairDraft], list[str]]:
    """Candidate pairs of the selected sequences, and notes for ``SOURCE.md``."""
    if options.camera not in (0, 1, 2, 3):
        raise ConverterError(f"camera must be 0, 1, 2 or 3, got {options.camera}")
    if options.stride < 1 or not options.gaps or min(options.gaps) < 1:
        raise ConverterError("gaps and stride must be positive integers")
    drafts: list[PairDraft] = []
    notes: list[str] = []
    image_dir_name = f"image_{options.camera}"
    for sequence, folder, poses_path in _layout(Path(src), options):
        # Poses first: a sequence without ground truth (11-21) is the likelier mistake.
        poses = read_poses(poses_path)
        K, cam_from_cam0 = read_calibration(
            require_file(folder / "calib.txt", "KITTI calib.txt"), options.camera
        )
        image_dir = require_dir(folder / image_dir_name, f"KITTI image folder {image_dir_name}")
        frames = []
        for path in sorted(image_dir.glob("*.png")):
            if not path.stem.isdigit():
                raise ConverterError(f"{path}: KITTI frame files are named by frame number")
            index = int(path.stem)
            if index >= len(poses):
                raise ConverterError(
                    f"{path}: frame {index} has no pose ({poses_path} has {len(poses)} lines)"
                )
            world_from_cam0, where = poses[index]
            # The pose of camera c in the world: world_from_cam0 @ cam0_from_cam_c.
            frames.append((path, world_from_cam0 @ invert_rigid(cam_from_cam0), where))
        if not frames:
            raise ConverterError(f"{image_dir}: no .png images")
        scene = f"kitti_{sequence}"
        tag = "" if options.camera == 0 else f"_cam{options.camera}"
        for i, j in frame_pairs(len(frames), options.gaps, options.stride):
            (path0, pose0, where0), (path1, pose1, where1) = frames[i], frames[j]
            drafts.append(
                PairDraft(
                    pair_id=f"{scene}{tag}_{path0.stem}_{path1.stem}",
                    scene=scene,
                    image0=SourceImage(
                        path0, f"{scene}/{image_dir_name}/{path0.name}", K, origin=where0
                    ),
                    image1=SourceImage(
                        path1, f"{scene}/{image_dir_name}/{path1.name}", K, origin=where1
                    ),
                    T_0to1=relative_from_world_from_cam(pose0, pose1),
                    source=f"KITTI odometry sequence {sequence}, camera {options.camera}",
                    origin=f"{where0} / {where1}",
                )
            )
        notes.append(
            f"Sequence {sequence}: {len(frames)} frames of {image_dir_name}, K = P"
            f"{options.camera}[:, :3] = {K.tolist()}."
        )
    notes.append(
        f"Pairs: frame gaps {list(options.gaps)}, an anchor every {options.stride} frames."
    )
    return drafts, notes


def convert(
    src: Path,
    out: Path,
    options: KittiOptions | None = None,
    common: CommonOptions | None = None,
    command: str | None = None,
) -> ConversionResult:
    """Convert KITTI odometry sequences into a data-set folder at ``out``."""
    options = options or KittiOptions()
    drafts, notes = collect(Path(src), options)
    info = SourceInfo(
        format=NAME,
        title=TITLE,
        src=Path(src).absolute(),
        converter=__name__,
        ground_truth=(
            "KITTI odometry ground truth (GPS/INS), poses/NN.txt = 3x4 cam0 -> world; "
            "T_0to1 = inv(T_w_c1) @ T_w_c0 (conjugated by the rectified offset for "
            "cameras 1-3). Translation in metres."
        ),
        licence=LICENCE,
        command=command,
        notes=tuple(notes),
    )
    return write_dataset(drafts, Path(out), common or CommonOptions(), info)


def _sequence_list(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    if not names:
        raise argparse.ArgumentTypeError("expected sequence numbers such as 00,05")
    # KITTI folders are two-digit; accept "5" for "05".
    return tuple(name.zfill(2) if name.isdigit() else name for name in names)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The KITTI options of ``poseagent data convert kitti``."""
    parser.add_argument(
        "--sequences",
        type=_sequence_list,
        default=None,
        metavar="NN,NN",
        help="sequences to convert (default: every one with a poses file)",
    )
    parser.add_argument(
        "--camera",
        type=int,
        choices=(0, 1, 2, 3),
        default=0,
        help="which camera's images (default 0, the left grey camera)",
    )
    parser.add_argument(
        "--gaps",
        type=int_list,
        default=KittiOptions.gaps,
        metavar="G1,G2,...",
        help="frame gaps of the pairs (default 1,2,4 at 10 Hz)",
    )
    parser.add_argument(
        "--stride",
        type=positive_int,
        default=KittiOptions.stride,
        help="an anchor frame every N frames (default 5)",
    )
    parser.add_argument(
        "--poses",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder of NN.txt pose files (default SRC/poses)",
    )


def run_from_args(
    src: Path, out: Path, args: argparse.Namespace, common: CommonOptions, command: str | None
) -> ConversionResult:
    """``convert`` with the options parsed by :func:`add_arguments`."""
    options = KittiOptions(
        sequences=args.sequences,
        camera=args.camera,
        gaps=args.gaps,
        stride=args.stride,
        poses=args.poses,
    )
    return convert(src, out, options, common, command)
