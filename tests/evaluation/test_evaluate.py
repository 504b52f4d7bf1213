"""eval.py and bricklax.evaluation on the CPU: a handful of episodes through one compiled program.

Every MJX run here has the same shape (WORLDS worlds, IMAGE px, the same EnvConfig), so the
episode loop compiles once per session (the policy is chosen inside it) and later runs hit the
persistent compilation cache.
"""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import eval as eval_cli
from bricklax import checkpoint
from bricklax import evaluation as ev
from bricklax.evaluation import pybullet_runner
from bricklax.evaluation import report as report_lib
from bricklax.learn import dagger, networks, rundir
from bricklax.learn.train_config import train_env
from bricklax.sim import designs

IMAGE = 16
N_DESIGNS = 2  # one linear, one curvilinear
PER_DESIGN = 2
WORLDS = N_DESIGNS * PER_DESIGN
ENV = dataclasses.replace(ev.EVAL_ENV, image_height=IMAGE, image_width=IMAGE)
BASE = ev.EvalConfig(
    n_designs=N_DESIGNS,
    episodes_per_design=PER_DESIGN,
    worlds=WORLDS,
    env=ENV,
    seed=3,
    snapshots=2,
    snapshot_size=32,
)
FLAGS = [
    "--unseen",
    str(N_DESIGNS),
    "--episodes-per-design",
    str(PER_DESIGN),
    "--worlds",
    str(WORLDS),
    "--image-size",
    str(IMAGE),
    "--seed",
    "3",
    "--snapshots",
    "2",
    "--snapshot-size",
    "32",
]


def _evaluate(policy, **changes):
    cfg = dataclasses.replace(BASE, policy=policy.source, **changes)
    return ev.evaluate(cfg, policy, ev.eval_designs(cfg))


def _assert_report_keys(report, full_wall=False, saved=False):
    """saved: a report as eval.py writes it, which names its per-episode file (PAIRING_KEYS)."""
    expected = set(ev.REPORT_KEYS) | (set(ev.FULL_WALL_KEYS) if full_wall else set())
    expected |= set(ev.PAIRING_KEYS) if saved else set()
    assert set(report) == expected
    for block in report["per_template"].values():
        assert set(ev.METRIC_KEYS) <= set(block)
    for key in ("position_error_m", "orientation_error_deg"):
        assert set(report[key]) == {"median", "p90"}
    json.dumps(report)  # JSON-ready


@pytest.fixture(scope="module")
def expert_eval():
    return _evaluate(ev.Policy("expert"))


def test_episode_cases_every_brick_or_a_fixed_sample():
    d, b = ev.episode_cases(3, 18, seed=0)
    assert np.array_equal(d, np.repeat(np.arange(3), 18))
    assert np.array_equal(b, np.tile(np.arange(18), 3))
    d, b = ev.episode_cases(3, 4, seed=5)
    d2, b2 = ev.episode_cases(3, 4, seed=5)
    assert np.array_equal(b, b2) and len(b) == 12
    for k in range(3):
        bricks = b[d == k]
        assert len(set(bricks)) == 4 and np.all(np.diff(bricks) > 0)


def test_unseen_designs_alternate_templates_and_exclude_training():
    cfg = ev.EvalConfig(n_designs=6, train_designs_per_template=10)
    found = ev.eval_designs(cfg)
    assert [d.template for d in found] == ["linear", "curvilinear"] * 3
    train = designs.training_pool(10, seed=0).designs
    assert not {tuple(d.params) for d in found} & {tuple(t.params) for t in train}


@pytest.mark.slow
def test_expert_places_every_brick(expert_eval):
    r = expert_eval.report
    print(ev.format_report(r))
    _assert_report_keys(r)
    assert r["n_designs"] == N_DESIGNS and r["n_episodes"] == WORLDS
    assert r["success_rate"] == 1.0
    assert r["success_rate_strict"] >= 0.75
    assert r["settled_success_rate"] >= 0.75
    assert r["collision_rate"] == 0.0 and r["timeout_rate"] == 0.0
    assert r["position_error_m"]["p90"] < 0.01
    for t in designs.TEMPLATES:
        assert r["per_template"][t]["n_episodes"] == PER_DESIGN


