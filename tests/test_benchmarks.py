"""The benchmark scripts' pure helpers (the scripts themselves run on a GPU, not in CI)."""

import numpy as np
import pytest

from benchmarks.dagger_pipeline import expert_config, failure_summary, parse_overrides
from benchmarks.dagger_sweep import parse_variant, split_expert, table


def test_overrides_and_variants_parse():
    assert parse_overrides(["a=1", "b=0.5", "c=true", "d=kinematic"]) == {
        "a": 1, "b": 0.5, "c": True, "d": "kinematic"
    }
    assert parse_variant("base") == ("base", {})
    name, over = parse_variant("g:updates_per_chunk=2000,expert.align_pos_low=0.012")
    assert name == "g" and over == {"updates_per_chunk": 2000, "expert.align_pos_low": 0.012}
    rest, expert = split_expert(over)
    assert rest == {"updates_per_chunk": 2000}
    assert expert.align_pos_low == 0.012 and expert.align_pos == 0.02  # the rest default
    with pytest.raises(ValueError, match="no name"):
        parse_variant(":a=1")
    with pytest.raises(ValueError, match="bogus"):
        expert_config({"bogus": 1})


def test_failure_summary_reads_only_the_failures():
    last = {
        "pos": np.array([0.001, 0.10, 0.30, 0.5]),
        "ang": np.array([0.1, 3.0, 20.0, 1.0]),
        "speed": np.array([0.0, 0.05, 0.07, 0.0]),
        "steps": np.array([30.0, 64.0, 64.0, 12.0]),
        "timeout": np.array([0.0, 1.0, 1.0, 0.0]),
        "collision": np.array([0.0, 0.0, 0.0, 1.0]),
    }
    out = failure_summary(last)
    assert out["timeout_pos_err_m"] == pytest.approx(0.20)  # median of 0.10 and 0.30
    assert out["timeout_speed_m_s"] == pytest.approx(0.06)
    assert out["timeout_in_tolerance"] == 0.5  # 0.10 m / 3 deg is inside, 0.30 m is not
    assert out["collision_mean_step"] == 12.0
    assert failure_summary({**last, "timeout": np.zeros(4), "collision": np.zeros(4)}) == {}


def test_sweep_table_has_a_row_per_variant():
    pool = {"success_rate": 0.5, "strict_success_rate": 0.25, "collision_rate": 0.1,
            "timeout_rate": 0.4, "timeout_pos_err_m": 0.05}
    text = table({"a": {"train_s": 12.0, "iterations": 3, "train": pool, "unseen": pool}})
    lines = text.splitlines()
    assert len(lines) == 3 and lines[2].startswith("| a | 12 | 3 | 0.500 | 0.250")
    assert lines[0].count("|") == lines[2].count("|")
    assert "nan" in lines[2]  # a column the run did not produce is shown as nan, not dropped


def test_physics_variants_change_what_they_name():
    import mujoco

    from benchmarks.physics_throughput import VARIANTS, build

    models = {v: build(v) for v in VARIANTS}
    base = models["default"]
    assert base.npair == 0 and base.opt.iterations == 20
    assert models["fusestatic"].nbody == base.nbody - 3  # base_link, flange, tool0
    walls_gone = models["no-wall-bodies"]
    assert walls_gone.nbody == base.nbody - 18 and walls_gone.nmocap == 0
    assert models["solver-1"].opt.iterations == models["solver-1"].opt.ls_iterations == 1
    assert models["no-constraints"].opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    fast = models["implicitfast-10ms"]
    assert fast.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert fast.opt.timestep == 0.01
    with pytest.raises(ValueError, match="unknown variant"):
        build("bogus")


def test_sweep_keeps_going_past_a_failure_and_tables_it(capsys):
    from benchmarks.sweep import print_table, run_variants

    def measure(n, variant):
        if n > 2:
            raise MemoryError("out of memory\nat size")
        return {"worlds": n, "variant": variant, "rate": 10.0 * n}

    rows = run_variants([1, 4], ["a", "b"], measure, skip=lambda n, v: v == "b" and n == 1)
    assert [(r["worlds"], r["variant"]) for r in rows] == [(1, "a"), (4, "a"), (4, "b")]
    assert rows[1]["error"] == "out of memory"
    print_table("device: test", rows, [("rate", lambda r: f"{r['rate']:.0f}"), ("x", lambda r: "")])
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-5] == "| worlds | variant | rate | x |"
    assert lines[-4] == "|---:|---|---:|---:|"
    assert lines[-3] == "| 1 | a | 10 |  |"
    assert lines[-2] == lines[-1].replace("| b |", "| a |") == "| 4 | a | out of memory |  |"


def test_env_variants_parse_into_env_configs():
    from benchmarks.env_throughput import VARIANTS, parse_variant
    from bricklax import designs
    from bricklax import env as E

    for name in VARIANTS:  # every listed variant is a valid EnvConfig
        E.EnvConfig(**parse_variant(name)["env"])
    spec = parse_variant("kinematic+image+policy-bf16+unfused+solver2+reach/pallas")
    assert spec["policy"] == "bfloat16" and spec["reach"]
    assert spec["env"] == {"wall_contacts": "kinematic", "render": True, "render_method": "pallas",
                           "fuse_static": False, "solver_iterations": 2}
    plain = parse_variant("physics")
    assert plain["policy"] is False and not plain["reach"]
    assert plain["env"] == {"wall_contacts": "physics", "render": False, "render_method": "auto",
                            "solver_iterations": 0}  # fuse_static: EnvConfig's default
    assert parse_variant("kinematic+fused")["env"]["fuse_static"]
    longer = parse_variant("kinematic+implicit+sub4")["env"]
    assert longer["integrator"] == "implicitfast" and longer["substeps"] == 4
    assert E.BrickEnv(designs.training_pool().designs[:1],
                      E.EnvConfig(**longer)).control_dt == pytest.approx(0.04)
    for bad in ("kinematc+image", "kinematic+imag", "kinematic/warp", "kinematic+solver0",
                "kinematic+fused+unfused", "kinematic+sub0"):
        with pytest.raises(ValueError, match="unknown"):
            parse_variant(bad)


def test_reach_actions_put_the_tcp_at_each_worlds_target():
    """benchmarks.poses: each world's action is its own placement pose, inside the range."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from benchmarks.poses import reach_actions
    from bricklax import designs
    from bricklax import env as E
    from bricklax.expert.core import ArmChain

    env = E.BrickEnv(designs.training_pool(2).designs,
                     E.EnvConfig(image_height=16, image_width=16, render=False,
                                 wall_contacts="kinematic"))
    state = E.reset_batch(env, jax.random.PRNGKey(3), 3)
    actions = np.asarray(jax.jit(lambda s: reach_actions(env, s))(state))
    assert actions.shape == (3, E.ACTION_SIZE) and np.all(np.abs(actions) <= 1.0)
    chain = ArmChain(env.mj_model, env.ids)
    targets = np.asarray(state.info["target_pos"])
    assert len({tuple(t) for t in np.round(targets, 4)}) == 3  # three different targets
    for a, target in zip(actions, targets, strict=True):
        pos, _, _ = chain.tcp(E.denormalize_joints(jnp.asarray(a)))
        assert np.linalg.norm(np.asarray(pos) - target) < 0.01
