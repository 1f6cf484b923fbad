"""EnvConfig is a declared dataclass (what a type checker reads) whose fields are the stored
option declarations of flexmas_env/core/options.py: names, order, types and defaults."""

import dataclasses
from pathlib import Path

import pytest

import flexmas_env.core.env_config as env_config_module
from flexmas_env.core.env_config import EnvConfig, make_config
from flexmas_env.core.options import OPTION, OPTIONS
from flexmas_env.network.scenario import paper_scenario

STORED = [o for o in OPTIONS if o.stored]


def test_the_fields_are_the_stored_options_in_their_order():
    assert [f.name for f in dataclasses.fields(EnvConfig)] == [o.name for o in STORED]
    assert "horizon" not in {f.name for f in dataclasses.fields(EnvConfig)}


@pytest.mark.parametrize("opt", STORED, ids=[o.name for o in STORED])
def test_each_field_has_the_declared_type(opt):
    field = {f.name: f for f in dataclasses.fields(EnvConfig)}[opt.name]
    assert field.type == (opt.stored_type or opt.type_hint)


@pytest.mark.parametrize("opt", STORED, ids=[o.name for o in STORED])
def test_each_field_has_the_declared_default(opt):
    """The option's default where it is a stored value; none where the stored type differs
    from the option's (``scenario``, ``max_cycles``, ``reward_weights``: make_config
    resolves their None)."""
    field = {f.name: f for f in dataclasses.fields(EnvConfig)}[opt.name]
    assert field.kw_only
    assert field.default_factory is dataclasses.MISSING
    if opt.stored_type:
        assert field.default is dataclasses.MISSING
    else:
        assert field.default == opt.default and type(field.default) is type(opt.default)


def test_the_config_is_frozen_and_rebuilds_from_its_kwargs():
    cfg = make_config(frame_skip=3, horizon=0.3, init_angle=0.1)
    assert isinstance(cfg, EnvConfig)
    assert cfg.max_cycles == 100 and cfg.sample_time == pytest.approx(3e-3)
    assert cfg.horizon == pytest.approx(0.3) and cfg.randomized
    assert make_config(**cfg.kwargs()) == cfg == EnvConfig.from_kwargs(**cfg.kwargs())
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.dt = 1.0  # type: ignore[misc]


def test_the_defaults_are_make_configs():
    """A config built from the dataclass defaults equals make_config's (given what
    make_config resolves)."""
    cfg = make_config()
    built = EnvConfig(
        scenario=paper_scenario(), max_cycles=cfg.max_cycles, reward_weights=cfg.reward_weights
    )
    assert built == cfg
    assert not cfg.randomized and OPTION["max_cycles"].default is None


def test_no_type_ignore_in_the_module():
    text = Path(env_config_module.__file__).read_text()
    assert "type: ignore" not in text
