"""Write (or check) the JSON Schema of trace events: ``python -m agentkit.trace_schema [--check]``.

The schema is generated from the event models in :mod:`agentkit.trace`, never edited by hand;
``--check`` exits 1 when the committed file is stale, for CI.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from agentkit.trace import render_schema, write_schema


def default_schema_path() -> Path:
    """``traces/trace_event.schema.json`` of the project (the ``traces`` package holds it)."""
    # Imported here, not at module level: agentkit itself does not depend on the project layout.
    import traces

    schema_path = getattr(traces, "SCHEMA_PATH", None)
    if schema_path is None:
        # An editable install made before traces/__init__.py existed maps traces/ as a namespace
        # package (no SCHEMA_PATH); `pip install -e .` again fixes it, this keeps working meanwhile.
        schema_path = Path(next(iter(traces.__path__))) / "trace_event.schema.json"
    return Path(schema_path)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agentkit.trace_schema", description=__doc__)
    parser.add_argument("--path", type=Path, default=None, help="schema file (default: traces/)")
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is stale")
    args = parser.parse_args(argv)
    path: Path = args.path or default_schema_path()
    if args.check:
        current = path.read_text(encoding="utf-8") if path.exists() else None
        if current != render_schema():
            print(f"{path} is stale: run python -m agentkit.trace_schema", file=sys.stderr)
            return 1
        print(f"{path} is current")
        return 0
    write_schema(path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
