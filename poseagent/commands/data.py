"""``poseagent data convert FORMAT SRC OUT`` and ``poseagent data formats``.

The formats and their options come from :data:`tools.converters.registry.FORMATS`; this module
only wires them into argparse and turns converter errors into one-line command errors.
"""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path
from typing import Any

from poseagent.errors import CommandError
from tools.converters.common import ConverterError, add_common_arguments, common_options_from_args
from tools.converters.registry import FORMATS, ConverterSpec
from tools.core.dataset import DatasetFormatError


def _render(value: Any) -> str:
    """An option value as text the same option type parses back (lists as ``a,b,c``)."""
    if isinstance(value, tuple | list):
        return ",".join(_render(v) for v in value)
    return str(value)


def command_line(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """The full command that reproduces ``args``, every option spelled out (for SOURCE.md).

    Rebuilt from the parsed values rather than ``sys.argv`` so it is the same whether the CLI
    was started from a shell or called as ``main([...])``, and shows the defaults that applied.
    """
    words = ["poseagent", "data", "convert", args.format]
    options: list[str] = []
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or action.dest == argparse.SUPPRESS:
            continue
        value = getattr(args, action.dest, None)
        if not action.option_strings:
            words.append(_render(value))
        elif isinstance(action, argparse._StoreTrueAction | argparse._StoreFalseAction):
            if value != action.default:
                options.append(action.option_strings[0])
        elif value is not None:
            options += [action.option_strings[0], _render(value)]
    return shlex.join(words + options)


def convert(args: argparse.Namespace) -> int:
    """``poseagent data convert FORMAT SRC OUT``: run the format's converter."""
    spec: ConverterSpec = args.spec
    src, out = Path(args.src), Path(args.out)
    if not src.exists():
        raise CommandError(f"source not found: {src}")
    command = command_line(args.format_parser, args)
    try:
        result = spec.run_from_args(src, out, args, common_options_from_args(args), command)
    except (ConverterError, DatasetFormatError) as e:
        raise CommandError(str(e)) from e
    except OSError as e:  # unreadable source, full disk, no permission: a user problem too
        raise CommandError(f"{e.filename or out}: {e.strerror or e}") from e
    scenes = ", ".join(result.scenes)
    print(
        f"{result.out}: {result.pairs} pairs ({result.candidates} candidates) over "
        f"{result.images} images, {len(result.scenes)} scene(s): {scenes}"
    )
    return 0


def formats(args: argparse.Namespace) -> int:
    """``poseagent data formats``: list the registry's formats."""
    for spec in FORMATS:
        print(f"{spec.name:14s} {spec.summary}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``data convert FORMAT`` (one sub-parser per registry format) and ``data formats``."""
    parser = subparsers.add_parser("data", help="convert public data-set formats to pairs.jsonl")
    actions = parser.add_subparsers(dest="data_command", required=True, metavar="ACTION")
    convert_parser = actions.add_parser(
        "convert",
        help="write a pairs.jsonl data-set folder from another format",
        description="Write OUT/pairs.jsonl, OUT/images/ and OUT/SOURCE.md from a data set in "
        "another format. T_0to1 is cam1_from_cam0 (x1 = R x0 + t), K is for the "
        "stored images.",
    )
    by_format = convert_parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    for spec in FORMATS:
        format_parser = by_format.add_parser(
            spec.name,
            help=spec.summary,
            description=spec.doc,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        format_parser.add_argument("src", type=Path, metavar="SRC", help=spec.src_help)
        format_parser.add_argument(
            "out",
            type=Path,
            metavar="OUT",
            help="the data-set folder to write (must not exist or be empty, unless --overwrite)",
        )
        spec.add_arguments(format_parser)
        add_common_arguments(format_parser)
        format_parser.set_defaults(func=convert, spec=spec, format_parser=format_parser)
    formats_parser = actions.add_parser("formats", help="list the formats convert understands")
    formats_parser.set_defaults(func=formats)
