"""Converters from the formats users already have to the project's ``pairs.jsonl`` folders.

One module per source format; :mod:`tools.converters.registry` holds the one list of formats
(the CLI's ``poseagent data convert FORMAT`` choices come from it).
"""

from tools.converters.common import CommonOptions, ConversionResult, ConverterError

__all__ = ["CommonOptions", "ConversionResult", "ConverterError"]
