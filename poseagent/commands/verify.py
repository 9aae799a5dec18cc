"""``poseagent verify``: the verification agent's cache, training, evaluation and one-pair use.

::

    poseagent verify cache --data ../shared/data [--sets a,b] [--cache runs/cache/verifier]
    poseagent verify train [--verifier geometric|pvn] --tables data/tables --data ../shared/data
    poseagent verify eval  --tables data/tables --data ../shared/data --out runs/verify_eval
    poseagent verify pair IMAGE0 IMAGE1 --K0 .. --K1 .. --R r11,...,r33 --t tx,ty,tz

``--data`` is a data-set folder (with ``pairs.jsonl``) or a folder of them; candidate tables are
read from ``<tables>/<set>/candidates.parquet``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from poseagent.commands._common import parse_intrinsics, print_json
from poseagent.errors import CommandError
from poseagent.verification.pair_cache import DEFAULT_CACHE_ROOT
from tools.core.argtypes import non_negative_int, positive_float, positive_int
from tools.core.dataset import PAIRS_FILE, Dataset, DatasetFormatError, load_dataset

if TYPE_CHECKING:
    from poseagent.verification.geometric_training import GeometricTrainConfig

DEFAULT_DATA = Path("../shared/data")
DEFAULT_TABLES = Path("data/tables")


def load_datasets(data: Path, sets: str | None) -> list[Dataset]:
    """The data sets under ``data`` (one set folder, or a folder of them), filtered by ``sets``."""
    if not data.is_dir():
        raise CommandError(f"no data folder at {data}")
    folders = (
        [data]
        if (data / PAIRS_FILE).is_file()
        else sorted(p for p in data.iterdir() if (p / PAIRS_FILE).is_file())
    )
    wanted = [s.strip() for s in sets.split(",") if s.strip()] if sets else None
    if wanted:
        known = {p.name for p in folders}
        unknown = [s for s in wanted if s not in known]
        if unknown:
            raise CommandError(f"unknown sets {unknown} under {data} (known: {sorted(known)})")
        folders = [p for p in folders if p.name in wanted]
    if not folders:
        raise CommandError(f"no data set (a folder with {PAIRS_FILE}) under {data}")
    try:
        return [load_dataset(folder) for folder in folders]
    except DatasetFormatError as e:
        raise CommandError(str(e)) from e


def _threads(count: int) -> None:
    from poseagent.tables.builder import configure_threads

    configure_threads(count)


def cache_command(args: argparse.Namespace) -> int:
    from poseagent.verification.pair_cache import PairCache, build_pair_cache
    from tools.verifiers.geometric import default_profilers
    from tools.verifiers.pvn.backbone import create_backbone

    _threads(args.threads)
    datasets = load_datasets(args.data, args.sets)
    backbone = None if args.backbone == "none" else create_backbone(args.backbone)
    report = build_pair_cache(
        datasets, PairCache(args.cache), default_profilers(), backbone, progress=not args.quiet
    )
    print(
        f"{args.cache}: {report.computed} pairs computed, {report.skipped} already cached, "
        f"{len(report.failed)} failed in {report.seconds:.1f} s"
    )
    for key, reason in list(report.failed.items())[:10]:
        print(f"  failed {key}: {reason}")
    return 0


def train_command(args: argparse.Namespace) -> int:
    _threads(args.threads)
    datasets = load_datasets(args.data, args.sets)
    if args.verifier == "geometric":
        from poseagent.verification.geometric_training import train_and_save

        out = args.out or Path("poseagent/models/verifier_geometric.json")
        try:
            summary = train_and_save(
                datasets,
                args.tables,
                args.cache,
                out,
                seed=args.seed,
                config=_geometric_config(args),
                progress=not args.quiet,
            )
        except ValueError as e:
            raise CommandError(str(e)) from e
        print(json.dumps(summary, indent=1))
        return 0
    from poseagent.verification.pvn_training import (
        PVNTrainConfig,
        RunDirError,
        train_pvn_command,
    )

    config = PVNTrainConfig.preset(args.preset).model_copy(
        update={k: v for k, v in {"steps": args.steps, "seed": args.seed}.items() if v is not None}
    )
    out = args.out or Path("poseagent/models/pvn.pt")
    try:
        summary = train_pvn_command(
            datasets,
            args.tables,
            args.cache,
            out,
            config,
            run_dir=args.run_dir,
            resume=args.resume,
            progress=not args.quiet,
            max_seconds=args.max_minutes * 60 if args.max_minutes else None,
        )
    except RunDirError as e:
        raise CommandError(str(e)) from e
    print(json.dumps(summary, indent=1))
    return 0


def eval_command(args: argparse.Namespace) -> int:
    from poseagent.verification.evaluate import EvalConfig, run_evaluation

    _threads(args.threads)
    datasets = load_datasets(args.data, args.sets)
    config = EvalConfig(
        folds=args.folds,
        seed=args.seed,
        verifiers=tuple(v.strip() for v in args.verifiers.split(",")),
        geometric=_geometric_config(args),
        pvn_preset=args.pvn_preset,
        pvn_steps=args.pvn_steps,
    )
    report = run_evaluation(
        datasets, args.tables, args.cache, args.out, config, progress=not args.quiet
    )
    print(report)
    return 0


def _floats(text: str, count: int, name: str) -> np.ndarray:
    try:
        values = [float(v) for v in text.replace(" ", ",").split(",") if v]
    except ValueError as e:
        raise CommandError(f"{name}: expected numbers separated by commas") from e
    if len(values) != count:
        raise CommandError(f"{name}: expected {count} numbers, got {len(values)}")
    return np.array(values)


def pair_command(args: argparse.Namespace) -> int:
    from agentkit.tool import ToolContext
    from tools.core.candidate import PoseCandidate
    from tools.core.pose import RelativePose, is_rotation, project_to_rotation
    from tools.verifiers.registry import create_verifier

    if len(args.images) != 2 or args.K0 is None or args.K1 is None:
        raise CommandError("give IMAGE0 IMAGE1 --K0 .. --K1 .. --R .. --t ..")
    given = _floats(args.R, 9, "--R").reshape(3, 3)
    # Printed rotations are rounded, so a near-rotation is projected back onto SO(3); anything
    # farther is a wrong input, not rounding, and is refused rather than silently replaced.
    # (3e-3 per entry keeps the bound at most the 1e-2 Frobenius distance first used here.)
    if not is_rotation(given, tol=3e-3):
        raise CommandError("--R: not a rotation matrix (R^T R != I or det(R) != 1)")
    R = project_to_rotation(given)
    t = _floats(args.t, 3, "--t")
    if not np.all(np.isfinite(t)) or np.linalg.norm(t) < 1e-12:
        raise CommandError("--t: needs a finite, nonzero translation (its direction is verified)")
    candidate = PoseCandidate(
        estimator=args.estimator, status="ok", cam1_from_cam0=RelativePose.from_Rt(R, t)
    )
    options = {}
    if args.model is not None:
        options = {"model_path" if args.verifier == "geometric" else "checkpoint": args.model}
    try:
        tool = create_verifier(args.verifier, **options)
    except ValueError as e:
        raise CommandError(str(e)) from e
    raw = {
        "image0": str(args.images[0]),
        "image1": str(args.images[1]),
        "K0": parse_intrinsics(args.K0, "--K0"),
        "K1": parse_intrinsics(args.K1, "--K1"),
        "candidate": candidate.model_dump(mode="json"),
    }
    from tools.verifiers.geometric import ModelUnavailableError

    try:
        output = tool.run(tool.parse_input(raw), ToolContext())
    except ModelUnavailableError as e:
        raise CommandError(str(e)) from e
    print_json(output.model_dump(mode="json"))
    return 0


def _geometric_config(args: argparse.Namespace) -> GeometricTrainConfig:
    """The geometric verifier's training config: defaults plus the augmentation options.
    (XGBoost stays single-threaded whatever --threads says, so the model is reproducible.)"""
    from poseagent.verification.geometric_training import GeometricTrainConfig

    return GeometricTrainConfig(
        synthetic_per_pair=args.synthetic_per_pair,
        perturbed_per_candidate=args.perturbed_per_candidate,
    )


def _augmentation_options(parser: argparse.ArgumentParser) -> None:
    from poseagent.verification.geometric_training import GeometricTrainConfig

    defaults = GeometricTrainConfig()
    parser.add_argument(
        "--synthetic-per-pair",
        type=non_negative_int,
        default=defaults.synthetic_per_pair,
        help="geometric verifier: synthetic candidates around the ground truth per pair "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--perturbed-per-candidate",
        type=non_negative_int,
        default=defaults.perturbed_per_candidate,
        help="geometric verifier: perturbed copies of each table candidate (default: %(default)s)",
    )


def _common(parser: argparse.ArgumentParser, *, tables: bool = True) -> None:
    parser.add_argument(
        "--data",
        type=Path,
        default=DEFAULT_DATA,
        help="a data-set folder or a folder of them (default: %(default)s)",
    )
    parser.add_argument("--sets", help="comma-separated set names to use (default: all)")
    parser.add_argument(
        "--cache",
        type=Path,
        default=DEFAULT_CACHE_ROOT,
        help="per-pair verifier input cache (default: %(default)s)",
    )
    if tables:
        parser.add_argument(
            "--tables",
            type=Path,
            default=DEFAULT_TABLES,
            help="folder of <set>/candidates.parquet (default: %(default)s)",
        )
    parser.add_argument("--threads", type=positive_int, default=1, help="torch / XGBoost threads")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="verification agent: cache inputs, train, evaluate, verify one candidate",
        description="Build the verifiers' per-pair input cache, train the geometric verifier "
        "or the PVN, evaluate them scene-disjointly on the candidate tables, or verify one "
        "candidate pose.",
    )
    sub = parser.add_subparsers(dest="verify_command", required=True, metavar="SUBCOMMAND")

    cache_parser = sub.add_parser("cache", help="compute the per-pair verifier inputs")
    _common(cache_parser, tables=False)
    cache_parser.add_argument(
        "--backbone", default="xfeat", help="PVN backbone whose tokens to cache too ('none': skip)"
    )
    cache_parser.set_defaults(func=cache_command)

    train_parser = sub.add_parser("train", help="train a verifier and write its checkpoint")
    _common(train_parser)
    train_parser.add_argument("--verifier", choices=("geometric", "pvn"), default="geometric")
    train_parser.add_argument("--out", type=Path, help="checkpoint to write (default: shipped)")
    train_parser.add_argument("--seed", type=int, default=0)
    train_parser.add_argument(
        "--preset", default="hour", help="PVN training preset (see PVNTrainConfig.preset)"
    )
    train_parser.add_argument("--steps", type=positive_int, help="override the preset's step count")
    train_parser.add_argument(
        "--run-dir",
        type=Path,
        default=Path("runs/pvn"),
        help="PVN checkpoints, validation curve (default: %(default)s)",
    )
    train_parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the PVN run in --run-dir from its last checkpoint",
    )
    train_parser.add_argument(
        "--max-minutes",
        type=positive_float,
        help="stop the PVN run after this long (resume continues it)",
    )
    _augmentation_options(train_parser)
    train_parser.set_defaults(func=train_command)

    eval_parser = sub.add_parser("eval", help="scene-disjoint evaluation on the tables")
    _common(eval_parser)
    eval_parser.add_argument("--out", type=Path, required=True, help="report folder")
    eval_parser.add_argument(
        "--folds", type=positive_int, default=5, help="grouped folds over scenes"
    )
    eval_parser.add_argument("--seed", type=int, default=0)
    eval_parser.add_argument(
        "--verifiers",
        default="geometric",
        help="comma-separated: geometric, pvn (default: %(default)s)",
    )
    eval_parser.add_argument(
        "--pvn-preset", default="fold", help="PVN preset trained per fold (default: %(default)s)"
    )
    eval_parser.add_argument(
        "--pvn-steps", type=positive_int, help="override the fold preset's steps"
    )
    _augmentation_options(eval_parser)
    eval_parser.set_defaults(func=eval_command)

    pair_parser = sub.add_parser("pair", help="verify one candidate pose of one pair")
    pair_parser.add_argument("images", nargs="*", metavar="IMAGE", help="IMAGE0 IMAGE1")
    pair_parser.add_argument("--K0", help="intrinsics of image 0: fx,fy,cx,cy or nine numbers")
    pair_parser.add_argument("--K1", help="intrinsics of image 1: fx,fy,cx,cy or nine numbers")
    pair_parser.add_argument("--R", required=True, help="candidate rotation, nine numbers")
    pair_parser.add_argument("--t", required=True, help="candidate translation, three numbers")
    pair_parser.add_argument("--estimator", default="", help="which estimator produced it")
    pair_parser.add_argument("--verifier", default="geometric", help="geometric or pvn")
    pair_parser.add_argument("--model", type=Path, help="model file (default: the shipped one)")
    pair_parser.set_defaults(func=pair_command)
