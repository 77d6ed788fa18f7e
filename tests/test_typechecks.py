"""The shared bool-rejecting type predicates, and the validators that rely on them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from embodied_algos.edpf_bdr.config import ConfigError, EDPFConfig
from embodied_envs.deck.config import DeckConfig, DeckConfigError
from embodied_envs.typechecks import is_finite_number, is_int, is_number


@pytest.mark.parametrize(
    ("value", "plain", "with_numpy"),
    [(3, True, True), (np.int64(3), False, True), (True, False, False), (np.bool_(True), False, False),
     (3.0, False, False), ("3", False, False), (None, False, False)],
)
def test_is_int_rejects_bools_and_takes_numpy_ints_only_when_asked(value, plain, with_numpy):
    assert is_int(value) is plain
    assert is_int(value, allow_numpy=True) is with_numpy


@pytest.mark.parametrize(
    ("value", "number", "finite"),
    [(1, True, True), (0.5, True, True), (math.inf, True, False), (math.nan, True, False),
     (False, False, False), ("0.5", False, False), (None, False, False)],
)
def test_is_number_and_is_finite_number(value, number, finite):
    assert is_number(value) is number
    assert is_finite_number(value) is finite


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [("learning_rate", True, "learning_rate must be a positive number"),
     ("n_epochs", True, "n_epochs must be a positive integer"),
     ("gamma", "0.99", "gamma must be a number in [0, 1]"),
     ("tau", None, "tau must be a number in (0, 1]"),
     ("D_target", False, "D_target must be a number >= 0"),
     ("learning_rate", math.nan, "learning_rate must be a positive number")],
)
def test_edpf_config_names_the_key_for_bools_strings_and_nan(key, value, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
        EDPFConfig.from_dict({key: value})


def test_deck_config_rejects_a_bool_agent_count():
    with pytest.raises(DeckConfigError, match="num_agents must be an integer, got True"):
        DeckConfig.from_kwargs(num_agents=True)
