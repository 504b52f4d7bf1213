import csv
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bricklax import checkpoint, config
from bricklax.learn import curves, dagger, loop, networks, replay, rundir
from bricklax.learn.dagger.train import policy_spec
from bricklax.learn.train_config import train_env
from bricklax.sim import contract, designs, rollout
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch
from bricklax.sim.env_config import DEFAULT_UNCERTAINTY, Uncertainty

# one tiny configuration for every run in this file, so the jitted iteration compiles once
# (later runs hit the persistent compilation cache)
CFG = dagger.DaggerConfig(
    env=train_env(16, max_steps=40), n_worlds=4, bc_episodes=6, dagger_episodes=4,
    chunk_steps=20, updates_per_chunk=48, batch_size=64, dataset_capacity=1024,
    designs_per_template=2, checkpoint_every_s=0.0,
)


def _teacher_factory(env):
    from bricklax.expert import make_expert_policy

    return make_expert_policy(env)


def _read_metrics(run_dir):
    with (run_dir / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def _log_to(lines):
    def log(line):
        print(line)
        lines.append(line)

    return log


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("dagger_full")
    lines = []
    out = dagger.train(CFG, _teacher_factory, run_dir, log=_log_to(lines))
    return run_dir, out, lines


@pytest.mark.slow
def test_full_run_writes_its_outputs_and_learns(full_run):
    run_dir, out, _ = full_run
    rows = _read_metrics(run_dir)
    assert [int(r["iteration"]) for r in rows] == list(range(1, len(rows) + 1))
    assert float(rows[-1]["episodes"]) >= CFG.bc_episodes + CFG.dagger_episodes
    assert {int(r["phase"]) for r in rows} == {1, 2}
    # the regression onto the expert's steps learns: within phase 1 (expert states only) the
    # loss falls; in phase 2 it rises again as the student's own, harder states are aggregated
    bc_losses = [float(r["loss"]) for r in rows if int(r["phase"]) == 1]
    assert bc_losses[-1] < 0.5 * bc_losses[0], bc_losses
    # phase 1 is the expert driving: its episodes succeed
    bc = [r for r in rows if int(r["phase"]) == 1 and curves.value(r, "success_rate") > 0]
    assert bc, "the expert never succeeded in phase 1"
    assert (run_dir / "learning_curve.png").stat().st_size > 10_000
    assert config.from_dict(dagger.DaggerConfig, rundir.read_config(run_dir)["dagger"]) == CFG
    params, spec = rundir.dagger_policy(run_dir)
    assert spec == dagger.policy_spec(CFG) and spec.image_size == CFG.image_size
    chex_equal = jax.tree.map(lambda a, b: np.array_equal(a, b), params, out["params"])
    assert all(jax.tree.leaves(chex_equal))


@pytest.mark.slow
def test_full_run_talks(full_run):
    """A line before the compile and its time after, an ETA on every iteration, and where the
    run passed its episode target (iterations are whole), one line."""
    _, out, lines = full_run
    text = "\n".join(lines)
    first = next(i for i, line in enumerate(lines) if "[dagger] it " in line)
    assert any("compiling the DAgger iteration" in line for line in lines[:first])
    assert any("compiled the DAgger iteration in" in line for line in lines[:first])
    iterations = [line for line in lines if "[dagger] it " in line]
    assert len(iterations) == out["iterations"]
    assert all("ETA" in line for line in iterations)
    total = CFG.bc_episodes + CFG.dagger_episodes
    assert f"target of {total}" in text or f"reached its {total} episodes" in text
    assert "the student drives from here" in text


@pytest.mark.slow
def test_trained_policy_beats_the_untrained_one(full_run):
    run_dir, out, _ = full_run
    pool = designs.training_pool(CFG.designs_per_template, seed=CFG.seed).designs
    env = E.BrickEnv(pool, CFG.env)
    from bricklax.learn import networks
    from bricklax.sim import rollout

    module = networks.policy_module()
    untrained = networks.init_policy(jax.random.PRNGKey(123), (CFG.image_size,) * 2 + (4,))

    @jax.jit
    def evaluate(params, key):
        state = reset_batch(env, key, 8)
        _, _, stats = rollout.rollout(
            env, dagger.policy_fn(params, module), state, jnp.zeros(8), key, CFG.env.max_steps
        )
        return stats

    key = jax.random.PRNGKey(7)
    trained = evaluate(out["params"], key)
    baseline = evaluate(untrained, key)
    t, b = trained.rates(), baseline.rates()
    print("trained", t, "untrained", b)
    # closeness to the target: the trained policy's return beats the untrained one's
    assert t["mean_return"] > b["mean_return"]
    assert t["success_rate"] >= b["success_rate"]


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """One run stopped after iteration 2 as train.py's first Ctrl-C stops it (no periodic
    checkpoint is due, so the stop saves the one to resume from), then resumed to its end;
    what the stopped run left is read before the resume. The stop and the resume tests share
    it."""
    run_dir = tmp_path_factory.mktemp("dagger_stopped")
    cfg = dataclasses.replace(CFG, checkpoint_every_s=1e9)  # the same compiled iteration
    asks = iter([False, True])  # the stop request comes during iteration 2
    lines = []
    out = dagger.train(cfg, _teacher_factory, run_dir, log=_log_to(lines),
                       stop=lambda: next(asks))
    with checkpoint.Checkpointer(run_dir / "checkpoints" / "dagger") as c:
        latest, leaves = c.latest_step(), c.restore()[0]["leaves"]
    stopped = {"out": out, "lines": lines, "rows": _read_metrics(run_dir), "latest": latest,
               "policy": (run_dir / "policy_dagger").exists(), "leaves": leaves}
    resumed = dagger.train(cfg, _teacher_factory, run_dir, resume=True, log=print)
    return run_dir, stopped, resumed


@pytest.mark.slow
def test_a_stop_request_saves_a_checkpoint_to_resume_from(stopped_run):
    """train.py's first Ctrl-C: the phase ends after the current iteration with its state saved
    (here long before the periodic checkpoint is due), without the final policy."""
    _, stopped, _ = stopped_run
    assert stopped["out"]["stopped"] and stopped["out"]["iterations"] == 2
    assert stopped["latest"] == 2 and len(stopped["rows"]) == 2
    assert not stopped["policy"]
    assert "stopped after iteration 2" in stopped["lines"][-1]
    _assert_flat_dataset(stopped["leaves"], steps=2 * CFG.chunk_steps)


@pytest.mark.slow
def test_resume_continues_to_the_same_parameters(full_run, stopped_run):
    _, out, _ = full_run
    run_dir, _, resumed = stopped_run
    rows = _read_metrics(run_dir)
    assert [int(r["iteration"]) for r in rows] == list(range(1, len(rows) + 1))  # no dup/loss
    # wall_s keeps counting across the resume (the checkpoint carries the elapsed time)
    wall = [float(r["wall_s"]) for r in rows]
    assert wall == sorted(wall) and wall[2] > wall[1] > 0
    assert resumed["wall_s"] >= wall[-1]
    assert resumed["wall_s"] - resumed["session_s"] >= wall[1]  # the time before the stop
    same = jax.tree.map(lambda a, b: np.allclose(a, b, atol=1e-6), resumed["params"],
                        out["params"])
    assert all(jax.tree.leaves(same))


def _assert_flat_dataset(leaves, steps):
    """The checkpoint holds the dataset as the flat ring of before the time-major one did:
    image (C, H, W, 4), state (C, 17), label (C, 6), then size and ptr counted in entries; so
    checkpoints of either version restore into the other."""
    shapes = [tuple(np.shape(x)) for x in leaves]
    c_, s = CFG.capacity, CFG.image_size
    i = shapes.index((c_, s, s, 4))
    assert shapes[i:i + 5] == [(c_, s, s, 4), (c_, contract.STATE_DIM), (c_, contract.ACTION_DIM),
                               (), ()]
    entries = min(steps, c_ // CFG.n_worlds) * CFG.n_worlds
    assert int(leaves[i + 3]) == entries and int(leaves[i + 4]) == steps * CFG.n_worlds % c_


def test_resume_without_checkpoint_is_a_one_line_error(tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="train.py --phase dagger"):
        dagger.train(CFG, _teacher_factory, tmp_path / "empty", resume=True)
    with pytest.raises(checkpoint.CheckpointError, match="--phase dagger"):
        rundir.dagger_policy(tmp_path / "nothing")


def test_config_validation_and_presets():
    with pytest.raises(ValueError, match="n_worlds"):
        dagger.DaggerConfig(n_worlds=0)
    with pytest.raises(ValueError, match="beta_start"):
        dagger.DaggerConfig(beta_start=1.5)
    with pytest.raises(ValueError, match="EnvConfig.integrator"):
        dagger.DaggerConfig(env=train_env(integrator="rk4"))
    with pytest.raises(ValueError, match="EnvConfig.substeps"):
        dagger.DaggerConfig(env=train_env(substeps=0))
    with pytest.raises(ValueError, match="dagger.env.substeps x env.physics_dt"):
        dagger.DaggerConfig(env=train_env(substeps=4))  # 4 x 5 ms: not the control step
    with pytest.raises(ValueError, match="square images"):
        dagger.DaggerConfig(env=train_env(image_width=32))
    env_cfg = dagger.config_from_args(
        "cpu", {"env.integrator": "implicitfast", "env.substeps": 4, "env.physics_dt": 0.01}).env
    assert env_cfg.integrator == "implicitfast" and env_cfg.substeps == 4
    assert env_cfg.substeps * env_cfg.physics_dt == pytest.approx(networks.CONTROL_DT)
    with pytest.raises(ValueError, match="unknown"):
        dagger.config_from_args("cpu", {"n_wrlds": 3})
    cfg = dagger.config_from_args("gpu", {"n_worlds": 512, "seed": None})
    assert cfg.n_worlds == 512 and cfg.seed == dagger.PRESETS["gpu"].seed
    assert dagger.beta_schedule(CFG, 0) == (1, 1.0)
    assert dagger.beta_schedule(CFG, 6) == (2, 0.0)
    cfg = dataclasses.replace(CFG, beta_start=0.5)
    assert dagger.beta_schedule(cfg, 8) == (2, pytest.approx(0.25))


def test_dataset_ring_buffer():
    cfg = dataclasses.replace(CFG, dataset_capacity=8, n_worlds=4)
    data = dagger.empty_dataset(cfg)
    assert data.fields.image.shape == (2, 4, 16, 16, 4)  # time-major: 2 steps of 4 worlds
    keep = jnp.array([True, True, False, True])
    for step in range(3):
        obs = {"image": jnp.full((4, 16, 16, 4), step, jnp.uint8),
               "state": jnp.full((4, contract.STATE_DIM), float(step))}
        label = jnp.full((4, contract.ACTION_DIM), float(step)).at[2].set(jnp.nan)
        data = dagger.dataset_add(data, obs, label, keep)
    assert int(data.size) == 2 and int(data.ptr) == 1 and int(data.entries) == 8
    # the third step overwrote row 0; world 2 was not kept: zeros, never NaN
    np.testing.assert_array_equal(np.asarray(data.fields.label[0, :, 0]), [2.0, 2.0, 0.0, 2.0])
    np.testing.assert_array_equal(np.asarray(data.fields.label[1, :, 0]), [1.0, 1.0, 0.0, 1.0])
    assert np.all(np.isfinite(np.asarray(data.fields.label)))
    # the checkpoint layout is the flat (C, ...) ring of before, counters in entries
    flat = replay.to_flat(data)
    assert int(flat.size) == 8 and int(flat.ptr) == 4
    np.testing.assert_array_equal(np.asarray(flat.fields.label[:, 0]), [2, 2, 0, 2, 1, 1, 0, 1])
    back = replay.from_flat(flat, 4)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(data), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_demo_action_adds_noise_only_to_full_speed_steps():
    from bricklax.learn import networks

    n = 4096
    state = jnp.zeros((n, contract.STATE_DIM))
    step = jnp.asarray(networks.ACTION_STEP)
    fast = jnp.broadcast_to(0.98 / 1.25 * step, (n, 6))  # the expert at rated speed: unit 0.92
    slow = jnp.broadcast_to(0.01 * step, (n, 6))  # a descent's small step: unit 0.22
    key = jax.random.key(3)
    np.testing.assert_array_equal(dagger.demo_action(state, fast, key, 0.0), fast)
    np.testing.assert_array_equal(dagger.demo_action(state, slow, key, 0.5), slow)
    noisy = dagger.demo_action(state, fast, key, 0.5)
    rel = np.asarray((noisy - fast) / step)
    assert abs(rel.mean()) < 0.02
    np.testing.assert_allclose(rel.std(axis=0), 0.5, rtol=0.05)  # std 0.5 ACTION_STEP per joint
    # one joint at full speed is enough for the whole row to be perturbed
    mixed = slow.at[:, 2].set(fast[:, 2])
    assert bool(jnp.all(jnp.any(dagger.demo_action(state, mixed, key, 0.5) != mixed, axis=-1)))
    with pytest.raises(ValueError, match="demo_noise"):
        dataclasses.replace(CFG, demo_noise=-0.1)
    with pytest.raises(ValueError, match="augment_shift"):
        dataclasses.replace(CFG, augment_shift=5)  # image_size 16: at most 4


def test_the_cpu_preset_trains_the_vision_cell_and_the_smoke_preset_is_small():
    cpu, exact, smoke = (dagger.PRESETS[name] for name in ("cpu", "exact", "smoke"))
    # the default: the vision cell (the offset only the cameras see), the small encoder
    assert cpu.env.uncertainty == DEFAULT_UNCERTAINTY and cpu.env.cameras == "both"
    assert (cpu.encoder, cpu.image_size, cpu.n_worlds) == ("cnn3", 24, 64)
    assert (cpu.bc_episodes, cpu.dagger_episodes) == (2000, 4000)
    assert policy_spec(cpu).encoder == "cnn3"
    # the exact cell keeps its own preset and the vision preset its five-layer encoder
    assert exact.env.uncertainty == Uncertainty() and exact.env.cameras == "static"
    assert (exact.bc_episodes, exact.n_worlds, exact.image_size) == (1000, 64, 16)
    assert (exact.encoder, exact.updates_per_chunk) == ("cnn3", 48)
    vision = dagger.PRESETS["vision"]  # pretrained/dagger_vision's recipe
    assert (vision.encoder, vision.image_size, vision.updates_per_chunk) == ("cnn5", 32, 96)
    for preset in (cpu, exact):
        assert preset.env.success == "strict" and preset.lr_final_fraction == 1.0
        assert preset.env.engine == "auto"  # native MuJoCo on the CPU
    assert smoke.n_worlds == 8 and smoke.bc_episodes + smoke.dagger_episodes == 40
    with pytest.raises(ValueError, match="dagger.encoder"):
        dataclasses.replace(CFG, encoder="resnet")


def test_paper_preset_keeps_the_papers_budget_and_rule():
    paper, gpu = dagger.PRESETS["paper"], dagger.PRESETS["gpu"]
    assert (paper.bc_episodes, paper.dagger_episodes) == (1000, 700)
    assert paper.env.success == "paper" and gpu.env.success == "strict"
    assert (paper.image_size, gpu.env.wall_contacts) == (64, "kinematic")
    assert gpu.bc_episodes + gpu.dagger_episodes > paper.bc_episodes + paper.dagger_episodes
    with pytest.raises(ValueError, match="EnvConfig.success"):
        dagger.DaggerConfig(env=train_env(success="loose"))
    with pytest.raises(ValueError, match="lr_final_fraction"):
        dagger.DaggerConfig(lr_final_fraction=0.0)


def test_learning_rate_decays_on_a_cosine_over_the_episodes():
    cfg = dataclasses.replace(CFG, lr_final_fraction=0.1)
    total = cfg.bc_episodes + cfg.dagger_episodes
    assert dagger.learning_rate_scale(cfg, 0) == pytest.approx(1.0)
    assert dagger.learning_rate_scale(cfg, total / 2) == pytest.approx(0.55)
    assert dagger.learning_rate_scale(cfg, total) == pytest.approx(0.1)
    assert dagger.learning_rate_scale(cfg, 10 * total) == pytest.approx(0.1)
    assert dagger.learning_rate_scale(CFG, total / 2) == pytest.approx(1.0)  # default: constant
def test_an_iteration_without_ended_episodes_is_blank_not_zero(tmp_path):
    """No episode ended: the console shows "-", the csv cell is empty and the curve's reward
    and success panels leave the iteration out (a 0 would read as a measured failure)."""
    rates = loop.episode_rates(rollout.EpisodeStats.zeros())
    assert rates["episodes"] == 0.0
    for key in loop.EPISODE_RATES:
        assert math.isnan(rates[key])
    assert loop.fmt(rates["success_rate"], ".2f", 4) == "   -"
    assert loop.fmt(0.5, ".2f", 4) == "0.50"
    log = rundir.MetricsLog(tmp_path / "metrics.csv", None, dagger.METRIC_FIELDS)
    base = dict.fromkeys(dagger.METRIC_FIELDS, 0)
    ended = {**base, "episodes": 8.0, "phase": 1, "iteration": 1, "mean_return": -3.0,
             "success_rate": 0.5}
    empty = {**base, **rates, "episodes": 8.0, "phase": 1, "iteration": 2}
    log.append(ended)
    log.append(empty)
    rows = _read_metrics(tmp_path)
    assert rows[1]["success_rate"] == "" and rows[1]["mean_return"] == ""
    assert rows[1]["loss"] == "0"
    assert curves.points(rows, "success_rate") == ([8.0], [0.5])
    assert curves.points(rows, "loss") == ([8.0, 8.0], [0.0, 0.0])
    dagger.plot_learning_curve(rows, tmp_path / "curve.png", "DAgger")
    assert (tmp_path / "curve.png").stat().st_size > 1000


def test_target_note_says_when_a_phase_passed_its_target():
    assert loop.target_note("DAgger", 40, 40, 8, 20) == "DAgger reached its 40 episodes"
    note = loop.target_note("DAgger", 43, 40, 8, 20)
    assert "43 episodes, 3 past its target of 40" in note and "20 steps of 8 worlds" in note
