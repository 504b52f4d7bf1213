"""train.py's command line around training: run directories never silently replaced, the
"next:" lines, the optional TensorBoard extra and the compilation cache. Training itself is
replaced by stubs here (tests/learn/test_dagger.py and tests/learn/test_sac.py run it)."""

import dataclasses
import sys

import pytest

import train
from bricklax import cli, config, runtime
from bricklax.learn import dagger, rundir, sac
from bricklax.learn.train_config import train_env


def _touch(run_dir, *names):
    for name in names:
        path = run_dir / name
        if "." in path.name:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("old\n")
        else:
            (path / "0").mkdir(parents=True)
            (path / "0" / "state").write_text("old\n")


def _one_line_error(capsys, argv):
    code = train.main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    return err


@pytest.fixture
def stub_training(monkeypatch):
    """dagger.train and sac.train replaced by stubs recording their calls."""
    calls = []

    def fake(phase):
        def train_stub(*args, **kwargs):
            calls.append((phase, kwargs))
            out = {"iterations": 3, "episodes": 41.0, "wall_s": 12.0, "session_s": 12.0,
                   "params": None}
            if phase == "sac":
                out["grad_steps"] = 75
            return out

        return train_stub

    monkeypatch.setattr(dagger, "train", fake("dagger"))
    monkeypatch.setattr(sac, "train", fake("sac"))
    return calls


@pytest.mark.parametrize("phase,marker", [("dagger", "metrics.csv"),
                                          ("dagger", "policy_dagger"),
                                          ("dagger", "checkpoints/dagger"),
                                          ("sac", "metrics_sac.csv")])
def test_a_phase_refuses_a_run_directory_holding_its_run(tmp_path, capsys, stub_training,
                                                           phase, marker):
    _touch(tmp_path, marker)
    argv = ["--phase", phase, "--run-dir", str(tmp_path)] + (["--baseline"] * (phase == "sac"))
    err = _one_line_error(capsys, argv)
    assert "--resume" in err and "--overwrite" in err and marker in err, err
    assert stub_training == []  # nothing started
    assert (tmp_path / marker).exists()  # nothing touched


def test_resume_and_overwrite_together_is_an_error(tmp_path, capsys, stub_training):
    err = _one_line_error(capsys, ["--phase", "dagger", "--run-dir", str(tmp_path), "--resume",
                                   "--overwrite"])
    assert "pick one" in err


def test_overwrite_moves_the_old_run_aside(tmp_path, capsys, stub_training):
    run_dir = tmp_path / "run"
    dagger_files = ("metrics.csv", "policy_dagger", "checkpoints/dagger", "dagger_config.json")
    sac_files = ("metrics_sac.csv", "policy_sac", "checkpoints/sac")
    _touch(run_dir, *dagger_files, *sac_files, "eval/report.json")
    assert train.main(["--phase", "dagger", "--run-dir", str(run_dir), "--overwrite"]) == 0
    assert [c[0] for c in stub_training] == ["dagger"]
    backups = sorted(tmp_path.glob("run.dagger-*"))
    assert len(backups) == 1, list(tmp_path.iterdir())
    # the DAgger run and everything built on its policy moved, with their relative paths
    for name in (*dagger_files, *sac_files, "eval/report.json"):
        assert (backups[0] / name).exists(), name
        assert not (run_dir / name).exists(), name
    assert (backups[0] / "policy_dagger" / "0" / "state").read_text() == "old\n"
    assert not (run_dir / "checkpoints").exists()  # no empty folder left behind
    out = capsys.readouterr().out
    assert f"moved the earlier dagger run of {run_dir} into {backups[0]}" in out


