"""The PoseAgent evaluation report, computed from the cached tables (no estimator re-run)."""
