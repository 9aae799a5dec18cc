"""A COLMAP sparse reconstruction (text or binary model) → pairs chosen by co-visibility.

The model folder holds ``cameras``, ``images`` and (optionally) ``points3D`` as ``.txt`` or
``.bin``. ``images`` stores ``cam_from_world`` as ``qw qx qy qz tx ty tz``; so
``T_0to1 = T_c1_w @ inv(T_c0_w)``. Two images form a candidate pair when they observe at least
``min_covisible`` common 3D points (optionally only points with a long enough track and a small
enough reprojection error, which needs ``points3D``); the shared rotation range then applies.

Only undistorted ``PINHOLE``/``SIMPLE_PINHOLE`` cameras are accepted: any other model is refused
with the camera id and model, and the advice to run ``colmap image_undistorter`` first (whose
output model and images are exactly what this converter wants). COLMAP puts the centre of the
top-left pixel at (0.5, 0.5) where OpenCV (and this project) put it at (0, 0), so the principal
point is shifted by −0.5 px. When the image files are smaller or larger than the camera says
(resized copies), K is scaled to the files.
"""

from __future__ import annotations

import argparse
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.spatial.transform import Rotation

from tools.converters.common import (
    CommonOptions,
    ConversionResult,
    ConverterError,
    PairDraft,
    SourceImage,
    SourceInfo,
    at,
    parse_floats,
    pinhole_matrix,
    relative_from_cam_from_world,
    require_dir,
    require_file,
    write_dataset,
)
from tools.core.argtypes import non_negative_float, positive_int

NAME = "colmap"
TITLE = "a COLMAP sparse reconstruction (cameras/images/points3D, .txt or .bin)"
LICENCE = "that of the source images (not known to the converter: fill it in)."
SUPPORTED_MODELS = ("SIMPLE_PINHOLE", "PINHOLE")
# COLMAP's camera model ids and parameter counts (src/colmap/sensor/models.h).
MODELS: dict[int, tuple[str, int]] = {
    0: ("SIMPLE_PINHOLE", 3),
    1: ("PINHOLE", 4),
    2: ("SIMPLE_RADIAL", 4),
    3: ("RADIAL", 5),
    4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8),
    6: ("FULL_OPENCV", 12),
    7: ("FOV", 5),
    8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5),
    10: ("THIN_PRISM_FISHEYE", 12),
    11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
}
PARAM_COUNTS = {name: count for name, count in MODELS.values()}


@dataclass(frozen=True)
class Camera:
    """A COLMAP camera: model name, size in pixels and parameters (COLMAP pixel convention)."""

    camera_id: int
    model: str
    width: int
    height: int
    params: tuple[float, ...]
    origin: str


@dataclass(frozen=True, eq=False)
class RegisteredImage:
    """A registered image: its ``cam_from_world`` and the 3D point ids it observes."""

    image_id: int
    name: str
    camera_id: int
    cam_from_world: np.ndarray
    point_ids: np.ndarray
    origin: str


@dataclass(frozen=True, eq=False)
class Points:
    """3D points: ids, track lengths and mean reprojection errors (parallel arrays)."""

    ids: np.ndarray
    track_lengths: np.ndarray
    errors: np.ndarray


@dataclass(frozen=True)
class Reconstruction:
    """A loaded sparse model."""

    cameras: dict[int, Camera]
    images: list[RegisteredImage]
    points: Points | None
    files: tuple[Path, ...]


@dataclass(frozen=True)
class ColmapOptions:
    """COLMAP-specific options."""

    images: Path | None = None
    min_covisible: int = 100
    min_track_length: int = 2
    max_point_error: float | None = None
    scene: str | None = None


def _pose(values: np.ndarray, where: str) -> np.ndarray:
    """4×4 ``cam_from_world`` from ``qw qx qy qz tx ty tz``."""
    quaternion = values[:4]
    norm = float(np.linalg.norm(quaternion))
    if not np.all(np.isfinite(values)) or not 0.5 < norm < 1.5:
        raise ConverterError(f"{where}: invalid pose (quaternion norm {norm:.3g}, expected ~1)")
    T = np.eye(4)
    # scipy wants scalar-last; COLMAP writes qw first.
    T[:3, :3] = Rotation.from_quat(np.roll(quaternion, -1)).as_matrix()
    T[:3, 3] = values[4:7]
    return T


