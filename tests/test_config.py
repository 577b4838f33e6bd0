"""Strict typed configuration: unknown keys and wrong types are refused with the key's name."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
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
    config = Example(
        steps=7, name="ablation", mode="b", dims=(8,), enabled=False, limit=2.5, optim=Optim(lr=3e-4, betas=(0.5, 0.9))
    )
    defaults = Example()
    assert [f.name for f in fields(Example) if getattr(config, f.name) == getattr(defaults, f.name)] == []
    assert config_from_mapping(Example, config_to_dict(config)) == config


@pytest.mark.parametrize(
    "data, message",
    [
        ({"stepz": 1}, "unknown config key 'stepz' (known: dims, enabled, limit, mode, name, optim, steps)"),
        ({"optim": {"learning_rate": 1}}, "unknown config key 'optim.learning_rate' (known: betas, lr)"),
        ({"steps": "many"}, "config key 'steps': expected an integer, got 'many'"),
        ({"steps": 1.5}, "config key 'steps': expected an integer, got 1.5"),
        ({"steps": True}, "config key 'steps': expected an integer, got True"),
        ({"enabled": "yes"}, "config key 'enabled': expected true or false, got 'yes'"),
        ({"mode": "c"}, "config key 'mode': 'c' is not one of 'a', 'b'"),
        ({"dims": [1, "x"]}, "config key 'dims[1]': expected an integer, got 'x'"),
        ({"optim": {"betas": [0.9]}}, "config key 'optim.betas': expected 2 items, got 1"),
        ({"limit": "none"}, "config key 'limit': 'none' fits none of float | None"),
        ({"limit": "nan"}, "config key 'limit': 'nan' fits none of float | None"),
        ({"optim": 3}, "optim: expected a mapping, got int"),
    ],
)
def test_bad_values_name_their_key_and_what_is_wrong(data, message):
    with pytest.raises(ConfigError) as error:
        config_from_mapping(Example, data)
    assert str(error.value) == message


def test_overrides_parse_as_yaml_into_nested_keys():
    tree = parse_overrides(["optim.lr=3e-4", "dims=[1, 2]", "enabled=false", "name=x"])
    assert tree == {"optim": {"lr": "3e-4"}, "dims": [1, 2], "enabled": False, "name": "x"}
    # YAML 1.1 reads 3e-4 as a string; a float field still takes it as the number it spells.
    assert config_from_mapping(Example, tree).optim.lr == pytest.approx(3e-4)


@pytest.mark.parametrize("item", ["novalue", "=3", "optim.lr=[unclosed"])
def test_malformed_override_is_refused(item):
    with pytest.raises(ConfigError):
        parse_overrides([item])
