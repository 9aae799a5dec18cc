"""Human-readable logs through structlog, quiet (WARNING) unless asked otherwise.

Logs are for people watching a run; the trace is the record. ``AGENTKIT_LOG_LEVEL`` (e.g.
``DEBUG``) or :func:`configure_logging` raise the verbosity. If the application configured
structlog itself, that configuration wins and nothing here touches it.
"""

from __future__ import annotations

import logging
import os
import sys
from typing import Any, cast

import structlog
from structlog.typing import FilteringBoundLogger

_LEVELS = ("CRITICAL", "ERROR", "WARNING", "INFO", "DEBUG")


def _stderr_logger(*_args: Any) -> structlog.PrintLogger:
    return structlog.PrintLogger(sys.stderr)


def configure_logging(level: str | int | None = None) -> None:
    """Send logs at ``level`` and above to stderr (default: $AGENTKIT_LOG_LEVEL or WARNING)."""
    if level is None:
        level = os.environ.get("AGENTKIT_LOG_LEVEL", "WARNING")
    if isinstance(level, str):
        name = level.upper()
        if name not in _LEVELS:
            raise ValueError(f"unknown log level {level!r} (known: {', '.join(_LEVELS)})")
        level = logging.getLevelName(name)
    structlog.configure(
        processors=[
            structlog.processors.add_log_level,
            structlog.processors.TimeStamper(fmt="%H:%M:%S", utc=False),
            structlog.dev.ConsoleRenderer(colors=False),
        ],
        # A filtering logger makes disabled levels no-op methods: debug calls in the loop's hot
        # path cost a method lookup, not an event dict.
        wrapper_class=structlog.make_filtering_bound_logger(int(level)),
        # sys.stderr is looked up per logger, not bound once: a stream that was swapped out
        # (redirected, or captured and closed by a test harness) must not break later logging.
        logger_factory=_stderr_logger,
        cache_logger_on_first_use=False,
    )


def get_logger(name: str, **context: Any) -> FilteringBoundLogger:
    """A structlog logger bound to ``module=name``; configures quiet defaults on first use.

    The logger is a lazy proxy: configuration applied later by the application still takes effect.
    """
    if not structlog.is_configured():
        configure_logging()
    return cast(FilteringBoundLogger, structlog.get_logger(module=name, **context))
