"""ScanNet-1500 as distributed with the SuperGlue and LoFTR/LightGlue evaluations → pairs.

Two inputs are understood:

* **SuperGlue pairs with ground truth** (``scannet_test_pairs_with_gt.txt``): one pair a line,
  ``path0 path1 rot0 rot1 K0(9) K1(9) T_0to1(16)``. K is for the image files as stored (the
  1296×968 colour frames); ``T_0to1`` is already ``cam1_from_cam0`` and is copied as is.
  ``rot0``/``rot1`` are EXIF-style quarter turns, always 0 for ScanNet; others are refused.
* **LoFTR ``test.npz``**: ``name`` rows ``(scene_id, sub_id, frame0, frame1)``, images at
  ``<root>/scene{id:04d}_{sub:02d}/color/<frame>.jpg``, camera-to-world poses at
  ``<root>/<scene>/pose/<frame>.txt`` (``T_0to1 = inv(T_w_c1) @ T_w_c0``, LoFTR's
  ``pose1 @ inv(pose0)`` with world-to-camera poses). Intrinsics come from LoFTR's
  ``intrinsics.npz`` (per scene, for 640×480, the resolution LoFTR resizes to), or, without it, from
  raw ScanNet's ``<scene>/intrinsic/intrinsic_color.txt`` (for the colour files as stored). When
  the pose files are absent the npz's own ``rel_pose`` (3×4 ``cam1_from_cam0`` per pair) is used.

The evaluations run at 640×480, so images are stored at that size by default (``--size native``
keeps them), with K scaled by the pixel-centre rule of :func:`tools.core.pose.scale_intrinsics`.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
    parse_floats,
    relative_from_world_from_cam,
    require_file,
    rigid_matrix,
    write_dataset,
)

NAME = "scannet1500"
TITLE = "ScanNet-1500 (SuperGlue pairs txt or LoFTR test.npz)"
LICENCE = (
    "ScanNet Terms of Use (non-commercial research only; redistribution restricted). "
    "Keep this folder out of anything redistributed."
)
SUPERGLUE_FILE = "scannet_test_pairs_with_gt.txt"
LOFTR_FILE = "test.npz"
LOFTR_INTRINSICS = "intrinsics.npz"
LOFTR_SIZE = (640, 480)
SUPERGLUE_COLUMNS = 38
SCENE_PATTERN = re.compile(r"scene\d{4}_\d{2}")


@dataclass(frozen=True)
class ScanNetOptions:
    """``images``: root of the image paths; ``size``: stored (width, height), None keeps files."""

    images: Path | None = None
    intrinsics: Path | None = None
    size: tuple[int, int] | None = LOFTR_SIZE


def _locate(src: Path) -> tuple[str, Path]:
    """``("superglue" | "loftr", file)`` for a pairs file or a folder that holds one."""
    if src.is_file():
        if src.suffix == ".npz":
            return "loftr", src
        return "superglue", src
    if src.is_dir():
        if (src / LOFTR_FILE).is_file():
            return "loftr", src / LOFTR_FILE
        if (src / SUPERGLUE_FILE).is_file():
            return "superglue", src / SUPERGLUE_FILE
        raise ConverterError(
            f"{src}: neither {LOFTR_FILE} (LoFTR) nor {SUPERGLUE_FILE} "
            "(SuperGlue) in this folder; pass the pairs file itself"
        )
    raise ConverterError(f"ScanNet-1500 source not found: {src}")


def _scene_of(path: str, where: str) -> str:
    match = SCENE_PATTERN.search(path)
    if match is None:
        raise ConverterError(
            f"{where}: cannot find a ScanNet scene name (sceneXXXX_YY) in {path!r}"
        )
    return match.group(0)


def _frame_label(stem: str, scene: str) -> str:
    """``scene0707_00_frame-000015`` → ``frame-000015`` (the scene is already in the pair id)."""
    if not stem.startswith(scene):
        return stem
    return stem[len(scene) :].lstrip("_-") or stem


def collect_superglue(path: Path, options: ScanNetOptions) -> tuple[list[PairDraft], list[str]]:
    """Pairs of a SuperGlue ``*_pairs_with_gt.txt`` file (K and T_0to1 given per line)."""
    root = options.images or path.parent
    drafts = []
    for number, line in data_lines(path):
        where = at(path, number)
        tokens = line.split()
        if len(tokens) != SUPERGLUE_COLUMNS:
            raise ConverterError(
                f"{where}: expected {SUPERGLUE_COLUMNS} columns (path0 path1 rot0 rot1 K0(9) "
                f"K1(9) T_0to1(16)), got {len(tokens)}"
                + (" — a pairs list without ground truth?" if len(tokens) <= 4 else "")
            )
        name0, name1 = tokens[0], tokens[1]
        rotations = parse_floats(tokens[2:4], where, "rot0/rot1")
        if np.any(rotations != 0):
            raise ConverterError(
                f"{where}: rot0/rot1 = {rotations.astype(int).tolist()}; "
                "rotated images are not supported (ScanNet pairs have 0 0)"
            )
        K0 = parse_floats(tokens[4:13], where, "K0").reshape(3, 3)
        K1 = parse_floats(tokens[13:22], where, "K1").reshape(3, 3)
        T = rigid_matrix(parse_floats(tokens[22:38], where, "T_0to1"), where, "T_0to1")
        scene = _scene_of(name0, where)
        if _scene_of(name1, where) != scene:
            raise ConverterError(f"{where}: the two images are from different scenes")
        stem0, stem1 = Path(name0).stem, Path(name1).stem
        drafts.append(
            PairDraft(
                pair_id=f"{scene}_{_frame_label(stem0, scene)}_{_frame_label(stem1, scene)}",
                scene=scene,
                image0=SourceImage(
                    root / name0, f"{scene}/{Path(name0).name}", K0, size=options.size, origin=where
                ),
                image1=SourceImage(
                    root / name1, f"{scene}/{Path(name1).name}", K1, size=options.size, origin=where
                ),
                T_0to1=T,
                source=f"ScanNet-1500 (SuperGlue {path.name})",
                origin=where,
            )
        )
    if not drafts:
        raise ConverterError(f"{path}: no pairs")
    notes = [
        f"Pairs, K and T_0to1 from SuperGlue's {path.name} (K for the files as stored), "
        f"images read from {root}."
    ]
    return drafts, notes


def _load_npz(
    path: Path, what: str, keys: tuple[str, ...] | None = None
) -> tuple[dict[str, Any], list[str]]:
    """``(arrays, every key in the file)``: the arrays ``keys`` (default all) of an npz file.

    These files hold plain numeric arrays, so there is no reason to unpickle (which could run
    code from a downloaded file). Keys that are absent are simply missing from the result.
    """
    require_file(path, what)
    try:
        with np.load(path, allow_pickle=False) as data:
            wanted = data.files if keys is None else [k for k in keys if k in data.files]
            return {key: data[key] for key in wanted}, list(data.files)
    except (OSError, ValueError) as e:
        raise ConverterError(f"{path}: cannot read {what} ({e})") from e


def _label(value: Any) -> str:
    """An npz ``name`` entry as text: integers without a trailing ``.0``."""
    if isinstance(value, bytes):
        value = value.decode()
    try:
        number = float(value)
    except (TypeError, ValueError):
        return str(value)
    return str(int(number)) if number.is_integer() else str(value)


def _image_root(npz: Path, options: ScanNetOptions, scene: str) -> Path:
    if options.images is not None:
        return options.images
    tried = [npz.parent, npz.parent / "scannet_test_1500", npz.parent / "scans_test"]
    for candidate in tried:
        if (candidate / scene).is_dir():
            return candidate
    raise ConverterError(
        f"cannot find the scene folders (e.g. {scene}/color/) next to {npz}; "
        f"tried {[str(p) for p in tried]}; pass --images DIR"
    )


def collect_loftr(path: Path, options: ScanNetOptions) -> tuple[list[PairDraft], list[str]]:
    """Pairs of a LoFTR ``test.npz`` (images, poses and intrinsics from the scene folders)."""
    data, keys = _load_npz(path, "LoFTR test.npz", keys=("name", "rel_pose"))
    if "name" not in data:
        raise ConverterError(f"{path}: no 'name' array (keys: {sorted(keys)})")
    names = np.asarray(data["name"])
    if names.ndim != 2 or names.shape[1] != 4 or len(names) == 0:
        raise ConverterError(
            f"{path}: 'name' must have shape (N, 4) = (scene_id, sub_id, frame0, "
            f"frame1), got {names.shape}"
        )
    rows = []
    for index, row in enumerate(names):
        where = f"{path}: name[{index}]"
        try:
            scene = f"scene{int(row[0]):04d}_{int(row[1]):02d}"
        except (TypeError, ValueError):
            raise ConverterError(
                f"{where}: scene id/sub id {row[:2].tolist()} are not integers"
            ) from None
        rows.append((where, scene, _label(row[2]), _label(row[3])))
    root = _image_root(path, options, rows[0][1])

    intrinsics_path = options.intrinsics or path.parent / LOFTR_INTRINSICS
    intrinsics = None
    if options.intrinsics is not None or intrinsics_path.is_file():
        intrinsics = _load_npz(intrinsics_path, "intrinsics file")[0]

    def camera(scene: str, where: str) -> tuple[np.ndarray, tuple[int, int] | None]:
        """``(K, the size K is for)`` of a scene: LoFTR's npz, else raw ScanNet's file."""
        if intrinsics is not None:
            if scene not in intrinsics:
                raise ConverterError(f"{intrinsics_path}: no intrinsics for {scene} ({where})")
            K = np.asarray(intrinsics[scene], dtype=np.float64)
            if K.size != 9:
                raise ConverterError(f"{intrinsics_path}: {scene}: expected 9 values, got {K.size}")
            return K.reshape(3, 3), LOFTR_SIZE
        raw = root / scene / "intrinsic" / "intrinsic_color.txt"
        if not raw.is_file():
            raise ConverterError(
                f"no intrinsics for {scene}: neither {intrinsics_path} nor {raw} "
                "exists; pass --intrinsics"
            )
        values = [parse_floats(line.split(), at(raw, n)) for n, line in data_lines(raw)]
        matrix = np.array(values) if values and all(len(v) == 4 for v in values) else None
        if matrix is None or matrix.shape != (4, 4):
            raise ConverterError(f"{raw}: expected a 4x4 matrix")
        return matrix[:3, :3], None

    use_pose_files = all(
        (root / scene / "pose" / f"{f}.txt").is_file()
        for _, scene, f0, f1 in rows
        for f in (f0, f1)
    )
    rel_pose = data.get("rel_pose")
    if not use_pose_files and rel_pose is None:
        missing = next(
            root / scene / "pose" / f"{f}.txt"
            for _, scene, f0, f1 in rows
            for f in (f0, f1)
            if not (root / scene / "pose" / f"{f}.txt").is_file()
        )
        raise ConverterError(f"pose file not found: {missing} (and {path} has no 'rel_pose')")
    if rel_pose is not None and len(rel_pose) != len(rows):
        raise ConverterError(f"{path}: 'rel_pose' has {len(rel_pose)} rows for {len(rows)} names")

    pose_cache: dict[Path, np.ndarray] = {}

    def world_from_cam(scene: str, frame: str) -> np.ndarray:
        """The camera-to-world pose of a frame, read once."""
        pose_path = root / scene / "pose" / f"{frame}.txt"
        if pose_path not in pose_cache:
            values = [
                parse_floats(line.split(), at(pose_path, n)) for n, line in data_lines(pose_path)
            ]
            if len(values) != 4 or any(len(v) != 4 for v in values):
                raise ConverterError(f"{pose_path}: expected a 4x4 camera-to-world matrix")
            pose_cache[pose_path] = rigid_matrix(
                np.array(values), str(pose_path), "camera-to-world pose"
            )
        return pose_cache[pose_path]

    drafts = []
    for index, (where, scene, frame0, frame1) in enumerate(rows):
        K, K_size = camera(scene, where)
        if use_pose_files:
            T = relative_from_world_from_cam(
                world_from_cam(scene, frame0), world_from_cam(scene, frame1)
            )
        else:
            assert rel_pose is not None
            T = rigid_matrix(rel_pose[index], f"{path}: rel_pose[{index}]", "rel_pose")
        images = []
        for frame in (frame0, frame1):
            images.append(
                SourceImage(
                    root / scene / "color" / f"{frame}.jpg",
                    f"{scene}/{frame}.jpg",
                    K,
                    K_size=K_size,
                    size=options.size,
                    origin=where,
                )
            )
        drafts.append(
            PairDraft(
                pair_id=f"{scene}_{frame0}_{frame1}",
                scene=scene,
                image0=images[0],
                image1=images[1],
                T_0to1=T,
                source=f"ScanNet-1500 (LoFTR {path.name})",
                origin=where,
            )
        )
    notes = [
        f"Pairs from LoFTR's {path.name}; images from {root}.",
        (
            "Poses: camera-to-world <scene>/pose/<frame>.txt, T_0to1 = inv(T_w_c1) @ T_w_c0."
            if use_pose_files
            else f"Poses: 'rel_pose' of {path.name} (pose files absent)."
        ),
        (
            f"Intrinsics: {intrinsics_path} (for 640x480), scaled to the stored size."
            if intrinsics is not None
            else "Intrinsics: <scene>/intrinsic/intrinsic_color.txt (for the files as stored)."
        ),
    ]
    return drafts, notes


def convert(
    src: Path,
    out: Path,
    options: ScanNetOptions | None = None,
    common: CommonOptions | None = None,
    command: str | None = None,
) -> ConversionResult:
    """Convert ScanNet-1500 (either distribution) into a data-set folder at ``out``."""
    options = options or ScanNetOptions()
    kind, path = _locate(Path(src))
    collect = collect_loftr if kind == "loftr" else collect_superglue
    drafts, notes = collect(path, options)
    size = (
        "stored as given"
        if options.size is None
        else f"stored at {options.size[0]}x{options.size[1]}"
    )
    info = SourceInfo(
        format=NAME,
        title=TITLE,
        src=Path(src).absolute(),
        converter=__name__,
        ground_truth=(
            "ScanNet camera poses (BundleFusion RGB-D reconstruction). Translation in metres."
        ),
        licence=LICENCE,
        command=command,
        notes=(*notes, f"Images {size} (K scaled to match)."),
    )
    return write_dataset(drafts, Path(out), common or CommonOptions(), info)


def _size_arg(text: str) -> tuple[int, int] | str:
    if text.strip().lower() == "native":
        return "native"
    parts = re.split(r"[x,\s]+", text.strip().lower())
    try:
        width, height = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTH,HEIGHT or 'native', got {text!r}"
        ) from None
    if width < 1 or height < 1:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return width, height


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ScanNet-1500 options of ``poseagent data convert scannet1500``."""
    parser.add_argument(
        "--images",
        type=Path,
        default=None,
        metavar="DIR",
        help="root of the image paths (default: the pairs file's folder, or for "
        "test.npz the folder holding the scene folders)",
    )
    parser.add_argument(
        "--intrinsics",
        type=Path,
        default=None,
        metavar="NPZ",
        help="LoFTR intrinsics.npz (default: next to test.npz)",
    )
    parser.add_argument(
        "--size",
        type=_size_arg,
        default=LOFTR_SIZE,
        metavar="W,H",
        help="stored image size, or 'native' (default 640,480)",
    )


def run_from_args(
    src: Path, out: Path, args: argparse.Namespace, common: CommonOptions, command: str | None
) -> ConversionResult:
    """``convert`` with the options parsed by :func:`add_arguments`."""
    size = None if args.size == "native" else args.size
    options = ScanNetOptions(images=args.images, intrinsics=args.intrinsics, size=size)
    return convert(src, out, options, common, command)
