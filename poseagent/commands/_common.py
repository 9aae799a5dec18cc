"""Argument helpers shared by sub-commands (intrinsics parsing, JSON output)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from poseagent.errors import CommandError


def parse_intrinsics(text: str, name: str) -> list[list[float]]:
    """Parse ``fx,fy,cx,cy`` or nine comma-separated numbers (row-major 3×3) into K."""
    try:
        values = [float(v) for v in text.replace(" ", ",").split(",") if v]
    except ValueError as e:
        raise CommandError(f"{name}: expected numbers separated by commas, got {text!r}") from e
    if len(values) == 4:
        fx, fy, cx, cy = values
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=float)
    elif len(values) == 9:
        K = np.array(values, dtype=float).reshape(3, 3)
    else:
        raise CommandError(f"{name}: expected 4 values (fx,fy,cx,cy) or 9 (3x3), got {len(values)}")
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CommandError(f"{name}: focal lengths must be finite and > 0, got {K.tolist()}")
    return K.tolist()


def print_json(payload: Any) -> None:
    print(json.dumps(payload, indent=2, sort_keys=False))