@pytest.mark.slow
def test_random_policy_scores_zero():
    result = _evaluate(ev.Policy("random"))
    r = result.report
    print(ev.format_report(r))
    _assert_report_keys(r)
    assert r["success_rate"] == 0.0 and r["settled_success_rate"] == 0.0
    # every episode ends in a collision or a time-out, and the report says which
    assert r["collision_rate"] + r["timeout_rate"] == pytest.approx(1.0)
    assert "timeout" in ev.format_report(r)
    # no brick was placed, so none was released to settle: no settled errors in the labels
    _, titles = ev.snapshot_frames(result, 2)
    assert titles and not any("settled" in t for t in titles), titles


@pytest.mark.slow
def test_cli_expert_same_seed_same_report_and_its_pictures(expert_eval, tmp_path, capsys):
    out = tmp_path / "expert.json"
    assert eval_cli.main([*FLAGS, "--policy", "expert", "--out", str(out), "--video", "1"]) == 0
    saved = json.loads(out.read_text())
    _assert_report_keys(saved, saved=True)
    assert (tmp_path / saved["episodes_file"]).is_file()
    again = dict(expert_eval.report)
    for key in ("wall_clock_s", *ev.PAIRING_KEYS):
        saved.pop(key), again.pop(key, None)
    assert saved == json.loads(json.dumps(again))  # the same seed gives the same report
    for suffix in ("_errors.png", "_snapshots.png"):
        assert (tmp_path / f"expert{suffix}").stat().st_size > 10_000
    assert json.loads((tmp_path / "expert_config.json").read_text())["policy"] == "expert"
    gifs = list(tmp_path.glob("expert_wall*.gif"))
    assert len(gifs) == 1 and gifs[0].with_suffix(".png").exists()
    text = capsys.readouterr().out
    assert "success (0.15 m, 7 deg)" in text
    # --compare reads saved reports (files or run dirs)
    capsys.readouterr()
    assert eval_cli.main(["--compare", str(out), str(out)]) == 0
    assert "linear success" in capsys.readouterr().out


def _tiny_trained_checkpoint(run_dir):
    """A few behaviour-cloning steps on a made-up batch, saved as DAgger saves its policy."""
    import optax

    # jitted: the network's initialisation and updates op by op take seconds on a CPU
    params = jax.jit(lambda k: networks.init_policy(k, (IMAGE, IMAGE, 4)))(jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)
    obs = {
        "image": rng.integers(0, 255, (8, IMAGE, IMAGE, 4), dtype=np.uint8),
        "state": rng.uniform(-1, 1, (8, 17)).astype(np.float32),
    }
    label = rng.uniform(-1, 1, (8, 6)).astype(np.float32)
    tx = optax.adam(1e-3)
    opt = tx.init(params)
    module = networks.policy_module()

    @jax.jit
    def update(params, opt):
        grads = jax.grad(dagger.bc_loss)(params, module, obs, label)
        updates, opt = tx.update(grads, opt, params)
        return optax.apply_updates(params, updates), opt

    for _ in range(3):
        params, opt = update(params, opt)
    cfg = dagger.DaggerConfig(env=train_env(IMAGE))
    rundir.save_policy(run_dir, "dagger", params, dagger.policy_spec(cfg))
    rundir.write_config(run_dir, "dagger", cfg)
    return params


@pytest.mark.slow
def test_cli_tiny_trained_checkpoint_every_key(tmp_path, capsys):
    run_dir = tmp_path / "run"
    _tiny_trained_checkpoint(run_dir)
    assert eval_cli.main([*FLAGS, "--checkpoint", str(run_dir)]) == 0
    report = json.loads((run_dir / "eval" / "report.json").read_text())  # the default place
    _assert_report_keys(report, saved=True)
    assert report["policy"] == "trained (dagger)"
    assert report["checkpoint"].endswith("policy_dagger")
    assert report["n_episodes"] == WORLDS and 0.0 <= report["success_rate"] <= 1.0
    assert (run_dir / "eval" / "report_snapshots.png").exists()
    assert "policy trained (dagger)" in capsys.readouterr().out


