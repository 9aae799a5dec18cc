"""Tools: pose estimators, profilers and verifiers, each exposed as a typed agentkit tool.

Nothing here knows about planners or policies; ``agents`` and ``policies`` compose these.
"""