def test_sac_overwrite_moves_only_the_sac_run(tmp_path, stub_training):
    run_dir = tmp_path / "run"
    _touch(run_dir, "metrics.csv", "policy_dagger", "metrics_sac.csv", "policy_sac")
    args = ["--phase", "sac", "--baseline", "--run-dir", str(run_dir), "--overwrite"]
    assert train.main(args) == 0
    (backup,) = tmp_path.glob("run.sac-*")
    assert (backup / "metrics_sac.csv").exists() and (backup / "policy_sac").is_dir()
    assert (run_dir / "metrics.csv").exists() and (run_dir / "policy_dagger").is_dir()
    # a second overwrite in the same second gets its own folder
    _touch(run_dir, "metrics_sac.csv")
    now = 1_700_000_000.0
    first = rundir.move_aside(run_dir, "sac", now)
    _touch(run_dir, "metrics_sac.csv")
    second = rundir.move_aside(run_dir, "sac", now)
    assert first != second and first.exists() and second.exists()
    assert rundir.move_aside(run_dir, "sac", now) is None  # nothing left to move


def test_resume_starts_on_an_existing_run(tmp_path, stub_training):
    _touch(tmp_path, "metrics.csv")
    assert train.main(["--phase", "dagger", "--run-dir", str(tmp_path), "--resume"]) == 0
    assert stub_training[0][1]["resume"] is True


