"""The Pose Verification Network: PRoPE-conditioned transformer blocks over frozen tokens."""