@pytest.mark.slow
def test_a_policy_without_tool_features_is_evaluated_as_one(tmp_path):
    """The policy's metadata says whether its network takes the tool features, and eval builds
    that network: a policy trained with dagger.tool_features=false evaluates."""
    cfg = dagger.DaggerConfig(env=train_env(IMAGE), tool_features=False)
    module = networks.policy_module(dagger.policy_spec(cfg))
    params = networks.init_policy(jax.random.PRNGKey(0), (IMAGE, IMAGE, 4), module=module)
    run_dir = tmp_path / "run"
    rundir.save_policy(run_dir, "dagger", params, dagger.policy_spec(cfg))
    rundir.write_config(run_dir, "dagger", cfg)
    policy = ev.load_policy(run_dir)
    assert policy.tool_features is False and policy.module().tool_features is False
    assert eval_cli.main([*FLAGS, "--checkpoint", str(run_dir), "--snapshots", "0"]) == 0
    report = json.loads((run_dir / "eval" / "report.json").read_text())
    assert report["n_episodes"] == WORLDS
    # a policy saved before the flag existed takes them
    with checkpoint.Checkpointer(tmp_path / "old", max_to_keep=1) as c:
        c.save(0, {"params": {"w": np.zeros(1)}}, {"image_size": IMAGE, "source": "dagger"})
    assert ev.load_policy(tmp_path / "old").tool_features is True


def test_policy_directory_prefers_sac(tmp_path):
    for name in ("policy_dagger", "policy_sac"):
        (tmp_path / name / "0").mkdir(parents=True)
    assert ev.find_policy_dir(tmp_path).name == "policy_sac"
    assert ev.find_policy_dir(tmp_path / "policy_dagger").name == "policy_dagger"


def _one_line_error(capsys, argv):
    code = eval_cli.main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    return err


def test_bad_designs_and_missing_checkpoint_exit_2_with_one_line(tmp_path, capsys):
    good = {
        "template": "linear",
        "start": 0.8,
        "angle": 0.0,
        "spacing": 0.02,
        "amplitude": 0.0,
        "wave": 0.0,
    }
    cases = {
        "broken.json": ("[{", "not valid JSON"),
        "zigzag.json": (json.dumps([{**good, "template": "zigzag"}]), "zigzag"),
        "far.json": (json.dumps([{**good, "start": 3.0}]), "design.start = 3.0"),
        "missing.json": (
            json.dumps([{k: v for k, v in good.items() if k != "spacing"}]),
            "spacing",
        ),
        "empty.json": ("[]", "holds no designs"),
    }
    for name, (text, expected) in cases.items():
        (tmp_path / name).write_text(text)
        err = _one_line_error(capsys, ["--policy", "expert", "--designs", str(tmp_path / name)])
        assert expected in err and name in err, err
    err = _one_line_error(capsys, ["--policy", "expert", "--designs", str(tmp_path / "no.json")])
    assert "does not exist" in err
    err = _one_line_error(capsys, ["--checkpoint", str(tmp_path / "nothing")])
    assert "python train.py --phase dagger --run-dir" in err
    err = _one_line_error(capsys, ["--episodes-per-design", "19", "--policy", "expert"])
    assert "episodes_per_design" in err
    err = _one_line_error(capsys, ["--compare", str(tmp_path), str(tmp_path)])
    assert "no report" in err
    err = _one_line_error(capsys, ["--policy", "nope"])
    assert "invalid choice" in err


def test_pybullet_backend_expert_smoke():
    cfg = ev.EvalConfig(
        policy="expert",
        backend="pybullet",
        n_designs=2,
        episodes_per_design=1,
        env=ENV,
        seed=1,
        snapshots=0,
    )
    result = ev.evaluate(cfg, ev.Policy("expert"), ev.eval_designs(cfg))
    r = result.report
    print(ev.format_report(r))
    _assert_report_keys(r)
    assert r["n_episodes"] == 2 and r["success_rate"] == 1.0
    assert r["settled_success_rate"] is None  # the reference does not release and settle
    assert r["device"].startswith("PyBullet")


