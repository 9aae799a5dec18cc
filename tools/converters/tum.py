"""TUM RGB-D sequences (``rgb.txt`` + ``groundtruth.txt``) → a ``pairs.jsonl`` folder.

``groundtruth.txt`` lines are ``timestamp tx ty tz qx qy qz qw``: the pose of the RGB optical
centre as world←camera (camera-to-world), sampled by motion capture at ~100 Hz, not at image
timestamps. Each image's pose is interpolated between the two bracketing ground-truth samples
(slerp for the rotation, linear for the translation); images before the first sample, after the
last, or inside a gap in the ground truth longer than ``max_gap`` are skipped, because
interpolating across a tracking drop-out would invent a pose. Then
``T_0to1 = inv(T_w_c1) @ T_w_c0``.

Intrinsics: ``--K`` or TUM's published per-camera calibration (fr1/fr2/fr3, detected from the
sequence folder name). fr1 and fr2 images are distorted; with the published calibration they are
undistorted on the way in (``cv2.undistort`` keeping K) so the stored K is an exact pinhole
model. fr3 images are already undistorted.
"""

from __future__ import annotations

import argparse
import itertools
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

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
    float_list,
    frame_pairs,
    int_list,
    intrinsics_arg,
    intrinsics_matrix,
    parse_floats,
    relative_from_world_from_cam,
    require_dir,
    write_dataset,
)
from tools.core.argtypes import non_negative_float, positive_int

NAME = "tum"
TITLE = "TUM RGB-D (rgb.txt + groundtruth.txt)"
LICENCE = (
    'TUM RGB-D benchmark data is CC BY 4.0 (cite Sturm et al., "A Benchmark for the '
    'Evaluation of RGB-D SLAM Systems", IROS 2012).'
)


@dataclass(frozen=True)
class Calibration:
    """A TUM camera's published RGB calibration (pixels of the 640×480 files)."""

    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, float, float, float, float]


