"""Machinery every data-set converter shares: errors, pair drafts, image staging, writing.

A converter reads its source format into :class:`PairDraft` objects (two source images with the
intrinsics they come with, the ground truth ``T_0to1 = cam1_from_cam0``); :func:`write_dataset`
then does everything that is the same for all formats: the rotation filter, the deterministic
order and cap, copying (or hard-linking, resizing, undistorting) the images into ``OUT/images/``,
writing ``pairs.jsonl`` and ``SOURCE.md``, and re-loading the result with
:func:`tools.core.dataset.load_dataset` so a converter can never leave a folder the rest of the
project cannot read.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from pydantic import ValidationError

from tools.core.argtypes import non_negative_float, positive_int
from tools.core.dataset import PAIRS_FILE, DatasetFormatError, load_dataset, write_pairs
from tools.core.pair import ImagePair
from tools.core.pose import RelativePose, is_rotation, scale_intrinsics

ImageMode = Literal["copy", "hardlink"]
IMAGE_MODES: tuple[ImageMode, ...] = ("copy", "hardlink")
SOURCE_FILE = "SOURCE.md"
IMAGES_DIR = "images"
JPEG_QUALITY = 95
# A resized or rescaled image whose aspect ratio changes by more than this is almost surely the
# wrong file (or K for another camera), not a legitimate resize, so it is refused.
MAX_ASPECT_CHANGE = 0.05
# Rotation blocks read from text files carry 5-6 decimals; the loader accepts 1e-3, so anything
# worse is a broken file, not rounding.
ROTATION_TOLERANCE = 1e-3


class ConverterError(ValueError):
    """The source data cannot be converted. The message names the file (and line) at fault."""


# ---------------------------------------------------------------------------------------------
# Parsing helpers that keep the file and line in every message.


def at(path: Path, line: int | None = None) -> str:
    """``path:line`` (or just ``path``) for error messages."""
    return f"{path}:{line}" if line is not None else str(path)


def require_file(path: Path, what: str) -> Path:
    """``path`` if it is a file, else a :class:`ConverterError` saying what was expected."""
    if not path.is_file():
        raise ConverterError(f"{what} not found: {path}")
    return path


def require_dir(path: Path, what: str) -> Path:
    """``path`` if it is a folder, else a :class:`ConverterError` saying what was expected."""
    if not path.is_dir():
        raise ConverterError(f"{what} not found (expected a folder): {path}")
    return path


def data_lines(path: Path, comment: str = "#") -> list[tuple[int, str]]:
    """The non-blank, non-comment lines of a text file as ``(line number, stripped text)``."""
    require_file(path, "file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ConverterError(f"{path}: not a UTF-8 text file ({e.reason})") from e
    lines = []
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if stripped and not stripped.startswith(comment):
            lines.append((number, stripped))
    return lines


def parse_floats(tokens: Sequence[str], where: str, what: str = "value") -> np.ndarray:
    """Tokens as float64, or a :class:`ConverterError` naming ``where`` and the bad token."""
    values = np.empty(len(tokens), dtype=np.float64)
    for index, token in enumerate(tokens):
        try:
            values[index] = float(token)
        except ValueError:
            raise ConverterError(f"{where}: {what}: not a number: {token!r}") from None
    return values


def expect_tokens(tokens: Sequence[str], count: int, where: str, layout: str) -> None:
    """Raise unless there are exactly ``count`` tokens; ``layout`` describes the expected line."""
    if len(tokens) != count:
        raise ConverterError(f"{where}: expected {count} values ({layout}), got {len(tokens)}")


# ---------------------------------------------------------------------------------------------
# Rigid transforms.


def rigid_matrix(value: Any, where: str, what: str = "pose") -> np.ndarray:
    """A 3×4 or 4×4 rigid transform as a validated 4×4 float64 matrix."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ConverterError(f"{where}: {what}: not a numeric matrix ({e})") from e
    if array.shape == (12,):
        array = array.reshape(3, 4)
    elif array.shape == (16,):
        array = array.reshape(4, 4)
    if array.shape not in ((3, 4), (4, 4)):
        raise ConverterError(f"{where}: {what}: expected a 3x4 or 4x4 matrix, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ConverterError(f"{where}: {what}: has non-finite entries (an invalid pose)")
    T = np.eye(4)
    T[: array.shape[0]] = array
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        raise ConverterError(f"{where}: {what}: last row is {T[3].tolist()}, not [0, 0, 0, 1]")
    if not is_rotation(T[:3, :3], tol=ROTATION_TOLERANCE):
        raise ConverterError(
            f"{where}: {what}: rotation block is not orthonormal with det +1 "
            f"(det={np.linalg.det(T[:3, :3]):.6f})"
        )
    return T


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4×4 transform via ``[Rᵀ | -Rᵀt]`` (exact, unlike a general inverse)."""
    R, t = T[:3, :3], T[:3, 3]
    inverse = np.eye(4)
    inverse[:3, :3] = R.T
    inverse[:3, 3] = -R.T @ t
    return inverse


def relative_from_world_from_cam(
    world_from_cam0: np.ndarray, world_from_cam1: np.ndarray
) -> np.ndarray:
    """``cam1_from_cam0 = inv(T_w_c1) @ T_w_c0`` for camera-to-world poses (TUM, KITTI, ScanNet)."""
    return invert_rigid(world_from_cam1) @ world_from_cam0


def relative_from_cam_from_world(
    cam0_from_world: np.ndarray, cam1_from_world: np.ndarray
) -> np.ndarray:
    """``cam1_from_cam0 = T_c1_w @ inv(T_c0_w)`` for world-to-camera poses (MegaDepth, COLMAP)."""
    return cam1_from_world @ invert_rigid(cam0_from_world)


def rotation_angle_deg(T: np.ndarray) -> float:
    """Angle of the rotation block of ``T`` in degrees."""
    cosine = (np.trace(T[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0))))


def pinhole_matrix(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """The 3×3 pinhole matrix of ``fx, fy, cx, cy``."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def frame_pairs(count: int, gaps: Sequence[int], stride: int) -> list[tuple[int, int]]:
    """Index pairs ``(i, i + g)`` for anchors ``i = 0, stride, 2·stride, ...`` and gaps ``g``."""
    pairs = []
    for i in range(0, count, stride):
        for gap in sorted(set(gaps)):
            if i + gap < count:
                pairs.append((i, i + gap))
    return pairs


# ---------------------------------------------------------------------------------------------
# What a converter produces.


@dataclass(frozen=True, eq=False)
class SourceImage:
    """One source image and how it is to be stored.

    ``K`` is given for an image of ``K_size = (width, height)`` (``None``: the file's own size).
    ``size`` resizes the stored copy to exactly ``(width, height)``; ``long_side`` shrinks it so its
    longer side is at most that many pixels; ``distortion`` (OpenCV ``k1 k2 p1 p2 [k3]``) is removed
    with ``cv2.undistort`` keeping ``K``. The stored K is always for the stored file.
    """

    path: Path
    name: str
    K: np.ndarray
    K_size: tuple[int, int] | None = None
    size: tuple[int, int] | None = None
    long_side: int | None = None
    distortion: tuple[float, ...] | None = None
    origin: str = ""

    def signature(self) -> tuple[Any, ...]:
        """Everything that determines the stored file and K (two drafts may share an image)."""
        K = tuple(round(float(v), 9) for v in np.asarray(self.K, dtype=np.float64).ravel())
        return (
            str(self.path.resolve()),
            K,
            self.K_size,
            self.size,
            self.long_side,
            self.distortion,
        )


@dataclass(frozen=True, eq=False)
class PairDraft:
    """A pair before selection and image staging; ``T_0to1`` is the 4×4 ``cam1_from_cam0``."""

    pair_id: str
    scene: str
    image0: SourceImage
    image1: SourceImage
    T_0to1: np.ndarray
    source: str
    origin: str = ""


@dataclass(frozen=True)
class CommonOptions:
    """Options every format accepts (selection, image handling, output folder)."""

    image_mode: ImageMode = "copy"
    min_rotation: float = 0.0
    max_rotation: float = 180.0
    max_pairs: int | None = None
    seed: int = 0
    overwrite: bool = False

    def validate(self) -> None:
        """Raise :class:`ConverterError` on an impossible combination."""
        if self.image_mode not in IMAGE_MODES:
            raise ConverterError(
                f"image mode must be one of {IMAGE_MODES}, got {self.image_mode!r}"
            )
        if not 0.0 <= self.min_rotation <= self.max_rotation <= 180.0:
            raise ConverterError(
                "rotation range must satisfy 0 <= min <= max <= 180 degrees, got "
                f"[{self.min_rotation}, {self.max_rotation}]"
            )
        if self.max_pairs is not None and self.max_pairs < 1:
            raise ConverterError(f"max_pairs must be >= 1, got {self.max_pairs}")


@dataclass(frozen=True)
class SourceInfo:
    """What ``SOURCE.md`` says about a conversion."""

    format: str
    title: str
    src: Path
    converter: str
    ground_truth: str
    licence: str
    command: str | None = None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class ConversionResult:
    """Summary of one conversion."""

    out: Path
    format: str
    pairs: int
    images: int
    scenes: tuple[str, ...]
    candidates: int
    notes: tuple[str, ...] = field(default_factory=tuple)


# ---------------------------------------------------------------------------------------------
# Image staging.


def _safe_relative(name: str, where: str) -> str:
    """``name`` as a clean relative POSIX path, refusing anything that could escape ``images/``."""
    cleaned = name.replace("\\", "/").strip("/")
    parts = [part for part in cleaned.split("/") if part not in ("", ".")]
    if not parts or any(part == ".." for part in parts):
        raise ConverterError(f"{where}: image name {name!r} is not a safe relative path")
    return "/".join(parts)


def _target_size(width: int, height: int, image: SourceImage) -> tuple[int, int]:
    """The stored ``(width, height)`` of an image that is ``width×height`` on disk."""
    if image.size is not None:
        return image.size
    if image.long_side is not None and max(width, height) > image.long_side:
        factor = image.long_side / max(width, height)
        return max(1, round(width * factor)), max(1, round(height * factor))
    return width, height


class ImageStore:
    """Stages source images under ``root/images/`` and returns the K of each stored file.

    Unchanged images are copied byte for byte (or hard-linked); resized or undistorted ones are
    re-encoded (PNG lossless, JPEG quality 95). Images are read with ``IMREAD_UNCHANGED``, the
    same flag the project's loader uses, so EXIF orientation never silently rotates pixels.
    """

    def __init__(self, root: Path, mode: ImageMode) -> None:
        self.root = root
        self.mode = mode
        self._stored: dict[str, tuple[tuple[Any, ...], Path, np.ndarray]] = {}
        self.link_fallbacks = 0
        self.reencoded = 0

    def __len__(self) -> int:
        return len(self._stored)

    def add(self, image: SourceImage) -> tuple[Path, np.ndarray]:
        """Store ``image`` (once per name) and return ``(stored path, K for the stored file)``."""
        where = image.origin or str(image.path)
        name = _safe_relative(image.name, where)
        signature = image.signature()
        if name in self._stored:
            previous, path, K = self._stored[name]
            if previous != signature:
                raise ConverterError(
                    f"{where}: two different source images would both be stored as "
                    f"{IMAGES_DIR}/{name} ({previous[0]} and {signature[0]})"
                )
            return path, K
        if not image.path.is_file():
            suffix = f" (referenced at {image.origin})" if image.origin else ""
            raise ConverterError(f"image file not found: {image.path}{suffix}")
        target = self.root / IMAGES_DIR / name
        target.parent.mkdir(parents=True, exist_ok=True)
        K = self._materialize(image, target)
        self._stored[name] = (signature, target, K)
        return target, K

    def _materialize(self, image: SourceImage, target: Path) -> np.ndarray:
        """Write ``image`` to ``target`` (copy, link or re-encode); return its K."""
        K = np.asarray(image.K, dtype=np.float64)
        needs_pixels = (
            image.K_size is not None
            or image.size is not None
            or image.long_side is not None
            or image.distortion is not None
        )
        if not needs_pixels:
            self._transfer(image.path, target)
            return K
        pixels = cv2.imread(str(image.path), cv2.IMREAD_UNCHANGED)
        if pixels is None:
            raise ConverterError(f"cannot decode image file: {image.path}")
        height, width = pixels.shape[:2]
        ref_w, ref_h = image.K_size if image.K_size is not None else (width, height)
        if (ref_w, ref_h) != (width, height):
            _check_aspect((width, height), (ref_w, ref_h), image, "the size its intrinsics are for")
            K = scale_intrinsics(K, width / ref_w, height / ref_h)
        changed = False
        if image.distortion is not None and any(image.distortion):
            pixels = cv2.undistort(
                pixels, K, np.asarray(image.distortion, dtype=np.float64), None, K
            )
            changed = True
        out_w, out_h = _target_size(width, height, image)
        if (out_w, out_h) != (width, height):
            _check_aspect((width, height), (out_w, out_h), image, "the requested size")
            shrinking = out_w * out_h < width * height
            pixels = cv2.resize(
                pixels,
                (out_w, out_h),
                interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR,
            )
            K = scale_intrinsics(K, out_w / width, out_h / height)
            changed = True
        if changed:
            self._encode(pixels, target)
        else:
            self._transfer(image.path, target)
        return K

    def _transfer(self, source: Path, target: Path) -> None:
        if self.mode == "hardlink":
            try:
                os.link(source, target)
                return
            except OSError:
                # Another file system, or links not permitted: a copy is the same data set.
                self.link_fallbacks += 1
        shutil.copyfile(source, target)

    def _encode(self, pixels: np.ndarray, target: Path) -> None:
        params: list[int] = []
        if target.suffix.lower() in (".jpg", ".jpeg"):
            params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
        if not cv2.imwrite(str(target), pixels, params):
            raise ConverterError(f"cannot write image file: {target}")
        self.reencoded += 1


def _check_aspect(
    actual: tuple[int, int], other: tuple[int, int], image: SourceImage, what: str
) -> None:
    """Refuse a rescale that changes the aspect ratio by more than ``MAX_ASPECT_CHANGE``."""
    change = abs((other[0] / actual[0]) / (other[1] / actual[1]) - 1.0)
    if change > MAX_ASPECT_CHANGE:
        where = image.origin or str(image.path)
        raise ConverterError(
            f"{where}: {image.path} is {actual[0]}x{actual[1]} but {what} is "
            f"{other[0]}x{other[1]}, a different aspect ratio (wrong image folder or size?)"
        )


# ---------------------------------------------------------------------------------------------
# Selection and writing.


def natural_key(text: str) -> tuple[Any, ...]:
    """Sort key that orders embedded numbers numerically (``frame2`` before ``frame10``)."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", text))


def _same_draft(a: PairDraft, b: PairDraft) -> bool:
    return (
        a.image0.signature() == b.image0.signature()
        and a.image1.signature() == b.image1.signature()
        and np.allclose(a.T_0to1, b.T_0to1, atol=1e-9)
    )


def select_drafts(
    drafts: Iterable[PairDraft], common: CommonOptions
) -> tuple[list[PairDraft], int]:
    """Deduplicate, filter by rotation, sort deterministically and cap.

    Returns ``(selected, number of distinct candidates)``. Two drafts with the same id must
    describe the same pair (benchmarks list a pair once per overlap bin); otherwise it is an error.
    """
    unique: dict[str, PairDraft] = {}
    for draft in drafts:
        previous = unique.get(draft.pair_id)
        if previous is None:
            unique[draft.pair_id] = draft
        elif not _same_draft(previous, draft):
            raise ConverterError(
                f"pair id {draft.pair_id!r} occurs twice with different images or poses "
                f"({previous.origin or '?'} and {draft.origin or '?'})"
            )
    candidates = len(unique)
    selected = [
        draft
        for draft in unique.values()
        if common.min_rotation <= rotation_angle_deg(draft.T_0to1) <= common.max_rotation
    ]
    selected.sort(key=lambda d: (d.scene, natural_key(d.pair_id)))
    if common.max_pairs is not None and len(selected) > common.max_pairs:
        rng = np.random.default_rng(common.seed)
        keep = np.sort(rng.choice(len(selected), size=common.max_pairs, replace=False))
        selected = [selected[int(i)] for i in keep]
    return selected, candidates


def _prepare_output(out: Path, overwrite: bool) -> None:
    """Refuse to write over anything that is not an earlier converter output (or empty)."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ConverterError(f"output path exists and is not a folder: {out}")
    entries = sorted(p.name for p in out.iterdir())
    if not entries:
        return
    if not overwrite:
        raise ConverterError(
            f"output folder is not empty: {out} (pass --overwrite to replace a "
            "data set written earlier)"
        )
    ours = {PAIRS_FILE, SOURCE_FILE, IMAGES_DIR}
    if PAIRS_FILE not in entries or not set(entries) <= ours:
        raise ConverterError(
            f"refusing to overwrite {out}: it holds {entries}, not only a data set "
            f"({sorted(ours)}) written by a converter"
        )


def _source_markdown(
    info: SourceInfo, result: ConversionResult, store: ImageStore, common: CommonOptions
) -> str:
    """The text of ``SOURCE.md`` (no timestamps, so reruns write identical files)."""
    scenes = ", ".join(result.scenes)
    command = info.command or f"(Python call: {info.converter})"
    images = {
        "copy": "copied byte for byte",
        "hardlink": "hard-linked to the source files",
    }[common.image_mode]
    if store.reencoded:
        images += f"; {store.reencoded} re-encoded because they were resized or undistorted"
    if store.link_fallbacks:
        images += f"; {store.link_fallbacks} copied because hard-linking failed"
    selection = (
        f"GT rotation in [{common.min_rotation:g}, {common.max_rotation:g}] deg; "
        f"{result.pairs} of {result.candidates} candidate pairs kept"
    )
    if common.max_pairs is not None:
        selection += f" (at most {common.max_pairs}, seeded sample with seed {common.seed})"
    lines = [
        f"# {result.out.name} — converted from {info.title}",
        "",
        f"- **Converter:** `{info.converter}` (format `{info.format}`)",
        f"- **Source:** `{info.src}`",
        f"- **Command:** `{command}`",
        f"- **Pairs / images / scenes:** {result.pairs} pairs over {result.images} images; "
        f"{len(result.scenes)} scene(s): {scenes}",
        f"- **Selection:** {selection}",
        f"- **Images:** {images}; paths in `pairs.jsonl` are relative to this folder",
        f"- **Ground truth:** {info.ground_truth} `T_0to1` is the 4x4 `cam1_from_cam0` "
        "(x1 = R x0 + t); K is for the stored image files.",
        f"- **Licence:** {info.licence}",
        "- **Convention check:** not run at conversion time (there is no estimator here); the "
        "converter's tests check `cam1_from_cam0` against synthetic scenes with known poses. "
        "Before trusting a new source, compare a classical estimator's error under T_0to1 and "
        "under its inverse.",
    ]
    lines += [f"- {note}" for note in info.notes]
    return "\n".join(lines) + "\n"


def write_dataset(
    drafts: Iterable[PairDraft], out: Path, common: CommonOptions, info: SourceInfo
) -> ConversionResult:
    """Select, stage and write a data-set folder; return what was written.

    Everything is written into a sibling staging folder first and renamed at the end, so a failed
    conversion never leaves a half-written data set at ``out``.
    """
    common.validate()
    out = Path(out).absolute()
    selected, candidates = select_drafts(drafts, common)
    if not selected:
        raise ConverterError(
            f"no pairs to write: {candidates} candidate pairs, none with GT rotation in "
            f"[{common.min_rotation:g}, {common.max_rotation:g}] deg"
        )
    _prepare_output(out, common.overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.parent / f".{out.name}.partial-{os.getpid()}"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    try:
        store = ImageStore(staging, common.image_mode)
        pairs = [_build_pair(draft, store) for draft in selected]
        write_pairs(pairs, staging)
        scenes = tuple(sorted({pair.scene for pair in pairs}))
        result = ConversionResult(
            out=out,
            format=info.format,
            pairs=len(pairs),
            images=len(store),
            scenes=scenes,
            candidates=candidates,
            notes=info.notes,
        )
        (staging / SOURCE_FILE).write_text(
            _source_markdown(info, result, store, common), encoding="utf-8"
        )
        try:
            load_dataset(staging)
        except DatasetFormatError as e:  # pragma: no cover - a converter bug, not user input
            raise ConverterError(f"the converted folder does not load: {e}") from e
        if out.exists():
            shutil.rmtree(out)
        staging.rename(out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return result


def _build_pair(draft: PairDraft, store: ImageStore) -> ImagePair:
    """Stage a draft's images and build the validated :class:`ImagePair`."""
    path0, K0 = store.add(draft.image0)
    path1, K1 = store.add(draft.image1)
    where = draft.origin or draft.pair_id
    try:
        return ImagePair(
            pair_id=draft.pair_id,
            scene=draft.scene,
            image0=path0,
            image1=path1,
            K0=K0.tolist(),
            K1=K1.tolist(),
            cam1_from_cam0=RelativePose.from_matrix(draft.T_0to1),
            source=draft.source,
        )
    except (ValidationError, ValueError) as e:
        message = e.errors()[0]["msg"] if isinstance(e, ValidationError) else str(e)
        raise ConverterError(f"{where}: pair {draft.pair_id!r}: {message}") from e


# ---------------------------------------------------------------------------------------------
# Command-line argument types and the options every format shares.


def _numbers(text: str, cast: Callable[[str], Any], what: str) -> tuple[Any, ...]:
    tokens = [t for t in re.split(r"[,\s]+", text.strip()) if t]
    try:
        return tuple(cast(t) for t in tokens)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {what} separated by commas, got {text!r}"
        ) from None


def int_list(text: str) -> tuple[int, ...]:
    """``"1,2,4"`` → ``(1, 2, 4)``; every value must be a positive integer."""
    values = _numbers(text, int, "integers")
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive integers, got {text!r}")
    return values


def float_list(text: str) -> tuple[float, ...]:
    """``"0.1,0.2"`` → ``(0.1, 0.2)``."""
    values = _numbers(text, float, "numbers")
    if not values or not all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return values


def intrinsics_arg(text: str) -> tuple[float, ...]:
    """``fx,fy,cx,cy`` or nine numbers (row-major 3×3), kept as given so it prints back the same."""
    values = float_list(text)
    if len(values) not in (4, 9):
        raise argparse.ArgumentTypeError(
            f"expected 4 values (fx,fy,cx,cy) or 9 (row-major 3x3), got {len(values)}"
        )
    return values


def intrinsics_matrix(values: Sequence[float]) -> np.ndarray:
    """K from 4 (``fx, fy, cx, cy``) or 9 values; focal lengths must be positive."""
    if len(values) == 4:
        K = pinhole_matrix(*values)
    elif len(values) == 9:
        K = np.asarray(values, dtype=np.float64).reshape(3, 3)
    else:
        raise ConverterError(f"intrinsics need 4 or 9 values, got {len(values)}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0, 0, 1]):
        raise ConverterError(f"invalid intrinsics {K.tolist()}: need fx, fy > 0, last row 0 0 1")
    return K


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """The selection/output options of :class:`CommonOptions`, identical for every format."""
    group = parser.add_argument_group("selection and output (all formats)")
    group.add_argument(
        "--min-rotation",
        type=non_negative_float,
        default=0.0,
        metavar="DEG",
        help="keep pairs whose GT rotation is at least this (default 0)",
    )
    group.add_argument(
        "--max-rotation",
        type=non_negative_float,
        default=180.0,
        metavar="DEG",
        help="keep pairs whose GT rotation is at most this (default 180)",
    )
    group.add_argument(
        "--max-pairs",
        type=positive_int,
        default=None,
        metavar="N",
        help="keep a seeded random sample of at most N pairs (default all)",
    )
    group.add_argument("--seed", type=int, default=0, help="seed of --max-pairs (default 0)")
    group.add_argument(
        "--image-mode",
        choices=IMAGE_MODES,
        default="copy",
        help="copy images, or hard-link them where they are stored unchanged (default copy)",
    )
    group.add_argument(
        "--overwrite",
        action="store_true",
        help="replace OUT if it holds a data set written earlier",
    )


def common_options_from_args(args: argparse.Namespace) -> CommonOptions:
    """:class:`CommonOptions` from the arguments added by :func:`add_common_arguments`."""
    return CommonOptions(
        image_mode=args.image_mode,
        min_rotation=args.min_rotation,
        max_rotation=args.max_rotation,
        max_pairs=args.max_pairs,
        seed=args.seed,
        overwrite=args.overwrite,
    )
