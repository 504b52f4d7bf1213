import csv
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import train
from benchmarks.common import teacher_factory
from bricklax import checkpoint, config
from bricklax.learn import dagger, networks, replay, residual, rundir, sac
from bricklax.learn.sac import residual_train
from bricklax.learn.train_config import train_env
from bricklax.sim import designs, rollout
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch

# ----- losses and the update on stub networks (a linear actor and two linear critics) ----------


def _actor_apply(p, obs):
    mean = obs["state"] @ p["w"]
    return mean, jnp.broadcast_to(p["log_std"], mean.shape)


def _q_apply(p, obs, action):
    return jnp.concatenate([obs["state"], action], -1) @ p["w"]  # (..., 2)


def _prior_apply(p, obs):
    return jnp.tanh(obs["state"] @ p["w"])


ACTOR = {"w": jnp.array([[0.5], [-0.2]]), "log_std": jnp.array([-1.0])}
CRITIC = {"w": jnp.array([[1.0, 0.5], [-1.0, 0.2], [0.3, -0.4]])}
TARGET = {"w": jnp.array([[0.8, 0.6], [-0.9, 0.1], [0.2, -0.3]])}


def _batch():
    obs = {"state": jnp.array([[1.0, 0.0], [0.5, -1.0], [0.0, 2.0]])}
    nxt = {"state": jnp.array([[0.2, 0.1], [1.0, 1.0], [-0.5, 0.5]])}
    return replay.Batch(
        obs=obs,
        action=jnp.array([[0.1], [-0.3], [0.6]]),
        reward=jnp.array([-0.5, -1.0, 1.0]),
        discount=jnp.array([1.0, 0.0, 0.0]),
        next_obs=nxt,
        weight=jnp.array([1.0, 1.0, 0.0]),
        absorbing=jnp.array([0.0, 1.0, 0.0]),
    )


def _sample(mean, log_std, key):
    """The tanh-Gaussian sample written out in numpy (same noise as the library's)."""
    eps = np.asarray(jax.random.normal(key, mean.shape))
    u = mean + np.exp(log_std) * eps
    log_prob = -0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi) - np.log(1 - np.tanh(u) ** 2)
    return np.tanh(u), log_prob.sum(-1)


def _np(tree):
    return jax.tree.map(np.asarray, tree)


def test_critic_loss_by_hand():
    b, key, gamma, alpha = _batch(), jax.random.PRNGKey(3), 0.9, 0.2
    loss, aux = sac.critic_loss(CRITIC, TARGET, ACTOR, alpha, b, key, _actor_apply, _q_apply, gamma)
    a, p, c, t = _np(ACTOR), _np(b), _np(CRITIC)["w"], _np(TARGET)["w"]
    next_action, next_logp = _sample(p.next_obs["state"] @ a["w"], a["log_std"], key)
    q_next = (np.concatenate([p.next_obs["state"], next_action], -1) @ t).min(-1)
    y = p.reward + gamma * p.discount * (q_next - alpha * next_logp)
    y[1] = p.reward[1] / (1 - gamma)  # the absorbing end (a collision): its cost repeats
    q = np.concatenate([p.obs["state"], p.action], -1) @ c
    per = 0.5 * ((q - y[:, None]) ** 2).sum(-1)
    assert float(loss) == pytest.approx((per * p.weight).sum() / 2.0, rel=1e-5)
    assert float(aux["q_mean"]) == pytest.approx((q.mean(-1) * p.weight).sum() / 2, rel=1e-5)


@pytest.mark.parametrize("bc_weight", [0.0, 0.7])
def test_actor_loss_by_hand(bc_weight):
    b, key, alpha = _batch(), jax.random.PRNGKey(4), 0.3
    prior = jnp.array([[0.2], [0.0], [-0.5]])
    loss, aux = sac.actor_loss(
        ACTOR, CRITIC, alpha, b, key, _actor_apply, _q_apply, prior, bc_weight
    )
    a, p, c = _np(ACTOR), _np(b), _np(CRITIC)["w"]
    mean = p.obs["state"] @ a["w"]
    action, logp = _sample(mean, a["log_std"], key)
    q = (np.concatenate([p.obs["state"], action], -1) @ c).min(-1)
    sac_part = ((alpha * logp - q) * p.weight).sum() / 2
    bc = (((np.tanh(mean) - np.asarray(prior)) ** 2).sum(-1) * p.weight).sum() / 2
    q_scale = (np.abs(q) * p.weight).sum() / 2
    assert float(aux["bc_error"]) == pytest.approx(bc, rel=1e-5)
    assert float(loss) == pytest.approx(sac_part + bc_weight * q_scale * bc, rel=1e-5)
    np.testing.assert_allclose(np.asarray(aux["log_prob"]), logp, rtol=1e-5)


