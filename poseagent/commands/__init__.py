"""One module per ``poseagent`` sub-command; each exposes ``register(subparsers)``.

``COMMANDS`` is the one list the CLI is built from.
"""

COMMANDS = (
    "data",
    "estimate",
    "profile",
    "weights",
    "table",
    "run",
    "rank",
    "verify",
    "trace",
    "baseline",
    "eval",
)
