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
    """--wall-contacts / --integrator / --substeps set the training env's physics (the env.*
    keys of the tree); a bad value is the env's one-line error and exit code 2, before
    anything is compiled."""
    import train
    from bricklax.learn import dagger, sac

    args = train.parse_args(["--phase", "dagger", "--wall-contacts", "rigid", "--integrator",
                             "implicitfast", "--substeps", "4"])
    for name, module in (("dagger", dagger), ("sac", sac)):
        env = module.config_from_args("gpu", train.overrides_of(args, name)).env
        assert (env.wall_contacts, env.integrator, env.substeps) == ("rigid", "implicitfast", 4)
        assert env.physics_dt == pytest.approx(0.01)
    assert train.main(["--phase", "dagger", "--integrator", "rk4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "EnvConfig.integrator = 'rk4'" in err[0], err


@dataclasses.dataclass(frozen=True)
class Inner:
    n: int = 3
    name: str = "x"
    on: bool = False


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner = dataclasses.field(default_factory=Inner)
    rate: float = 0.5
    steps: int = 1


def test_dotted_overrides_are_typed_by_the_field():
    cfg = config.override(Outer(), {"inner.n": "7", "inner.on": "true", "rate": "1e-3",
                                    "inner.name": "y", "steps": 4})
    assert cfg == Outer(Inner(7, "y", True), 0.001, 4)
    assert config.override(Outer(), {"rate": None}) == Outer()  # None: not given
    assert config.leaf_keys(Outer) == ["inner.n", "inner.name", "inner.on", "rate", "steps"]


def test_dotted_override_errors_are_one_line():
    for overrides, says in (({"inner.m": "1"}, r"unknown Outer setting\(s\) \['inner.m'\]: did "
                             "you mean inner.n"),
                            ({"inner": "1"}, "unknown Outer setting"),
                            ({"rate.x": "1"}, "unknown Outer setting"),
                            ({"inner.n": "1.5"}, "inner.n='1.5' is not an int"),
                            ({"inner.on": "maybe"}, "inner.on='maybe' is not a bool"),
                            ({"rate": "fast"}, "rate='fast' is not a float")):
        with pytest.raises(ValueError, match=says) as err:
            config.override(Outer(), overrides)
        assert len(str(err.value).splitlines()) == 1
    assert config.parse_assignments(["a.b=1", "c= x "]) == {"a.b": "1", "c": "x"}
    with pytest.raises(ValueError, match="KEY=VALUE"):
        config.parse_assignments(["novalue"])


def test_config_json_round_trip_rebuilds_the_env(tmp_path):
    """A run directory's config.json holds each phase's whole tree: written, read back, the
    same config and the same EnvConfig; other phases' entries are kept."""
    from bricklax.learn import dagger, rundir, sac

    dcfg = config.override(dagger.PRESETS["gpu"], {"env.wall_contacts": "rigid", "seed": 4})
    scfg = sac.PRESETS["paper"]
    rundir.write_config(tmp_path, "dagger", dcfg)
    rundir.write_config(tmp_path, "sac", scfg, baseline=True)
    trees = rundir.read_config(tmp_path)
    assert set(trees) == {"dagger", "sac"} and trees["sac"]["baseline"] is True
    back = rundir.phase_config(tmp_path, "dagger", dagger.DaggerConfig)
    assert back == dcfg and back.env == dcfg.env and back.env.wall_contacts == "rigid"
    assert rundir.phase_config(tmp_path, "sac", sac.SacConfig) == scfg
    assert rundir.training_split(tmp_path) == {"seed": 4, "designs_per_template": 100}
    assert rundir.read_config(tmp_path / "none") == {}