# From the TUM RGB-D "File Formats / Intrinsic Camera Calibration" page (ROS default distortion
# order k1 k2 p1 p2 k3). fr3 images were undistorted by TUM already, hence zero distortion.
CALIBRATIONS: dict[str, Calibration] = {
    "fr1": Calibration(517.3, 516.5, 318.6, 255.3, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "fr2": Calibration(520.9, 521.0, 325.1, 249.7, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "fr3": Calibration(535.4, 539.2, 320.1, 247.6, (0.0, 0.0, 0.0, 0.0, 0.0)),
}


@dataclass(frozen=True)
class TumOptions:
    """TUM-specific options. ``K`` is ``(fx, fy, cx, cy)`` or 9 values; ``max_gap`` in seconds."""

    K: tuple[float, ...] | None = None
    distortion: tuple[float, ...] | None = None
    undistort: bool = True
    gaps: tuple[int, ...] = (10, 20, 30)
    stride: int = 10
    max_gap: float = 0.05
    scene: str | None = None


def detect_camera(folder_name: str) -> str | None:
    """``fr1``/``fr2``/``fr3`` from names like ``rgbd_dataset_freiburg3_long_office_household``."""
    match = re.search(r"(?:freiburg|fr)([123])(?![0-9])", folder_name.lower())
    return f"fr{match.group(1)}" if match else None


def scene_name(folder: Path) -> str:
    """The sequence name without TUM's ``rgbd_dataset_`` prefix."""
    name = folder.name
    return name[len("rgbd_dataset_") :] if name.startswith("rgbd_dataset_") else name


@dataclass(frozen=True)
class Frame:
    """One RGB image with its interpolated camera-to-world pose."""

    stamp: str
    time: float
    path: Path
    origin: str
    world_from_cam: np.ndarray


def read_images(path: Path) -> list[tuple[str, float, str, str]]:
    """``rgb.txt`` as ``(timestamp text, seconds, relative file, origin)`` sorted by time."""
    rows = []
    for number, line in data_lines(path):
        tokens = line.split()
        where = at(path, number)
        expect_tokens(tokens, 2, where, "timestamp filename")
        seconds = float(parse_floats(tokens[:1], where, "timestamp")[0])
        rows.append((tokens[0], seconds, tokens[1], where))
    if not rows:
        raise ConverterError(f"{path}: no image lines")
    rows.sort(key=lambda row: row[1])
    for previous, current in itertools.pairwise(rows):
        if previous[1] == current[1]:
            raise ConverterError(
                f"{current[3]}: duplicate image timestamp {current[0]} (also at {previous[3]})"
            )
    return rows


def read_ground_truth(path: Path) -> tuple[np.ndarray, np.ndarray, Rotation]:
    """``groundtruth.txt`` as sorted ``(times, positions (N, 3), rotations)``, camera-to-world."""
    times, positions, quaternions, origins = [], [], [], []
    for number, line in data_lines(path):
        where = at(path, number)
        tokens = line.split()
        expect_tokens(tokens, 8, where, "timestamp tx ty tz qx qy qz qw")
        values = parse_floats(tokens, where)
        quaternion = values[4:8]
        norm = float(np.linalg.norm(quaternion))
        if not np.all(np.isfinite(values)) or not 0.5 < norm < 1.5:
            raise ConverterError(
                f"{where}: not a valid pose (quaternion norm {norm:.3g}, expected ~1)"
            )
        times.append(values[0])
        positions.append(values[1:4])
        quaternions.append(quaternion)  # scipy expects scalar-last (qx qy qz qw), as TUM stores
        origins.append(where)
    if len(times) < 2:
        raise ConverterError(
            f"{path}: need at least 2 ground-truth poses to interpolate, got {len(times)}"
        )
    order = np.argsort(times, kind="stable")
    t = np.asarray(times)[order]
    repeated = np.flatnonzero(np.diff(t) <= 0)
    if repeated.size:
        first = int(order[repeated[0] + 1])
        raise ConverterError(f"{origins[first]}: duplicate ground-truth timestamp {t[repeated[0]]}")
    return t, np.asarray(positions)[order], Rotation.from_quat(np.asarray(quaternions)[order])


def interpolate_poses(
    gt_times: np.ndarray,
    gt_positions: np.ndarray,
    gt_rotations: Rotation,
    query: np.ndarray,
    max_gap: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Camera-to-world poses at ``query`` times.

    Returns ``(poses (M, 4, 4), valid mask (len(query),), outside-range mask, in-gap mask)``;
    the poses are those of the valid queries only.
    """
    inside = (query >= gt_times[0]) & (query <= gt_times[-1])
    upper = np.clip(np.searchsorted(gt_times, query, side="right"), 1, len(gt_times) - 1)
    gap = gt_times[upper] - gt_times[upper - 1]
    # A query that falls exactly on a sample needs no interpolation, whatever the gap next to it.
    exact = (gt_times[upper - 1] == query) | (gt_times[upper] == query)
    in_gap = inside & (gap > max_gap) & ~exact
    valid = inside & ~in_gap
    times = query[valid]
    rotations = (
        Slerp(gt_times, gt_rotations)(times).as_matrix() if times.size else np.empty((0, 3, 3))
    )
    positions = np.stack([np.interp(times, gt_times, gt_positions[:, k]) for k in range(3)], axis=1)
    poses = np.tile(np.eye(4), (times.size, 1, 1))
    poses[:, :3, :3] = rotations
    poses[:, :3, 3] = positions
    return poses, valid, ~inside, in_gap


def _intrinsics(
    folder: Path, options: TumOptions
) -> tuple[np.ndarray, tuple[float, ...] | None, str]:
    """K, the distortion to remove (or None) and a sentence for ``SOURCE.md``."""
    if options.K is not None:
        K = intrinsics_matrix(options.K)
        distortion = options.distortion if options.undistort else None
        text = f"Intrinsics: given on the command line, K={K.tolist()}"
        if distortion:
            text += f", images undistorted with d={list(distortion)}"
        return K, distortion, text + "."
    camera = detect_camera(folder.name)
    if camera is None:
        raise ConverterError(
            f"{folder}: cannot tell the TUM camera (fr1/fr2/fr3) from the folder name; "
            "pass --K fx,fy,cx,cy"
        )
    calibration = CALIBRATIONS[camera]
    K = intrinsics_matrix((calibration.fx, calibration.fy, calibration.cx, calibration.cy))
    distortion = options.distortion or calibration.distortion
    text = (
        f"Intrinsics: TUM's published {camera} RGB calibration fx={calibration.fx} "
        f"fy={calibration.fy} cx={calibration.cx} cy={calibration.cy}"
    )
    if not any(distortion):
        return K, None, text + ", zero distortion (images stored as given)."
    if not options.undistort:
        return (
            K,
            None,
            (
                text + f"; the images are NOT undistorted (d={list(distortion)} "
                "ignored by request), so K is only approximate."
            ),
        )
    return (
        K,
        distortion,
        (
            text + f"; images undistorted with d={list(distortion)} "
            "(cv2.undistort keeping K), so K is exact for the stored files."
        ),
    )


def collect(src: Path, options: TumOptions) -> tuple[list[PairDraft], list[str]]:
    """All candidate pairs of a TUM sequence folder, and notes for ``SOURCE.md``."""
    folder = require_dir(Path(src), "TUM sequence folder")
    if options.stride < 1 or not options.gaps or min(options.gaps) < 1:
        raise ConverterError("gaps and stride must be positive integers")
    scene = options.scene or scene_name(folder)
    K, distortion, intrinsics_note = _intrinsics(folder, options)
    images = read_images(folder / "rgb.txt")
    gt_times, gt_positions, gt_rotations = read_ground_truth(folder / "groundtruth.txt")
    query = np.array([row[1] for row in images])
    poses, valid, outside, in_gap = interpolate_poses(
        gt_times, gt_positions, gt_rotations, query, options.max_gap
    )
    posed = [row for row, ok in zip(images, valid, strict=True) if ok]
    frames = [
        Frame(row[0], row[1], folder / row[2], row[3], pose)
        for row, pose in zip(posed, poses, strict=True)
    ]
    source = f"TUM RGB-D {scene}"
    drafts = []
    for i, j in frame_pairs(len(frames), options.gaps, options.stride):
        f0, f1 = frames[i], frames[j]
        drafts.append(
            PairDraft(
                pair_id=f"{scene}_{f0.stamp}_{f1.stamp}",
                scene=scene,
                image0=_image(f0, scene, K, distortion),
                image1=_image(f1, scene, K, distortion),
                T_0to1=relative_from_world_from_cam(f0.world_from_cam, f1.world_from_cam),
                source=source,
                origin=f"{f0.origin} / {f1.origin}",
            )
        )
    notes = [
        intrinsics_note,
        f"Frames: {len(frames)} of {len(images)} images have a pose; {int(outside.sum())} lie "
        f"outside the ground-truth time range and {int(in_gap.sum())} in ground-truth gaps "
        f"> {options.max_gap * 1000:g} ms (skipped).",
        f"Pairs: frame gaps {list(options.gaps)} (in frames with a pose), an anchor every "
        f"{options.stride} frames.",
    ]
    return drafts, notes


def _image(
    frame: Frame, scene: str, K: np.ndarray, distortion: tuple[float, ...] | None
) -> SourceImage:
    return SourceImage(
        path=frame.path,
        name=f"{scene}/{frame.path.name}",
        K=K,
        distortion=distortion,
        origin=frame.origin,
    )


def convert(
    src: Path,
    out: Path,
    options: TumOptions | None = None,
    common: CommonOptions | None = None,
    command: str | None = None,
) -> ConversionResult:
    """Convert a TUM RGB-D sequence folder into a data-set folder at ``out``."""
    options = options or TumOptions()
    drafts, notes = collect(Path(src), options)
    info = SourceInfo(
        format=NAME,
        title=TITLE,
        src=Path(src).absolute(),
        converter=__name__,
        ground_truth=(
            "motion capture, world<-camera (tx ty tz qx qy qz qw), interpolated at each "
            "image timestamp (slerp + linear) between the bracketing samples; "
            "T_0to1 = inv(T_w_c1) @ T_w_c0. Translation in metres."
        ),
        licence=LICENCE,
        command=command,
        notes=tuple(notes),
    )
    return write_dataset(drafts, Path(out), common or CommonOptions(), info)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The TUM options of ``poseagent data convert tum``."""
    parser.add_argument(
        "--K",
        type=intrinsics_arg,
        default=None,
        metavar="FX,FY,CX,CY",
        help="intrinsics (default: TUM's fr1/fr2/fr3 calibration, from the folder name)",
    )
    parser.add_argument(
        "--distortion",
        type=float_list,
        default=None,
        metavar="K1,K2,P1,P2[,K3]",
        help="distortion to remove from the images (default: fr1/fr2's published "
        "values; none with --K)",
    )
    parser.add_argument(
        "--no-undistort",
        dest="undistort",
        action="store_false",
        help="store the images as given even when they are distorted",
    )
    parser.add_argument(
        "--gaps",
        type=int_list,
        default=TumOptions.gaps,
        metavar="G1,G2,...",
        help="frame gaps of the pairs (default 10,20,30 at 30 Hz)",
    )
    parser.add_argument(
        "--stride",
        type=positive_int,
        default=TumOptions.stride,
        help="an anchor frame every N frames (default 10)",
    )
    parser.add_argument(
        "--max-gap",
        type=non_negative_float,
        default=TumOptions.max_gap,
        metavar="SECONDS",
        help="skip images whose bracketing GT samples are further apart (default 0.05)",
    )
    parser.add_argument(
        "--scene", default=None, help="scene name (default: the folder name without rgbd_dataset_)"
    )


def run_from_args(
    src: Path, out: Path, args: argparse.Namespace, common: CommonOptions, command: str | None
) -> ConversionResult:
    """``convert`` with the options parsed by :func:`add_arguments`."""
    options = TumOptions(
        K=args.K,
        distortion=args.distortion,
        undistort=args.undistort,
        gaps=args.gaps,
        stride=args.stride,
        max_gap=args.max_gap,
        scene=args.scene,
    )
    return convert(src, out, options, common, command)
