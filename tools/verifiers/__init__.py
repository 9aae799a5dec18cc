"""Verifiers: predicted rotation and translation-direction errors of a candidate pose (no GT).

- :mod:`tools.verifiers.geometric`: ``verify_geometric``, XGBoost on epipolar evidence (CPU-first);
- :mod:`tools.verifiers.pvn`: ``verify_pvn``, the Pose Verification Network;
- :mod:`tools.verifiers.registry`: the verifiers by name (how the agent's is configured).
"""

from tools.verifiers.base import VerifierTool, VerifyInput, VerifyOutput

__all__ = ["VerifierTool", "VerifyInput", "VerifyOutput"]
