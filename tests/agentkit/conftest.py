"""Makes ``agentkit_toys`` (toy tools and planners) importable from the agentkit tests.

The project runs pytest with ``--import-mode=importlib``, which does not put test folders on
``sys.path``; the toys live in a plain module rather than in fixtures because tests subclass and
type against them.
"""

from __future__ import annotations

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
