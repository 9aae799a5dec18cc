"""Cached per-(pair, estimator) tables: built once, resumable, read by ranking, verification and
evaluation so nothing downstream re-runs an estimator."""
