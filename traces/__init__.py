"""Trace files and the JSON Schema of their events (see ``agentkit.trace_schema``)."""

from pathlib import Path

SCHEMA_PATH = Path(__file__).with_name("trace_event.schema.json")
"""The committed JSON Schema of one trace line; a test checks it matches the event models."""
