"""The verifiers by name: the one list the CLI and the agent's configuration read.

``create_verifier("geometric")`` → ``verify_geometric`` (XGBoost on epipolar evidence, the
CPU-first default); ``create_verifier("pvn")`` → ``verify_pvn`` (the Pose Verification
Network). Options are passed to the tool's constructor (e.g. ``model_path=``,
``checkpoint=``). Building a tool loads nothing; the model loads on first use or ``setup()``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tools.verifiers.base import VerifierTool


def _geometric(**options: Any) -> VerifierTool:
    from tools.verifiers.geometric import GeometricVerifierTool

    return GeometricVerifierTool(**options)


def _pvn(**options: Any) -> VerifierTool:
    from tools.verifiers.pvn.verifier import PVNVerifierTool

    return PVNVerifierTool(**options)


VERIFIERS: dict[str, Callable[..., VerifierTool]] = {"geometric": _geometric, "pvn": _pvn}
DEFAULT_VERIFIER = "geometric"


def create_verifier(name: str = DEFAULT_VERIFIER, **options: Any) -> VerifierTool:
    """A verifier tool by name; an unknown name fails with the list of known ones."""
    try:
        factory = VERIFIERS[name]
    except KeyError:
        raise ValueError(f"unknown verifier '{name}' (known: {', '.join(VERIFIERS)})") from None
    return factory(**options)
