"""The one list of data-set formats ``poseagent data convert`` understands.

Each entry ties a format name to its module's argument parser and converter, so adding a format
is one module plus one line here; the CLI builds its choices and per-format options from
:data:`FORMATS`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from tools.converters import colmap, kitti, megadepth1500, scannet1500, tum
from tools.converters.common import CommonOptions, ConversionResult, ConverterError

RunFromArgs = Callable[
    [Path, Path, argparse.Namespace, CommonOptions, str | None], ConversionResult
]


@dataclass(frozen=True)
class ConverterSpec:
    """A format: its name, a one-line summary, what SRC is, and its module's entry points."""

    name: str
    summary: str
    src_help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run_from_args: RunFromArgs
    doc: str


FORMATS: tuple[ConverterSpec, ...] = (
    ConverterSpec(
        tum.NAME,
        "TUM RGB-D sequence (rgb.txt + groundtruth.txt, interpolated GT)",
        "sequence folder holding rgb.txt and groundtruth.txt",
        tum.add_arguments,
        tum.run_from_args,
        tum.__doc__ or "",
    ),
    ConverterSpec(
        kitti.NAME,
        "KITTI odometry (sequences/NN + poses/NN.txt)",
        "data-set root holding sequences/ and poses/, or one sequences/NN folder",
        kitti.add_arguments,
        kitti.run_from_args,
        kitti.__doc__ or "",
    ),
    ConverterSpec(
        scannet1500.NAME,
        "ScanNet-1500 (SuperGlue pairs txt or LoFTR test.npz)",
        "scannet_test_pairs_with_gt.txt, test.npz, or a folder holding one",
        scannet1500.add_arguments,
        scannet1500.run_from_args,
        scannet1500.__doc__ or "",
    ),
    ConverterSpec(
        megadepth1500.NAME,
        "MegaDepth-1500 (LoFTR scene-info .npz files)",
        "a scene-info .npz file or a folder of them",
        megadepth1500.add_arguments,
        megadepth1500.run_from_args,
        megadepth1500.__doc__ or "",
    ),
    ConverterSpec(
        colmap.NAME,
        "COLMAP sparse model (.txt or .bin), pairs by co-visibility",
        "model folder holding cameras/images/points3D (.txt or .bin)",
        colmap.add_arguments,
        colmap.run_from_args,
        colmap.__doc__ or "",
    ),
)


def format_names() -> list[str]:
    """The format names, in registry order."""
    return [spec.name for spec in FORMATS]


def get_format(name: str) -> ConverterSpec:
    """The spec of format ``name``; unknown names raise :class:`ConverterError` listing all."""
    for spec in FORMATS:
        if spec.name == name:
            return spec
    raise ConverterError(f"unknown data-set format {name!r}; known: {', '.join(format_names())}")
