"""Typed configuration: dataclasses filled from YAML presets under ``configs/`` and overrides.

A preset is a YAML file ``configs/<family>/<name>.yaml``; it may name another preset of the same
family under ``base:`` and then holds only what differs. Dataclass defaults are the paper's values,
so the ``paper`` preset of each family is the empty overlay.
"""

from doorpass.config.loading import (
    available_presets,
    config_from_mapping,
    config_to_dict,
    load_preset,
    parse_overrides,
)

__all__ = [
    "available_presets",
    "config_from_mapping",
    "config_to_dict",
    "load_preset",
    "parse_overrides",
]