def test_alpha_loss_by_hand():
    log_prob, weight = jnp.array([-1.0, -3.0, 5.0]), jnp.array([1.0, 1.0, 0.0])
    loss, grad = jax.value_and_grad(sac.alpha_loss)(jnp.log(0.5), log_prob, weight, -2.0)
    # entropies 1 and 3 against the target -2: gaps 3 and 5, mean 4, times alpha 0.5
    assert float(loss) == pytest.approx(2.0)
    assert float(grad) == pytest.approx(2.0)  # positive: above the target, alpha shrinks


def _learner(cfg):
    opts = sac.make_optimizers(cfg)
    return sac.init_learner(ACTOR, CRITIC, cfg, opts, prior={"w": ACTOR["w"]}), opts


def test_update_freezes_actor_in_warmup_and_moves_targets_by_tau():
    cfg = sac.SacConfig(tau=0.05, critic_warmup_steps=2)
    ln, opts = _learner(cfg)
    update = jax.jit(sac.make_update(_actor_apply, _q_apply, _prior_apply, cfg, opts))
    b = _batch()
    for i in range(4):
        before = ln
        ln, m = update(ln, b, jax.random.PRNGKey(i), jnp.int32(2), jnp.float32(0.5))
        assert int(ln.grad_steps) == i + 1 and float(m["nonfinite_updates"]) == 0.0
        frozen = i < 2
        same_actor = all(
            np.array_equal(x, y)
            for x, y in zip(jax.tree.leaves(ln.actor), jax.tree.leaves(before.actor), strict=True)
        )
        assert same_actor == frozen
        assert (float(ln.log_alpha) == float(before.log_alpha)) == frozen
        assert not np.array_equal(ln.critic["w"], before.critic["w"])  # critics always learn
        expected = (1 - cfg.tau) * before.target_critic["w"] + cfg.tau * ln.critic["w"]
        np.testing.assert_allclose(ln.target_critic["w"], expected, rtol=1e-6, atol=1e-7)
    # a non-finite batch changes nothing and is counted
    bad = b._replace(reward=b.reward.at[0].set(jnp.nan))
    after, m = update(ln, bad, jax.random.PRNGKey(9), jnp.int32(2), jnp.float32(0.5))
    assert float(m["nonfinite_updates"]) == 1.0 and int(after.grad_steps) == 4
    for x, y in zip(jax.tree.leaves(after), jax.tree.leaves(ln), strict=True):
        np.testing.assert_array_equal(x, y)


def test_config_validation_and_presets():
    with pytest.raises(ValueError, match="n_worlds"):
        sac.SacConfig(n_worlds=0)
    with pytest.raises(ValueError, match="tau"):
        sac.SacConfig(tau=0.0)
    with pytest.raises(ValueError, match="EnvConfig.integrator"):
        sac.SacConfig(env=train_env(integrator="rk4"))
    env_cfg = sac.config_from_args(
        "cpu", {"env.integrator": "implicitfast", "env.substeps": "4", "env.physics_dt": "0.01"}
    ).env
    assert env_cfg.integrator == "implicitfast" and env_cfg.physics_dt == pytest.approx(0.01)
    assert sac.SacConfig().env.reward == "placement" and sac.SacConfig().env.success == "paper"
    assert (sac.PRESETS["paper"].env.success, sac.PRESETS["paper"].env.reward) == ("paper",) * 2
    with pytest.raises(ValueError, match="unknown SAC"):
        sac.config_from_args("cpu", {"episods": 3})
    cfg = sac.config_from_args("gpu", {"n_worlds": 512, "seed": None})
    assert cfg.n_worlds == 512 and cfg.image_size == 64 and cfg.target_entropy == -6.0
    assert sac.SacConfig().critic_warmup_steps == 5000 and sac.SacConfig().episodes == 1300
    assert sac.PRESETS["smoke"].image_size == 24 and sac.PRESETS["smoke"].n_worlds == 8
    exact = sac.PRESETS["exact"]  # a fine-tuning run in the exact cell: the paper's 1300
    assert (exact.image_size, exact.n_worlds, exact.episodes) == (24, 64, 1300)
    assert exact.env.wall_contacts == dagger.PRESETS["exact"].env.wall_contacts
    cpu = sac.PRESETS["cpu"]  # the default fine-tunes the default DAgger policy's cell
    assert cpu.env.uncertainty == dagger.PRESETS["cpu"].env.uncertainty
    assert cpu.env.cameras == dagger.PRESETS["cpu"].env.cameras and cpu.episodes == 5000