def _camera(
    camera_id: int, model: str, width: int, height: int, params: tuple[float, ...], where: str
) -> Camera:
    """A validated :class:`Camera` (parameter count checked for known models)."""
    expected = PARAM_COUNTS.get(model)
    if expected is not None and len(params) != expected:
        raise ConverterError(
            f"{where}: camera {camera_id} ({model}) needs {expected} parameters, got {len(params)}"
        )
    if width < 1 or height < 1:
        raise ConverterError(f"{where}: camera {camera_id}: invalid size {width}x{height}")
    return Camera(camera_id, model, width, height, params, where)


# ----------------------------------------------------------------------------- text format


def _comment_free(path: Path) -> list[tuple[int, str]]:
    """All lines except comments, blanks included (an image with no points has a blank line)."""
    require_file(path, "COLMAP model file")
    return [
        (n, line.strip())
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1)
        if not line.lstrip().startswith("#")
    ]


def read_cameras_text(path: Path) -> dict[int, Camera]:
    """``cameras.txt``: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]``."""
    cameras = {}
    for number, line in _comment_free(path):
        if not line:
            continue
        where = at(path, number)
        tokens = line.split()
        if len(tokens) < 4:
            raise ConverterError(f"{where}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]")
        try:
            camera_id, width, height = int(tokens[0]), int(tokens[2]), int(tokens[3])
        except ValueError:
            raise ConverterError(f"{where}: CAMERA_ID, WIDTH and HEIGHT must be integers") from None
        params = tuple(float(v) for v in parse_floats(tokens[4:], where, "camera parameter"))
        cameras[camera_id] = _camera(camera_id, tokens[1], width, height, params, where)
    return cameras


def read_images_text(path: Path) -> list[RegisteredImage]:
    """``images.txt``: per image a pose line and a ``X Y POINT3D_ID ...`` line."""
    lines = _comment_free(path)
    images = []
    index = 0
    while index < len(lines):
        number, line = lines[index]
        index += 1
        if not line:
            continue
        where = at(path, number)
        tokens = line.split()
        if len(tokens) < 10:
            raise ConverterError(f"{where}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME")
        try:
            image_id, camera_id = int(tokens[0]), int(tokens[8])
        except ValueError:
            raise ConverterError(f"{where}: IMAGE_ID and CAMERA_ID must be integers") from None
        pose = _pose(parse_floats(tokens[1:8], where, "pose"), where)
        points_line = lines[index][1] if index < len(lines) else ""
        points_where = at(path, lines[index][0]) if index < len(lines) else where
        index += 1
        values = parse_floats(points_line.split(), points_where, "2D point")
        if values.size % 3:
            raise ConverterError(
                f"{points_where}: expected triples X Y POINT3D_ID, got {values.size} values"
            )
        ids = values[2::3].astype(np.int64)
        images.append(
            RegisteredImage(image_id, " ".join(tokens[9:]), camera_id, pose, ids[ids >= 0], where)
        )
    return images


def read_points_text(path: Path) -> Points:
    """``points3D.txt``: ``POINT3D_ID X Y Z R G B ERROR TRACK[] (IMAGE_ID, POINT2D_IDX)``."""
    ids, lengths, errors = [], [], []
    for number, line in _comment_free(path):
        if not line:
            continue
        where = at(path, number)
        tokens = line.split()
        if len(tokens) < 8 or (len(tokens) - 8) % 2:
            raise ConverterError(
                f"{where}: expected POINT3D_ID X Y Z R G B ERROR and (IMAGE_ID, POINT2D_IDX) pairs"
            )
        values = parse_floats(tokens[:8], where)
        ids.append(int(values[0]))
        errors.append(values[7])
        lengths.append((len(tokens) - 8) // 2)
    return Points(
        np.asarray(ids, dtype=np.int64),
        np.asarray(lengths, dtype=np.int64),
        np.asarray(errors, dtype=np.float64),
    )


# --------------------------------------------------------------------------- binary format


class _Reader:
    """Little-endian reads from a COLMAP ``.bin`` file with truncation errors naming the file."""

    def __init__(self, path: Path) -> None:
        self.path = require_file(path, "COLMAP model file")
        self.data = path.read_bytes()
        self.offset = 0

    def unpack(self, fmt: str) -> tuple[int | float, ...]:
        size = struct.calcsize("<" + fmt)
        if self.offset + size > len(self.data):
            raise ConverterError(
                f"{self.path}: truncated at byte {self.offset} (file has {len(self.data)} bytes)"
            )
        values = struct.unpack_from("<" + fmt, self.data, self.offset)
        self.offset += size
        return values

    def array(self, dtype: np.dtype, count: int) -> np.ndarray:
        size = dtype.itemsize * count
        if self.offset + size > len(self.data):
            raise ConverterError(f"{self.path}: truncated at byte {self.offset}")
        values = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.offset)
        self.offset += size
        return values

    def name(self) -> str:
        end = self.data.find(b"\x00", self.offset)
        if end < 0:
            raise ConverterError(f"{self.path}: truncated image name at byte {self.offset}")
        text = self.data[self.offset : end].decode("utf-8", errors="replace")
        self.offset = end + 1
        return text

    def finish(self) -> None:
        if self.offset != len(self.data):
            raise ConverterError(
                f"{self.path}: {len(self.data) - self.offset} unexpected bytes "
                "after the last record (not a COLMAP model of this layout?)"
            )