@pytest.mark.slow
def test_full_wall_stops_each_wall_at_its_first_failure():
    # 4 walls in one chunk of WORLDS worlds (the compiled shape above); random fails brick 0
    result = _evaluate(ev.Policy("random"), n_designs=WORLDS, full_wall=True, snapshots=0)
    r = result.report
    _assert_report_keys(r, full_wall=True)
    assert r["n_episodes"] == WORLDS and r["n_designs"] == WORLDS  # one brick tried per wall
    assert r["walls_completed_rate"] == 0.0
    assert r["bricks_placed_per_wall"]["per_wall"] == [0] * WORLDS
    assert set(result.episodes.brick) == {0}
    for t in designs.TEMPLATES:
        assert r["per_template"][t]["bricks_placed_per_wall"]["mean"] == 0.0


@pytest.mark.slow
def test_proxy_camera_is_the_envs_own_image():
    """`--pybullet-image proxy` shows a trained policy in PyBullet the image the MJX env would
    render of the same state: at a reset (the post-pick arm, bricks 0..k-1 placed) the two are
    the same pixels."""
    from bricklax.sim import env as E
    from bricklax.sim import model
    from bricklax.sim.env_config import EnvConfig

    design_list = ev.eval_designs(dataclasses.replace(BASE, n_designs=1))
    k = 4
    benv = E.BrickEnv(design_list, EnvConfig(image_height=IMAGE, image_width=IMAGE))
    state = benv.reset_to(jax.random.PRNGKey(5), design_list[0].params, k)
    qpos = np.asarray(state.pipeline_state.qpos)
    camera = pybullet_runner.proxy_camera(design_list, IMAGE)(0, k)
    got = camera(qpos)
    np.testing.assert_array_equal(got, np.asarray(state.obs["image"]))
    # another arm pose gives another image (the camera follows the qpos it is given)
    mj = model.load_model()
    moved = qpos.copy()
    moved[model.scene_ids(mj).arm_qpos[0]] += 0.3
    assert (camera(moved) != got).any()


def test_pybullet_image_flag_is_validated_and_named():
    with pytest.raises(ValueError, match="pybullet_image"):
        ev.EvalConfig(pybullet_image="opengl")
    cfg = ev.EvalConfig(backend="pybullet", pybullet_image="proxy")
    out = ev.default_out(cfg, ev.Policy("trained", run_dir=Path("runs/x")), None)
    assert out == Path("runs/x/eval/report_pybullet_proxy_image.json")
    assert ev.default_out(cfg, ev.Policy("expert"), None).name == "report_pybullet.json"


def test_strict_wall_count_on_a_hand_made_wall():
    """Two whole walls settled within the paper's tolerance; one brick of the second is 12 mm
    off: both walls complete, one complete strict."""
    n = 18
    design = np.repeat([0, 1], n)
    strict = np.ones(2 * n)
    strict[n + 7] = 0.0
    metrics = {f: np.ones(2 * n) for f in ev.EPISODE_FIELDS}
    metrics["settled_strict_success"] = strict
    ep = ev.Episodes(design, np.tile(np.arange(n), 2), metrics, np.zeros((2 * n, 1)), {})
    np.testing.assert_array_equal(ev.strict_bricks_per_wall(ep, 2), [18, 17])
    block = report_lib.placed_block(np.array([18, 18]), ev.strict_bricks_per_wall(ep, 2))
    assert block["walls_completed_rate"] == 1.0
    assert block["walls_completed_rate_strict"] == 0.5