# ----- end to end on the CPU: a tiny DAgger run, SAC fine-tuning from it, the baseline ---------

# the shapes of tests/learn/test_dagger.py's config (its compiled iteration is then in the
# cache), one round of episodes per phase
DCFG = dagger.DaggerConfig(
    env=train_env(16, max_steps=40),
    n_worlds=4,
    bc_episodes=4,
    dagger_episodes=4,
    chunk_steps=20,
    updates_per_chunk=48,
    batch_size=64,
    dataset_capacity=1024,
    designs_per_template=2,
    checkpoint_every_s=0.0,
)
SCFG = sac.SacConfig(
    env=train_env(16, max_steps=40, reward="precision"),
    n_worlds=4,
    episodes=4,
    critic_warmup_steps=20,
    chunk_steps=10,
    updates_per_chunk=10,
    batch_size=32,
    replay_capacity=1024,
    designs_per_template=2,
    checkpoint_every_s=0.0,
    method="full",  # the paper's fine-tuning of the whole actor (the residual: RCFG)
)
RCFG = dataclasses.replace(SCFG, method="residual", env=train_env(16, max_steps=40),
                           critic_warmup_steps=5, residual_ramp_steps=10, demo_rows=4)
EVAL_WORLDS, EVAL_SEED = 4, 11


def _evaluator(cfg, n_worlds):
    """Deterministic actions on the training pool, a fixed seed, params as an argument (one
    compile for every policy): EpisodeStats rates of `max_steps` steps with auto-reset."""
    pool = designs.training_pool(cfg.designs_per_template, seed=cfg.seed).designs
    env = E.BrickEnv(pool, cfg.env)
    module = networks.policy_module()

    @jax.jit
    def run(params):
        key = jax.random.PRNGKey(EVAL_SEED)
        state = reset_batch(env, key, n_worlds)
        policy = dagger.policy_fn(params, module)
        return rollout.rollout(env, policy, state, jnp.zeros(n_worlds), key, cfg.env.max_steps)[2]

    return lambda params: run(params).rates()