def read_cameras_binary(path: Path) -> dict[int, Camera]:
    """``cameras.bin``."""
    reader = _Reader(path)
    cameras = {}
    (count,) = reader.unpack("Q")
    for record in range(int(count)):
        camera_id, model_id, width, height = (int(v) for v in reader.unpack("iiQQ"))
        where = f"{path}: camera record {record}"
        if model_id not in MODELS:
            raise ConverterError(f"{where}: camera {camera_id} has unknown model id {model_id}")
        model, num_params = MODELS[model_id]
        params = tuple(float(v) for v in reader.unpack("d" * num_params))
        cameras[camera_id] = _camera(camera_id, model, width, height, params, where)
    reader.finish()
    return cameras


_POINT2D = np.dtype([("x", "<f8"), ("y", "<f8"), ("id", "<i8")])


def read_images_binary(path: Path) -> list[RegisteredImage]:
    """``images.bin``."""
    reader = _Reader(path)
    images = []
    (count,) = reader.unpack("Q")
    for record in range(int(count)):
        values = reader.unpack("idddddddi")
        image_id, camera_id = int(values[0]), int(values[8])
        name = reader.name()
        where = f"{path}: image record {record} ({name})"
        pose = _pose(np.asarray(values[1:8], dtype=np.float64), where)
        (num_points,) = reader.unpack("Q")
        ids = reader.array(_POINT2D, int(num_points))["id"].astype(np.int64)
        images.append(RegisteredImage(image_id, name, camera_id, pose, ids[ids >= 0], where))
    reader.finish()
    return images


def read_points_binary(path: Path) -> Points:
    """``points3D.bin`` (only ids, track lengths and errors are kept)."""
    reader = _Reader(path)
    (count,) = reader.unpack("Q")
    ids = np.empty(int(count), dtype=np.int64)
    lengths = np.empty(int(count), dtype=np.int64)
    errors = np.empty(int(count), dtype=np.float64)
    for k in range(int(count)):
        values = reader.unpack("QdddBBBd")
        ids[k], errors[k] = int(values[0]), float(values[7])
        (length,) = reader.unpack("Q")
        lengths[k] = int(length)
        reader.offset += 8 * int(length)  # (image_id, point2D_idx) int32 pairs, not needed
        if reader.offset > len(reader.data):
            raise ConverterError(f"{path}: truncated track of point {ids[k]}")
    reader.finish()
    return Points(ids, lengths, errors)


def read_model(folder: Path) -> Reconstruction:
    """Read a model folder: text if ``cameras.txt`` and ``images.txt`` exist, else binary."""
    folder = require_dir(folder, "COLMAP model folder")
    if (folder / "cameras.txt").is_file() and (folder / "images.txt").is_file():
        files = [folder / "cameras.txt", folder / "images.txt"]
        cameras = read_cameras_text(files[0])
        images = read_images_text(files[1])
        points_path = folder / "points3D.txt"
        points = read_points_text(points_path) if points_path.is_file() else None
    elif (folder / "cameras.bin").is_file() and (folder / "images.bin").is_file():
        files = [folder / "cameras.bin", folder / "images.bin"]
        cameras = read_cameras_binary(files[0])
        images = read_images_binary(files[1])
        points_path = folder / "points3D.bin"
        points = read_points_binary(points_path) if points_path.is_file() else None
    else:
        raise ConverterError(
            f"{folder}: no COLMAP model here (need cameras and images as .txt "
            "or .bin; for a project folder, pass e.g. sparse/0)"
        )
    if points is not None:
        files.append(points_path)
    if not images:
        raise ConverterError(f"{files[1]}: no registered images")
    return Reconstruction(cameras, images, points, tuple(files))


