"""PoseAgent: relative camera pose by orchestrating complementary estimators as typed tools."""

__version__ = "0.1.0"