def _rows(run_dir):
    with (run_dir / "metrics_sac.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def dagger_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("sac_from_dagger")
    dagger.train(DCFG, teacher_factory, run_dir)
    return run_dir


@pytest.fixture(scope="module")
def finetuned(dagger_run):
    params, spec = rundir.dagger_policy(dagger_run)
    out = sac.train(SCFG, dagger_run, policy_params=params, parent_spec=spec)
    return dagger_run, params, out


@pytest.mark.slow
def test_finetuning_runs_end_to_end_and_keeps_the_dagger_policy(finetuned):
    run_dir, dagger_params, out = finetuned
    rows = _rows(run_dir)
    assert float(rows[-1]["episodes"]) >= SCFG.episodes
    assert rows[0]["phase"] == "warmup" and rows[-1]["phase"] == "sac"
    assert out["grad_steps"] == len(rows) * SCFG.updates_per_chunk
    assert all(np.isfinite(float(r["critic_loss"])) for r in rows)
    assert all(float(r["nonfinite_updates"]) == 0 for r in rows)
    for name in ("metrics.csv", "learning_curve_sac.png", "config.json"):
        assert (run_dir / name).exists()
    trees = rundir.read_config(run_dir)
    assert config.from_dict(sac.SacConfig, trees["sac"]) == SCFG and not trees["sac"]["baseline"]
    assert config.from_dict(dagger.DaggerConfig, trees["dagger"]) == DCFG  # kept beside it
    params, spec = rundir.load_policy(run_dir / "policy_sac", "")
    assert spec.trained_by == "sac" and spec.image_size == SCFG.image_size
    # a fine-tuned policy keeps its DAgger policy's contract: what it learnt under first
    _, parent = rundir.dagger_policy(run_dir)
    assert spec == sac.policy_spec(SCFG, parent) and spec.split == parent.split
    same = jax.tree.map(np.array_equal, params, out["params"])
    assert all(jax.tree.leaves(same))
    evaluate = _evaluator(SCFG, EVAL_WORLDS)
    before, after = evaluate(dagger_params), evaluate(out["params"])
    print("DAgger", before, "DAgger + SAC", after)
    assert after["success_rate"] >= before["success_rate"] - 0.05
    assert after["mean_return"] >= before["mean_return"] - 0.1 * abs(before["mean_return"])


@pytest.mark.slow
def test_resume_continues_to_the_same_parameters(finetuned, tmp_path):
    run_dir, dagger_params, out = finetuned
    sac.train(SCFG, tmp_path, policy_params=dagger_params, stop_after=2)
    assert len(_rows(tmp_path)) == 2
    resumed = sac.train(SCFG, tmp_path, policy_params=dagger_params, resume=True)
    assert [int(r["iteration"]) for r in _rows(tmp_path)] == [
        int(r["iteration"]) for r in _rows(run_dir)
    ]
    wall = [float(r["wall_s"]) for r in _rows(tmp_path)]  # counting on across the resume
    assert wall == sorted(wall) and resumed["wall_s"] >= wall[-1]
    assert resumed["wall_s"] - resumed["session_s"] >= wall[1] > 0  # the time before the kill
    same = jax.tree.map(lambda a, b: np.allclose(a, b, atol=1e-6), resumed["actor"], out["actor"])
    assert all(jax.tree.leaves(same))


@pytest.mark.slow
def test_baseline_runs_end_to_end_through_the_cli(tmp_path, capsys, monkeypatch):
    run_dir = tmp_path / "baseline"
    # the CLI builds its config from a preset: the test config's sizes, so nothing recompiles
    monkeypatch.setitem(sac.PRESETS, "cpu", dataclasses.replace(SCFG, episodes=1000))
    args = ["--phase", "sac", "--baseline", "--run-dir", str(run_dir), "--episodes", "4"]
    assert train.main(args) == 0
    rows = _rows(run_dir)
    assert {r["phase"] for r in rows} == {"sac"}  # no warm-up from scratch
    assert float(rows[-1]["episodes"]) >= 4
    _, spec = rundir.load_policy(run_dir / "policy_sac", "")
    assert spec == sac.policy_spec(SCFG)  # the baseline's contract is its own run's
    meta = checkpoint.Checkpointer(run_dir / "policy_sac").restore()[1]
    assert meta["baseline"] is True
    assert "[sac] done" in capsys.readouterr().out


def test_sac_without_dagger_policy_exits_2(tmp_path, capsys):
    assert train.main(["--phase", "sac", "--run-dir", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "python train.py --phase dagger --run-dir" in err
    with pytest.raises(checkpoint.CheckpointError, match="--phase sac"):
        sac.train(SCFG, tmp_path / "empty", resume=True)


@pytest.fixture(scope="module")
def residual_run(dagger_run, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("residual")
    params, spec = rundir.dagger_policy(dagger_run)
    return run_dir, params, spec, sac.train(RCFG, run_dir, policy_params=params,
                                            parent_spec=spec)


@pytest.mark.slow
def test_residual_finetuning_runs_end_to_end_on_the_frozen_policy(residual_run):
    run_dir, dagger_params, parent, out = residual_run
    rows = _rows(run_dir)
    assert float(rows[-1]["episodes"]) >= RCFG.episodes
    assert rows[0]["phase"] == "warmup" and rows[-1]["phase"] == "sac"
    assert out["grad_steps"] == len(rows) * RCFG.updates_per_chunk
    assert all(np.isfinite(float(r["critic_loss"])) for r in rows)
    bounds = [float(r["bound"]) for r in rows]  # ramped, then held
    assert bounds[0] == 0.0 and bounds == sorted(bounds) and bounds[-1] == RCFG.residual_bound
    params, spec = rundir.load_policy(run_dir / "policy_sac", "")
    assert spec == residual_train.policy_spec(RCFG, parent) and spec.residual_bound > 0
    # the base inside the saved policy is the DAgger policy, bit for bit
    same = jax.tree.map(np.array_equal, params["base"], dagger_params)
    assert all(jax.tree.leaves(same))
    # and evaluation's network acts within the bound of it
    obs = networks.dummy_observation(spec.image_shape)
    obs["state"] = obs["state"] + 0.1
    unit = networks.apply_policy(params, obs, residual.policy_module(spec), unit=True)
    base = networks.apply_policy(dagger_params, obs, networks.policy_module(parent), unit=True)
    assert float(jnp.max(jnp.abs(unit - base))) <= spec.residual_bound + 1e-6


@pytest.mark.slow
def test_residual_resume_continues_to_the_same_parameters(residual_run, tmp_path):
    run_dir, dagger_params, parent, out = residual_run
    sac.train(RCFG, tmp_path, policy_params=dagger_params, parent_spec=parent, stop_after=1)
    resumed = sac.train(RCFG, tmp_path, policy_params=dagger_params, parent_spec=parent,
                        resume=True)
    assert [r["iteration"] for r in _rows(tmp_path)] == [r["iteration"] for r in _rows(run_dir)]
    same = jax.tree.map(lambda a, b: np.allclose(a, b, atol=1e-6), resumed["actor"], out["actor"])
    assert all(jax.tree.leaves(same))