def test_each_phase_ends_with_the_next_command(tmp_path, capsys, stub_training):
    run_dir = tmp_path / "r"
    assert train.main(["--phase", "dagger", "--run-dir", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert f"[dagger] next: python train.py --phase sac --run-dir {run_dir}" in out
    assert train.main(["--phase", "sac", "--baseline", "--run-dir", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert f"[sac] next: python eval.py --checkpoint {run_dir}" in out
    gpu = ["--phase", "dagger", "--preset", "gpu", "--run-dir", str(tmp_path / "g")]
    assert train.main(gpu) == 0
    out = capsys.readouterr().out
    assert "next: python train.py --phase sac --preset gpu" in out


def test_done_line_counts_the_time_before_a_resume(tmp_path, capsys, monkeypatch):
    def resumed(*args, **kwargs):
        return {"iterations": 9, "episodes": 40.0, "wall_s": 300.0, "session_s": 100.0}

    monkeypatch.setattr(dagger, "train", resumed)
    assert train.main(["--phase", "dagger", "--run-dir", str(tmp_path), "--resume"]) == 0
    out = capsys.readouterr().out
    assert "in 300 s (100 s in this session" in out


def test_help_says_what_the_cpu_and_smoke_presets_give(capsys):
    with pytest.raises(SystemExit):
        train.parse_args(["--help"])
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps the help
    assert "cpu (default): a policy that reads its cameras" in text
    assert "in under 30 minutes a phase on 2 CPU cores" in text
    assert "exact: the exact cell" in text
    assert "smoke: every piece of the pipeline in a few minutes, not a trained policy" in text
    assert "--overwrite" in text and "BRICKLAX_JAX_CACHE" in text


def test_tensorboard_without_the_extra_is_one_line(tmp_path, capsys, monkeypatch, stub_training):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # an import of it now fails
    err = _one_line_error(capsys, ["--phase", "dagger", "--run-dir", str(tmp_path),
                                   "--tensorboard"])
    assert "pip install -e '.[tensorboard]'" in err
    assert stub_training == []


def test_tensorboard_scalars_from_the_metrics_rows(tmp_path):
    pytest.importorskip("tensorboardX")
    writer = runtime.ScalarWriter(tmp_path, "dagger")
    writer.add_row({"episodes": 8.0, "loss": 0.5, "success_rate": float("nan"), "phase": 1})
    writer.add_row({"episodes": 16.0, "loss": 0.25, "success_rate": 0.5, "phase": 2})
    writer.close()
    from tensorboardX.proto import event_pb2  # read the events back without TensorFlow

    events = []
    for path in tmp_path.glob("events.out.tfevents.*"):
        data = path.read_bytes()
        pos = 0
        while pos < len(data):
            length = int.from_bytes(data[pos : pos + 8], "little")
            event = event_pb2.Event.FromString(data[pos + 12 : pos + 12 + length])
            events += [(v.tag, event.step, v.simple_value) for v in event.summary.value]
            pos += 12 + length + 4
    assert ("dagger/loss", 8, 0.5) in events and ("dagger/loss", 16, 0.25) in events
    assert ("dagger/success_rate", 16, 0.5) in events
    assert not [e for e in events if e[0] == "dagger/success_rate" and e[1] == 8]  # NaN: none


def test_compilation_cache_dir_from_the_environment(tmp_path):
    assert runtime.cache_dir({}) == runtime.DEFAULT_CACHE
    assert runtime.cache_dir({runtime.CACHE_ENV: str(tmp_path)}) == tmp_path
    assert runtime.cache_dir({runtime.CACHE_ENV: "off"}) is None


def test_durations_and_eta():
    assert runtime.format_duration(42) == "42 s"
    assert runtime.format_duration(150) == "2.5 min"
    assert runtime.format_duration(3 * 3600) == "3.0 h"
    assert runtime.format_eta(0, 40, 10.0) == "ETA ?"
    assert runtime.format_eta(10, 40, 60.0) == "ETA 3.0 min"
    assert runtime.eta_seconds(50, 40, 10.0) == 0.0
    # training: before any episode ended, the worst case (every episode to the time limit);
    # after, the rate of episodes, unless the worst case is sooner
    assert runtime.training_eta(0, 40, 30.0, 20, 8, 64) == "ETA at most 8.0 min"  # 5 x 64 steps
    assert runtime.training_eta(20, 40, 80.0, 100, 8, 64) == "ETA 80 s"
    assert runtime.training_eta(1, 24, 300.0, 40, 8, 64) == "ETA at most 24.0 min"
    assert runtime.training_eta(0, 40, 0.0, 0, 8, 64) == "ETA ?"


def test_first_ctrl_c_asks_the_phase_to_stop_and_save(capsys):
    """The training runs in a worker thread; Ctrl-C in the main thread (here: interrupt_main)
    sets the stop flag at once, and the phase returns after its iteration."""
    import _thread
    import threading
    import time

    stop = threading.Event()
    said = []

    def work():
        time.sleep(0.5)  # the main thread waiting on this one
        _thread.interrupt_main()  # Ctrl-C while the "iteration" runs
        assert stop.wait(10), "the main thread did not pass the Ctrl-C on"
        time.sleep(0.2)  # the iteration finishing, the checkpoint being saved
        return "saved"

    ctrl_c = dataclasses.replace(train.CTRL_C, event=stop)
    assert cli.run_interruptible(work, "train", said.append, ctrl_c) == "saved"
    assert len(said) == 1 and "stopping after the current iteration" in said[0]


def test_a_stopped_phase_names_the_resume_command(tmp_path, capsys, monkeypatch):
    def stopped(*args, **kwargs):
        assert kwargs["stop"]() is False  # wired to the Ctrl-C flag, not yet set
        return {"iterations": 2, "episodes": 5.0, "wall_s": 60.0, "session_s": 60.0,
                "stopped": True}

    monkeypatch.setattr(dagger, "train", stopped)
    assert train.main(["--phase", "dagger", "--run-dir", str(tmp_path)]) == 130
    out = capsys.readouterr().out
    assert f"next: python train.py --phase dagger --resume --run-dir {tmp_path}" in out
    assert "[dagger] done" not in out


def test_worker_errors_reach_the_one_line_handler(tmp_path, capsys):
    # a SAC phase without a DAgger policy fails inside the worker thread: still exit 2
    err = _one_line_error(capsys, ["--phase", "sac", "--run-dir", str(tmp_path / "none")])
    assert "python train.py --phase dagger --run-dir" in err


def test_sac_refuses_a_policy_without_tool_features(tmp_path, capsys):
    import numpy as np

    source = tmp_path / "d"
    dcfg = dagger.DaggerConfig(env=train_env(16), tool_features=False)
    rundir.write_config(source, "dagger", dcfg)
    rundir.save_policy(source, "dagger", {"w": np.zeros(3, np.float32)}, dagger.policy_spec(dcfg))
    code = train.main(["--phase", "sac", "--from", str(source), "--run-dir", str(tmp_path / "s")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "without the tool features" in err and len(err.splitlines()) == 1


def test_sac_from_another_directory_inherits_the_dagger_run(tmp_path, monkeypatch, capsys):
    """--phase sac --from D --run-dir S: the SAC config takes D's image size, time limit, pool
    and seed, and S's config.json carries D's DAgger config (evaluating S then excludes D's
    training pool instead of falling back to the defaults)."""
    import numpy as np

    from bricklax import evaluation as ev

    source, target = tmp_path / "d", tmp_path / "s"
    dcfg = dagger.DaggerConfig(env=train_env(16, max_steps=40), seed=3,
                               designs_per_template=5)
    rundir.write_config(source, "dagger", dcfg)
    rundir.save_policy(source, "dagger", {"w": np.zeros(3, np.float32)}, dagger.policy_spec(dcfg))
    seen = []

    def sac_stub(cfg, run_dir, policy_params=None, parent_spec=None, **kwargs):
        assert parent_spec == dagger.policy_spec(dcfg)  # the DAgger policy's contract
        seen.append(cfg)
        rundir.write_config(run_dir, "sac", cfg, baseline=policy_params is None)
        return {"iterations": 1, "episodes": 4.0, "wall_s": 1.0, "session_s": 1.0,
                "grad_steps": 1}

    monkeypatch.setattr(sac, "train", sac_stub)
    argv = ["--phase", "sac", "--from", str(source), "--run-dir", str(target),
            "--set", "batch_size=32"]
    assert train.main(argv) == 0, capsys.readouterr().err
    (cfg,) = seen
    assert (cfg.image_size, cfg.env.max_steps, cfg.seed, cfg.designs_per_template) == (
        16, 40, 3, 5)
    assert cfg.batch_size == 32 and cfg.env.reward == "placement"  # the sac preset's own
    carried = rundir.phase_config(target, "dagger", dagger.DaggerConfig)
    assert carried == dcfg
    assert ev.split_of_run(target) == {"split_seed": 3, "train_designs_per_template": 5}
    # an explicit --seed wins over the inherited one
    assert train.main([*argv, "--seed", "8", "--overwrite"]) == 0
    assert seen[-1].seed == 8


def test_set_and_flags_are_one_override_path(capsys):
    args = train.parse_args(["--phase", "dagger", "--preset", "gpu", "--substeps", "4",
                             "--image-size", "32", "--set", "env.wall_contacts=rigid",
                             "--set", "batch_size=256"])
    overrides = train.overrides_of(args, "dagger")
    cfg = dagger.config_from_args("gpu", overrides)
    assert (cfg.env.substeps, cfg.env.physics_dt) == (4, 0.01)
    assert (cfg.env.image_height, cfg.env.image_width, cfg.image_size) == (32, 32, 32)
    assert (cfg.env.wall_contacts, cfg.batch_size) == ("rigid", 256)
    assert cfg.n_worlds == dagger.PRESETS["gpu"].n_worlds  # the rest is the preset's
    for bad, says in ((["--set", "env.wall_contact=rigid"], "did you mean env.wall_contacts"),
                      (["--set", "batch_size=big"], "batch_size='big' is not an int"),
                      (["--set", "batch_size"], "write KEY=VALUE"),
                      (["--set", "env.wall_contacts=glue"], "EnvConfig.wall_contacts")):
        err = _one_line_error(capsys, ["--phase", "dagger", *bad])
        assert says in err, err
    assert config.leaf_keys(dagger.DaggerConfig).count("env.wall_contacts") == 1