def test_report_gives_binomial_standard_errors():
    n = 400
    metrics = {f: np.zeros(n) for f in ev.EPISODE_FIELDS}
    metrics["success"][: n // 2] = 1.0
    ep = ev.Episodes(np.zeros(n, int), np.zeros(n, int), metrics, np.zeros((n, 1)), {})
    block = report_lib.metrics_block(ep, np.ones(n, bool), settled=True)
    assert block["standard_error"]["success_rate"] == pytest.approx(0.025)  # sqrt(.25 / 400)
    assert block["standard_error"]["success_rate_strict"] == 0.0
    assert set(block["standard_error"]) == {
        "success_rate", "success_rate_strict", "settled_success_rate",
        "settled_success_rate_strict"}
def test_settled_errors_are_shown_only_for_placed_bricks():
    nan = float("nan")
    assert ev.settled_label({"success": 1.0, "settled_success": 0.0})  # placed, tipped over
    assert not ev.settled_label({"success": 0.0, "settled_success": 0.0})  # never released
    assert not ev.settled_label({"success": 1.0, "settled_success": nan})  # pybullet


def test_cpu_chunks_report_at_least_once_a_minute():
    assert ev.default_worlds("gpu", 74) == 1024
    worlds = ev.default_worlds("cpu", 74)
    assert worlds == 16
    rate = ev.CPU_WORLD_STEPS_PER_S["mjx"]
    assert worlds * 74 / rate <= 60  # the slowest chunk: every world 74 steps
    assert ev.default_worlds("cpu", 210) == 4
    assert ev.default_worlds("cpu", 10_000) == 1
    hint = ev.cpu_time_hint(3600, 74, False)  # eval.py --unseen 200 says what it costs
    assert "up to 1.9 h" in hint and "--episodes-per-design 1" in hint
    assert ev.cpu_time_hint(200, 74, False) is None
    # the native engine: bigger chunks, and the whole --unseen 200 needs no warning
    native = ev.default_worlds("cpu", 74, "native")
    assert native == 256 and native * 74 / ev.CPU_WORLD_STEPS_PER_S["native"] <= 60
    assert ev.cpu_time_hint(3600, 74, False, "native") is None
    assert ev.default_worlds("cpu", 74, "pybullet") == 16  # eval.py --backend pybullet


def test_the_report_names_the_engine():
    cfg = dataclasses.replace(BASE, env=dataclasses.replace(BASE.env, engine="auto"))
    with pytest.raises(ValueError, match="resolve_engine"):
        ev.engine_of(cfg)  # "auto" is resolved once, where the evaluation starts
    resolved = ev.resolve_engine(cfg)
    assert resolved.env.engine == "native" and ev.resolve_engine(resolved) is resolved
    assert ev.engine_of(resolved) == "native" and ev.engine_label(resolved) == "MuJoCo (native)"
    assert ev.engine_of(dataclasses.replace(cfg, backend="pybullet")) == "pybullet"
    assert "engine" in ev.REPORT_KEYS


def _rows_of(n, success):
    rows = {k: np.zeros(n) for k in ev.EPISODE_FIELDS}
    rows["success"] = np.full(n, success)
    rows["strict_success"] = np.full(n, success)
    rows["timeout"] = 1.0 - rows["success"]
    return rows


def test_partial_report_of_the_episodes_done_so_far():
    cfg = dataclasses.replace(BASE, policy="expert")
    design_list = ev.eval_designs(cfg)
    progress = ev.Progress(WORLDS)
    empty = ev.partial_report(cfg, ev.Policy("expert"), design_list, progress)
    assert empty["partial"] is True and empty["n_episodes"] == 0
    assert empty["success_rate"] is None and empty["n_episodes_planned"] == WORLDS
    assert "0/4 episodes" in progress.line()
    progress.mark_compiled()
    progress.add([1, 1], [3, 0], _rows_of(2, 1.0), np.zeros((2, 9)))
    line = progress.line()
    assert "2/4 episodes (50.0%)" in line and "success 100.0%, strict 100.0% so far" in line
    assert "ETA" in line
    report = ev.partial_report(cfg, ev.Policy("expert"), design_list, progress)
    assert report["partial"] is True and report["n_episodes"] == 2
    assert report["success_rate"] == 1.0 and report["timeout_rate"] == 0.0
    assert report["per_template"]["curvilinear"]["n_episodes"] == 2
    assert ev.Progress(4).episodes() is None
    assert list(progress.episodes().brick) == [0, 3]  # ordered by design, then brick
    assert "PARTIAL: interrupted after 2 of 4 episodes" in ev.format_report(report)


@pytest.mark.slow
def test_ctrl_c_writes_the_partial_report_and_exits_130(tmp_path):
    """eval.py in a subprocess, interrupted after its first progress line: within seconds it
    exits 130 with the report of the chunk that finished, marked partial."""
    out = tmp_path / "report.json"
    argv = [sys.executable, "eval.py", "--policy", "expert", "--unseen", str(N_DESIGNS),
            "--episodes-per-design", str(2 * PER_DESIGN), "--worlds", str(WORLDS),
            "--image-size", str(IMAGE), "--seed", "3", "--snapshots", "0", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    proc = subprocess.Popen(argv, cwd=Path(__file__).parents[2], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if "chunk 1/2" in line:
                assert "episodes (50.0%)" in line and "so far" in line and "ETA" in line, line
                proc.send_signal(signal.SIGINT)
                t0 = time.perf_counter()
                break
        rest, _ = proc.communicate(timeout=60)
        stopped_in = time.perf_counter() - t0
    finally:
        proc.kill()
    text = "".join(lines) + rest
    print(text)
    assert proc.returncode == 130, text
    # a bound, not a timing: the chunk in flight is abandoned rather than run out (a chunk takes
    # minutes); 30 s leaves room for a loaded 2-core machine, where 10 s was once exceeded
    assert stopped_in < 30, stopped_in
    report = json.loads(out.read_text())
    assert report["partial"] is True
    assert report["n_episodes"] == WORLDS and report["n_episodes_planned"] == 2 * WORLDS
    assert "interrupted: wrote the partial report" in text


def test_a_policy_directory_outside_a_run(tmp_path, monkeypatch):
    """pretrained/<name>: a policy folder of its own loads, its reports go to runs/<name>, and
    a config.json shipped inside it names the training split to exclude."""
    monkeypatch.chdir(tmp_path)
    _tiny_trained_checkpoint(tmp_path / "run")
    shipped = tmp_path / "pretrained" / "tiny"
    shipped.parent.mkdir()
    (tmp_path / "run" / "policy_dagger").rename(shipped)
    (tmp_path / "run" / "config.json").rename(shipped / "config.json")
    policy = ev.load_policy(Path("pretrained/tiny"))
    assert policy.image_size == IMAGE and policy.trained_by == "dagger"
    assert policy.run_dir == Path("runs/tiny")
    assert ev.default_out(BASE, policy, None) == Path("runs/tiny/eval/report.json")
    assert ev.split_of_policy(policy) == {"split_seed": 0, "train_designs_per_template": 100}


def test_an_older_run_directory_names_its_split_and_env(tmp_path):
    """A run written before config.json (dagger_config.json, the env's fields flat) is read:
    its split for the unseen designs, its env rebuilt as the nested tree."""
    flat = {**{k: v for k, v in dataclasses.asdict(dagger.DaggerConfig()).items() if k != "env"},
            "image_size": 32, "max_steps": 50, "wall_contacts": "kinematic", "integrator": "",
            "substeps": 4, "success": "paper", "seed": 7, "designs_per_template": 9}
    checkpoint.save_json(tmp_path / "dagger_config.json", flat)
    assert ev.split_of_run(tmp_path) == {"split_seed": 7, "train_designs_per_template": 9}
    cfg = rundir.phase_config(tmp_path, "dagger", dagger.DaggerConfig)
    assert (cfg.image_size, cfg.env.max_steps, cfg.env.wall_contacts) == (32, 50, "kinematic")
    assert cfg.env.substeps * cfg.env.physics_dt == pytest.approx(networks.CONTROL_DT)


def test_eval_flags_and_set_reach_the_config():
    args = eval_cli.parse_args(["--policy", "expert", "--image-size", "32", "--success",
                                "strict", "--worlds", "8", "--set", "env.rest_speed=0.01",
                                "--set", "snapshots=0"])
    cfg, policy, _, _ = eval_cli.build(args)
    assert policy.source == "expert" and cfg.worlds == 8 and cfg.snapshots == 0
    assert (cfg.env.image_height, cfg.env.image_width, cfg.env.success) == (32, 32, "strict")
    assert cfg.env.rest_speed == 0.01 and cfg.env.settle_steps == 10 and not cfg.env.auto_reset
    assert cfg.env.engine == "native"  # "auto" resolved once, on this CPU


def test_eval_bad_set_is_one_line_exit_2(capsys):
    err = _one_line_error(capsys, ["--policy", "expert", "--set", "env.rest_sped=1"])
    assert "env.rest_sped" in err and "env.rest_speed" in err
    err = _one_line_error(capsys, ["--policy", "expert", "--set", "worlds=many"])
    assert "worlds='many' is not an int" in err