# --------------------------------------------------------------------------- conversion


def intrinsics(camera: Camera) -> np.ndarray:
    """OpenCV-convention K of an undistorted camera; any other model is refused."""
    if camera.model not in SUPPORTED_MODELS:
        raise ConverterError(
            f"{camera.origin}: camera {camera.camera_id} has model {camera.model}; only "
            f"undistorted {'/'.join(SUPPORTED_MODELS)} cameras are supported. Run "
            "`colmap image_undistorter --image_path IMAGES --input_path MODEL --output_path OUT` "
            "and convert OUT/sparse with the images in OUT/images."
        )
    if camera.model == "SIMPLE_PINHOLE":
        f, cx, cy = camera.params
        fx = fy = f
    else:
        fx, fy, cx, cy = camera.params
    # COLMAP: top-left pixel centre at (0.5, 0.5); OpenCV: at (0, 0).
    return pinhole_matrix(fx, fy, cx - 0.5, cy - 0.5)


def covisible_pairs(
    images: list[RegisteredImage], good_points: np.ndarray | None, minimum: int
) -> list[tuple[int, int, int]]:
    """``(i, j, count)`` for ``i < j`` whose images share at least ``minimum`` 3D points.

    One sparse incidence-matrix product instead of N² set intersections (and never an N×N dense
    array), so large models stay fast.
    """
    rows, cols = [], []
    for row, image in enumerate(images):
        ids = np.unique(image.point_ids)
        if good_points is not None:
            ids = ids[np.isin(ids, good_points)]
        rows.append(np.full(ids.size, row, dtype=np.int64))
        cols.append(ids)
    all_cols = np.concatenate(cols) if cols else np.empty(0, dtype=np.int64)
    _, compact = np.unique(all_cols, return_inverse=True)
    incidence = sparse.csr_matrix(
        (np.ones(all_cols.size, dtype=np.int64), (np.concatenate(rows), compact.ravel())),
        shape=(len(images), int(compact.max()) + 1 if compact.size else 0),
    )
    upper = sparse.triu(incidence @ incidence.T, k=1).tocoo()
    keep = upper.data >= minimum
    return sorted(
        zip(
            upper.row[keep].tolist(),
            upper.col[keep].tolist(),
            upper.data[keep].tolist(),
            strict=True,
        )
    )


def default_scene(folder: Path) -> str:
    """The project name: the first folder up from the model that is not ``0``/``sparse``/..."""
    for part in [folder, *folder.parents]:
        if (
            part.name
            and not part.name.isdigit()
            and part.name not in ("sparse", "dense", "model", "models")
        ):
            return part.name
    return "colmap"


def _image_root(folder: Path, options: ColmapOptions) -> Path:
    if options.images is not None:
        return require_dir(options.images, "image folder")
    tried = [folder / "images", folder.parent / "images", folder.parent.parent / "images"]
    for candidate in tried:
        if candidate.is_dir():
            return candidate
    raise ConverterError(f"no image folder found at {[str(p) for p in tried]}; pass --images DIR")


