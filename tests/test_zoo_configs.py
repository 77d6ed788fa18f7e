"""One owner per setting: the YAML files in zoo_configs/ (embodied_algos/zoo_configs/) set only what differs from the defaults.

Each default lives in one place (EDPFConfig, BetaSchedule, Stable-Baselines3's SAC, the BenchMARL
baselines' tables); a YAML key that repeats its default is a second home for it, and the two
would drift apart unnoticed.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import pytest
import yaml

from embodied_algos import ZOO_CONFIGS  # package data; zoo_configs/ at the top links to it


def _sections(name: str) -> dict[str, dict[str, Any]]:
    return {k: dict(v or {}) for k, v in yaml.safe_load((ZOO_CONFIGS / name).read_text()).items()}


def _repeats(values: dict[str, Any], defaults: dict[str, Any]) -> list[str]:
    return [f"{k}: {v!r}" for k, v in values.items() if k in defaults and v == defaults[k]]


def _init_defaults(cls: type) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for klass in reversed(cls.__mro__):
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.default is not inspect.Parameter.empty:
                out[p.name] = p.default
    return out


def test_each_yaml_says_at_its_top_that_it_sets_only_what_differs():
    for path in sorted(ZOO_CONFIGS.glob("*.yml")):
        head = "".join(line for line in path.read_text().splitlines(keepends=True)[:12] if line.startswith("#"))
        assert "sets only what differs" in head, path.name


def test_edpf_yaml_repeats_no_default_of_edpf_config():
    from embodied_algos.edpf_bdr.config import EDPFConfig

    defaults = {f.name: f.default for f in dataclasses.fields(EDPFConfig) if f.default is not dataclasses.MISSING}
    for env_id, section in _sections("edpf_bdr.yml").items():
        assert not _repeats(section, defaults), (env_id, _repeats(section, defaults))


@pytest.mark.parametrize("name", ["residual_sac", "residual_sac_limited", "sac"])
def test_zoo_yaml_repeats_no_default_of_the_algorithm(name):
    from stable_baselines3 import SAC

    from embodied_algos.residual_sac.blending import BetaSchedule
    from embodied_algos.residual_sac.residual_sac import ResidualSAC

    cls = ResidualSAC if name.startswith("residual_sac") else SAC
    defaults = {k: v for k, v in _init_defaults(cls).items() if v is not None}
    beta = BetaSchedule()
    defaults.update(beta=beta.mode, beta_free=beta.free, beta_contact=beta.contact)
    assert defaults["learning_rate"] == 3e-4 and defaults["batch_size"] == 256  # the check sees SAC's
    for env_id, section in _sections(f"{name}.yml").items():
        assert not _repeats(section, defaults), (env_id, _repeats(section, defaults))


def test_beta_defaults_have_one_home():
    """ResidualSAC, the zoo check and BetaSchedule.from_args give the dataclass's defaults."""
    from embodied_algos.residual_sac.blending import BetaSchedule
    from embodied_algos.residual_sac.residual_sac import ResidualSAC

    init = inspect.signature(ResidualSAC.__init__).parameters
    assert all(init[k].default is None for k in ("beta", "beta_free", "beta_contact"))
    params = inspect.signature(BetaSchedule.from_args).parameters
    assert all(p.default is None for p in params.values() if p.name != "cls")
    assert BetaSchedule.from_args() == BetaSchedule() and BetaSchedule().value == BetaSchedule().contact


def test_benchmarl_yaml_repeats_no_default_of_the_baselines():
    from embodied_algos.benchmarl_baselines import (
        ALGORITHM_DEFAULTS,
        EXPERIMENT_DEFAULTS,
        N_TIMESTEPS,
    )

    for env_id, section in _sections("benchmarl.yml").items():
        assert section.get("n_timesteps") != N_TIMESTEPS, env_id
        for algo in ("mappo", "qmix", "ippo"):
            values = dict(section.get(algo) or {})
            defaults = {**EXPERIMENT_DEFAULTS, **ALGORITHM_DEFAULTS[algo]}
            assert not _repeats(values, defaults), (env_id, algo, _repeats(values, defaults))
