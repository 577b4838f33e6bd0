"""Strict typed configuration: unknown keys and wrong types are refused with the key's name."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from doorpass.config import config_from_mapping, config_to_dict, parse_overrides
from doorpass.errors import ConfigError


@dataclass(frozen=True)
class Optim:
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.999)


@dataclass(frozen=True)
class Example:
    steps: int = 100
    name: str = "paper"
    mode: Literal["a", "b"] = "a"
    dims: tuple[int, ...] = (256, 512, 1024)
    enabled: bool = True
    limit: float | None = None
    optim: Optim = field(default_factory=Optim)


def test_defaults_and_nested_values():
    config = config_from_mapping(Example, {"steps": 5, "optim": {"lr": 1}, "dims": [8, 16]})
    assert config.steps == 5
    assert config.optim == Optim(lr=1.0)
    assert isinstance(config.optim.lr, float)
    assert config.dims == (8, 16)
    assert config_to_dict(config)["dims"] == [8, 16]


def test_round_trip_through_plain_dict():
    config = Example(steps=7, limit=2.5)
    assert config_from_mapping(Example, config_to_dict(config)) == config


@pytest.mark.parametrize(
    "data, key",
    [
        ({"stepz": 1}, "stepz"),
        ({"optim": {"learning_rate": 1}}, "optim.learning_rate"),
        ({"steps": "many"}, "steps"),
        ({"steps": 1.5}, "steps"),
        ({"steps": True}, "steps"),
        ({"enabled": "yes"}, "enabled"),
        ({"mode": "c"}, "mode"),
        ({"dims": [1, "x"]}, "dims[1]"),
        ({"optim": {"betas": [0.9]}}, "optim.betas"),
        ({"limit": "none"}, "limit"),
        ({"limit": "nan"}, "limit"),
        ({"optim": 3}, "optim"),
    ],
)
def test_bad_values_name_their_key(data, key):
    with pytest.raises(ConfigError) as error:
        config_from_mapping(Example, data)
    assert f"'{key}'" in str(error.value) or key in str(error.value)


def test_overrides_parse_as_yaml_into_nested_keys():
    tree = parse_overrides(["optim.lr=3e-4", "dims=[1, 2]", "enabled=false", "name=x"])
    assert tree == {"optim": {"lr": "3e-4"}, "dims": [1, 2], "enabled": False, "name": "x"}
    # YAML 1.1 reads 3e-4 as a string; a float field still takes it as the number it spells.
    assert config_from_mapping(Example, tree).optim.lr == pytest.approx(3e-4)


@pytest.mark.parametrize("item", ["novalue", "=3", "optim.lr=[unclosed"])
def test_malformed_override_is_refused(item):
    with pytest.raises(ConfigError):
        parse_overrides([item])