def collect(src: Path, options: ColmapOptions) -> tuple[list[PairDraft], list[str]]:
    """Candidate pairs of a model (co-visibility filter applied), and notes for ``SOURCE.md``."""
    if options.min_covisible < 1 or options.min_track_length < 2:
        raise ConverterError("min_covisible must be >= 1 and min_track_length >= 2")
    folder = Path(src)
    model = read_model(folder)
    cameras_file = model.files[0]
    images = sorted(model.images, key=lambda image: image.name)
    Ks = {}
    for image in images:
        camera = model.cameras.get(image.camera_id)
        if camera is None:
            raise ConverterError(
                f"{image.origin}: camera {image.camera_id} is not in {cameras_file}"
            )
        if camera.camera_id not in Ks:
            Ks[camera.camera_id] = intrinsics(camera)
    good = None
    filters = []
    if model.points is not None and (
        options.min_track_length > 2 or options.max_point_error is not None
    ):
        keep = model.points.track_lengths >= options.min_track_length
        if options.max_point_error is not None:
            keep &= model.points.errors <= options.max_point_error
            filters.append(f"reprojection error <= {options.max_point_error:g} px")
        filters.append(f"track length >= {options.min_track_length}")
        good = model.points.ids[keep]
    elif options.min_track_length > 2 or options.max_point_error is not None:
        raise ConverterError(
            f"{folder}: --min-track-length/--max-point-error need points3D "
            "(.txt or .bin), which this model lacks"
        )
    pairs = covisible_pairs(images, good, options.min_covisible)
    root = _image_root(folder, options)
    scene = options.scene or default_scene(folder.absolute())
    drafts = []
    for i, j, _ in pairs:
        image0, image1 = images[i], images[j]
        sources = []
        for image in (image0, image1):
            camera = model.cameras[image.camera_id]
            sources.append(
                SourceImage(
                    root / image.name,
                    f"{scene}/{image.name}",
                    Ks[camera.camera_id],
                    K_size=(camera.width, camera.height),
                    origin=image.origin,
                )
            )
        label0 = Path(image0.name).with_suffix("").as_posix().replace("/", "-")
        label1 = Path(image1.name).with_suffix("").as_posix().replace("/", "-")
        drafts.append(
            PairDraft(
                pair_id=f"{scene}_{label0}_{label1}",
                scene=scene,
                image0=sources[0],
                image1=sources[1],
                T_0to1=relative_from_cam_from_world(image0.cam_from_world, image1.cam_from_world),
                source=f"COLMAP reconstruction {scene}",
                origin=f"{image0.origin} / {image1.origin}",
            )
        )
    if not drafts:
        raise ConverterError(
            f"{folder}: no image pair shares >= {options.min_covisible} 3D "
            "points (lower --min-covisible?)"
        )
    point_filter = f" ({', '.join(filters)})" if filters else ""
    notes = [
        f"Model: {', '.join(str(p) for p in model.files)}; {len(images)} registered images, "
        f"images from {root}.",
        f"Pairs: >= {options.min_covisible} co-visible 3D points{point_filter}.",
        "Intrinsics: PINHOLE/SIMPLE_PINHOLE with COLMAP's principal point shifted by -0.5 px to "
        "the OpenCV pixel-centre convention (scaled where the files differ from the camera size).",
    ]
    return drafts, notes


def convert(
    src: Path,
    out: Path,
    options: ColmapOptions | None = None,
    common: CommonOptions | None = None,
    command: str | None = None,
) -> ConversionResult:
    """Convert a COLMAP sparse model folder into a data-set folder at ``out``."""
    options = options or ColmapOptions()
    drafts, notes = collect(Path(src), options)
    info = SourceInfo(
        format=NAME,
        title=TITLE,
        src=Path(src).absolute(),
        converter=__name__,
        ground_truth=(
            "COLMAP SfM poses (pseudo ground truth), images stores cam_from_world "
            "(qw qx qy qz tx ty tz); T_0to1 = T_c1_w @ inv(T_c0_w). Translation in "
            "arbitrary model units (only its direction is meaningful)."
        ),
        licence=LICENCE,
        command=command,
        notes=tuple(notes),
    )
    return write_dataset(drafts, Path(out), common or CommonOptions(), info)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The COLMAP options of ``poseagent data convert colmap``."""
    parser.add_argument(
        "--images",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder the image names are relative to (default: images/ next to or above the model)",
    )
    parser.add_argument(
        "--min-covisible",
        type=positive_int,
        default=ColmapOptions.min_covisible,
        metavar="N",
        help="co-visible 3D points a pair needs (default 100)",
    )
    parser.add_argument(
        "--min-track-length",
        type=positive_int,
        default=ColmapOptions.min_track_length,
        metavar="N",
        help="count only points seen by at least N images (default 2)",
    )
    parser.add_argument(
        "--max-point-error",
        type=non_negative_float,
        default=None,
        metavar="PX",
        help="count only points with at most this reprojection error",
    )
    parser.add_argument(
        "--scene", default=None, help="scene name (default: the project folder's name)"
    )


def run_from_args(
    src: Path, out: Path, args: argparse.Namespace, common: CommonOptions, command: str | None
) -> ConversionResult:
    """``convert`` with the options parsed by :func:`add_arguments`."""
    options = ColmapOptions(
        images=args.images,
        min_covisible=args.min_covisible,
        min_track_length=args.min_track_length,
        max_point_error=args.max_point_error,
        scene=args.scene,
    )
    return convert(src, out, options, common, command)
