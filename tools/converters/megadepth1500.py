"""MegaDepth-1500 as in the LoFTR/LightGlue evaluations (scene-info ``.npz`` files) → pairs.

Each scene-info file (LoFTR's ``megadepth_test_1500_scene_info/0015_0.1_0.3.npz`` and the like)
holds per-image arrays ``image_paths`` (relative to the MegaDepth root), ``intrinsics`` (3×3,
for the image files as stored) and ``poses`` (4×4 world→camera, i.e. ``cam_from_world``), and
``pair_infos`` rows ``((i, j), overlap, central_matches)``. ``T_0to1 = T_c1_w @ inv(T_c0_w)``,
LoFTR's ``T1 @ inv(T0)``. Translation is in the (arbitrary) units of each scene's SfM model.

The files hold object arrays, so they are read with ``allow_pickle=True``: only convert
scene-info files from a source you trust (unpickling can run code).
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
    relative_from_cam_from_world,
    require_file,
    rigid_matrix,
    write_dataset,
)
from tools.core.argtypes import positive_int

NAME = "megadepth1500"
TITLE = "MegaDepth-1500 (LoFTR scene-info .npz)"
LICENCE = (
    "MegaDepth (Li & Snavely, CVPR 2018); the images are Internet photos under their "
    "photographers' licences — see the MegaDepth terms. Research use."
)
REQUIRED_KEYS = ("image_paths", "intrinsics", "poses", "pair_infos")


@dataclass(frozen=True)
class MegaDepthOptions:
    """``images``: the MegaDepth root the ``image_paths`` are relative to; ``long_side``: shrink."""

    images: Path | None = None
    long_side: int | None = None


def scene_info_files(src: Path) -> list[Path]:
    """The scene-info files: ``src`` itself, or every ``*.npz`` in the folder ``src`` (sorted)."""
    if src.is_file():
        return [src]
    if src.is_dir():
        files = sorted(src.glob("*.npz"))
        if not files:
            raise ConverterError(f"{src}: no scene-info .npz files in this folder")
        return files
    raise ConverterError(f"MegaDepth scene-info file or folder not found: {src}")


def scene_of(path: Path) -> str:
    """``0015_0.1_0.3.npz`` → ``0015`` (the overlap bins of one scene are one scene)."""
    match = re.match(r"(\d+)", path.stem)
    return match.group(1) if match else path.stem


def _load(path: Path) -> dict[str, Any]:
    """The required arrays of a scene-info file (refusing anything that is not an npz)."""
    require_file(path, "scene-info file")
    with path.open("rb") as handle:
        # np.load with allow_pickle would unpickle a non-npz file outright: only open zip files.
        if handle.read(4) != b"PK\x03\x04":
            raise ConverterError(f"{path}: not an .npz file")
    try:
        with np.load(path, allow_pickle=True) as data:
            keys = list(data.files)
            arrays = {key: data[key] for key in REQUIRED_KEYS if key in keys}
    except (OSError, ValueError, EOFError) as e:
        raise ConverterError(f"{path}: cannot read the scene-info file ({e})") from e
    missing = [key for key in REQUIRED_KEYS if key not in arrays]
    if missing:
        raise ConverterError(f"{path}: missing arrays {missing} (has {sorted(keys)})")
    return arrays


def _pair_indices(entry: Any, where: str, count: int) -> tuple[int, int]:
    """``(i, j)`` from a ``pair_infos`` row ``((i, j), overlap, central_matches)``."""
    try:
        first = entry[0]
        i, j = (int(first[0]), int(first[1])) if np.ndim(first) else (int(entry[0]), int(entry[1]))
    except (TypeError, ValueError, IndexError):
        raise ConverterError(
            f"{where}: expected ((i, j), overlap, central_matches), got {entry!r}"
        ) from None
    for index in (i, j):
        if not 0 <= index < count:
            raise ConverterError(f"{where}: image index {index} out of range (0..{count - 1})")
    return i, j


def _image_root(files: list[Path], first_image: str, options: MegaDepthOptions) -> Path:
    if options.images is not None:
        return options.images
    tried = [files[0].parent, files[0].parent.parent]
    for candidate in tried:
        if (candidate / first_image).is_file():
            return candidate
    raise ConverterError(
        f"cannot find {first_image} under {[str(p) for p in tried]}; pass "
        "--images DIR (the MegaDepth root that image_paths are relative to)"
    )


@dataclass(frozen=True)
class _SceneInfo:
    """One loaded scene-info file."""

    path: Path
    scene: str
    image_paths: Any
    intrinsics: Any
    poses: Any
    pair_infos: Any

    def image(self, index: int, where: str, root: Path, long_side: int | None) -> SourceImage:
        """Image ``index`` as a :class:`SourceImage` under ``root``."""
        relative = self.image_paths[index]
        if relative is None or self.intrinsics[index] is None:
            raise ConverterError(f"{where}: image {index} has no path or intrinsics")
        K = np.asarray(self.intrinsics[index], dtype=np.float64)
        if K.size != 9:
            raise ConverterError(f"{self.path}: intrinsics[{index}]: expected 3x3, got {K.shape}")
        return SourceImage(
            root / str(relative),
            f"{self.scene}/{Path(str(relative)).name}",
            K.reshape(3, 3),
            long_side=long_side,
            origin=where,
        )

    def cam_from_world(self, index: int, where: str) -> np.ndarray:
        """The validated 4×4 world→camera pose of image ``index``."""
        if self.poses[index] is None:
            raise ConverterError(f"{where}: image {index} has no pose")
        return rigid_matrix(
            self.poses[index], f"{self.path}: poses[{index}]", "world-to-camera pose"
        )


def _read(path: Path) -> _SceneInfo:
    """Load one scene-info file and check its per-image arrays agree in length."""
    arrays = _load(path)
    image_paths, intrinsics, poses = arrays["image_paths"], arrays["intrinsics"], arrays["poses"]
    if not len(image_paths) == len(intrinsics) == len(poses):
        raise ConverterError(
            f"{path}: image_paths, intrinsics and poses differ in length "
            f"({len(image_paths)}, {len(intrinsics)}, {len(poses)})"
        )
    return _SceneInfo(path, scene_of(path), image_paths, intrinsics, poses, arrays["pair_infos"])


def collect(src: Path, options: MegaDepthOptions) -> tuple[list[PairDraft], list[str]]:
    """All pairs of the scene-info files, and notes for ``SOURCE.md``."""
    files = scene_info_files(Path(src))
    infos = [_read(path) for path in files]
    indexed = [
        (info, f"{info.path}: pair_infos[{k}]", entry)
        for info in infos
        for k, entry in enumerate(info.pair_infos)
    ]
    if not indexed:
        raise ConverterError(f"{src}: the scene-info files list no pairs")
    pairs = [
        (info, where, _pair_indices(entry, where, len(info.image_paths)))
        for info, where, entry in indexed
    ]
    first_info, _, (first, _) = pairs[0]
    root = _image_root(files, str(first_info.image_paths[first]), options)
    drafts = []
    for info, where, (i, j) in pairs:
        image0 = info.image(i, where, root, options.long_side)
        image1 = info.image(j, where, root, options.long_side)
        drafts.append(
            PairDraft(
                pair_id=f"{info.scene}_{Path(image0.name).stem}_{Path(image1.name).stem}",
                scene=info.scene,
                image0=image0,
                image1=image1,
                T_0to1=relative_from_cam_from_world(
                    info.cam_from_world(i, where), info.cam_from_world(j, where)
                ),
                source=f"MegaDepth-1500 scene {info.scene} ({info.path.name})",
                origin=where,
            )
        )
    resize = (
        "stored as given"
        if options.long_side is None
        else f"shrunk to a long side of at most {options.long_side} px"
    )
    notes = [
        f"Scene-info files: {', '.join(p.name for p in files)}; images from {root}, {resize} "
        "(K scaled to match)."
    ]
    return drafts, notes


def convert(
    src: Path,
    out: Path,
    options: MegaDepthOptions | None = None,
    common: CommonOptions | None = None,
    command: str | None = None,
) -> ConversionResult:
    """Convert MegaDepth-1500 scene-info files into a data-set folder at ``out``."""
    options = options or MegaDepthOptions()
    drafts, notes = collect(Path(src), options)
    info = SourceInfo(
        format=NAME,
        title=TITLE,
        src=Path(src).absolute(),
        converter=__name__,
        ground_truth=(
            "MegaDepth SfM (COLMAP) pseudo ground truth, poses = world->camera; "
            "T_0to1 = T_c1_w @ inv(T_c0_w). Translation in per-scene SfM units (only "
            "its direction is meaningful)."
        ),
        licence=LICENCE,
        command=command,
        notes=tuple(notes),
    )
    return write_dataset(drafts, Path(out), common or CommonOptions(), info)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The MegaDepth-1500 options of ``poseagent data convert megadepth1500``."""
    parser.add_argument(
        "--images",
        type=Path,
        default=None,
        metavar="DIR",
        help="MegaDepth root that image_paths are relative to (default: the "
        "scene-info folder or its parent, whichever holds the images)",
    )
    parser.add_argument(
        "--long-side",
        type=positive_int,
        default=None,
        metavar="PX",
        help="shrink images to at most this long side (default: keep)",
    )


def run_from_args(
    src: Path, out: Path, args: argparse.Namespace, common: CommonOptions, command: str | None
) -> ConversionResult:
    """``convert`` with the options parsed by :func:`add_arguments`."""
    return convert(
        src, out, MegaDepthOptions(images=args.images, long_side=args.long_side), common, command
    )
