"""The agents' configs share pia.frozen_config.FrozenConfig: a validated `replace`, and a
JSON round trip that restores tuples, fills missing fields with defaults (older checkpoints)
and refuses unknown ones by name."""

from __future__ import annotations

import json

import pytest

from pia.fowm.config import FOWMConfig
from pia.iql.config import IQLConfig
from pia.sac.config import SACConfig
from pia.tdmpc2.config import TDMPC2Config


@pytest.mark.parametrize("cls", [TDMPC2Config, FOWMConfig, IQLConfig, SACConfig])
def test_json_round_trip_defaults_and_unknown_fields(cls):
    cfg = cls()
    blob = json.loads(json.dumps(cfg.to_dict()))  # tuples become lists
    assert cls.from_dict(blob) == cfg
    missing = dict(blob)
    name = sorted(missing)[0]
    del missing[name]
    assert cls.from_dict(missing) == cfg  # a field an older file lacks takes its default
    with pytest.raises(ValueError, match=rf"unknown {cls.__name__} fields \['colour'\]"):
        cls.from_dict({**blob, "colour": "red"})


def test_replace_validates_again():
    assert TDMPC2Config().replace(horizon=5).horizon == 5
    with pytest.raises(ValueError):
        TDMPC2Config().replace(discount=1.5)
    assert IQLConfig().replace(hidden=(8, 8)).hidden == (8, 8)
