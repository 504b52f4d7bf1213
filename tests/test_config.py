import dataclasses

import pytest

from bricklax import config


@dataclasses.dataclass(frozen=True)
class Cfg:
    a: int = 1
    b: float = 2.0

    def __post_init__(self):
        if self.a < 0:
            raise ValueError("a must be >= 0")


PRESETS = {"small": Cfg(), "big": Cfg(a=10)}


def test_overrides_replace_only_given_fields():
    cfg = config.from_preset(PRESETS, "big", {"b": 5.0, "a": None}, "Test")
    assert cfg == Cfg(a=10, b=5.0)
    assert PRESETS["big"] == Cfg(a=10)  # presets are never mutated


def test_bad_input_is_one_clear_error():
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        config.from_preset(PRESETS, "huge", {}, "Test")
    with pytest.raises(ValueError, match=r"unknown Test setting\(s\) \['c'\]"):
        config.from_preset(PRESETS, "small", {"c": 1}, "Test")
    with pytest.raises(ValueError, match="a must be"):  # the config validates its values
        config.from_preset(PRESETS, "small", {"a": -1}, "Test")


def test_train_deterministic_flag_sets_the_xla_flag_once(monkeypatch):
    import train

    monkeypatch.setenv("XLA_FLAGS", "--xla_foo=1")
    assert train.parse_args(["--phase", "dagger", "--deterministic"]).deterministic
    train.set_deterministic()
    train.set_deterministic()
    import os

    assert os.environ["XLA_FLAGS"].split() == ["--xla_foo=1", train.DETERMINISTIC_FLAG]


def test_train_physics_flags_reach_both_configs(capsys):
    """--wall-contacts / --integrator / --substeps set the training env's physics; a bad value
    is the config's one-line error and exit code 2, before anything is compiled."""
    import train
    from bricklax import dagger, sac

    args = train.parse_args(["--phase", "dagger", "--wall-contacts", "rigid", "--integrator",
                             "implicitfast", "--substeps", "4"])
    overrides = {k: getattr(args, k) for k in train.PHYSICS_FLAGS}
    for module in (dagger, sac):
        env = module.config_from_args("gpu", overrides).env_config()
        assert (env.wall_contacts, env.integrator, env.substeps) == ("rigid", "implicitfast", 4)
        assert env.physics_dt == pytest.approx(0.01)
    assert train.main(["--phase", "dagger", "--integrator", "rk4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dagger.integrator = 'rk4'" in err[0], err
