"""The benchmark scripts' pure helpers (the scripts themselves run on a GPU, not in CI)."""

from pathlib import Path

import numpy as np
import pytest

from benchmarks.common import expert_config, failure_summary, parse_overrides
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


def test_agreement_reads_fast_physics_and_spreads_gaps(capsys):
    from benchmarks import agreement

    fast = agreement.fast_physics("rigid", "implicitfast", "4")
    assert (fast.wall_contacts, fast.integrator, fast.substeps) == ("rigid", "implicitfast", 4)
    assert fast.physics_dt == pytest.approx(0.01)  # 4 physics steps per 40 ms control step
    gaps = agreement.spread([np.array([1.0, 3.0]), np.array([2.0])])
    assert gaps["median"] == 2.0 and gaps["max"] == 3.0 and gaps["p95"] == pytest.approx(2.9)
    with pytest.raises(SystemExit):
        agreement.main(["physics", "--fast", "rigid", "bogus", "4"])
    assert "--fast: EnvConfig.integrator" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        agreement.main(["engine", "--modes", "bogus"])

def test_physics_variants_change_what_they_name():
    import mujoco

    from benchmarks.physics_throughput import VARIANTS, build

    models = {v: build(v) for v in VARIANTS}
    base = models["default"]
    assert base.npair == 0 and base.opt.iterations == 20
    assert models["fusestatic"].nbody == base.nbody - 3  # base_link, flange, tool0
    walls_gone = models["no-wall-bodies"]
    # the 18 wall bricks go; the setting-out marks (mocap too) stay
    assert walls_gone.nbody == base.nbody - 18 and walls_gone.nmocap == base.nmocap - 18
    assert models["solver-1"].opt.iterations == models["solver-1"].opt.ls_iterations == 1
    assert models["no-constraints"].opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    fast = models["implicitfast-10ms"]
    assert fast.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert fast.opt.timestep == 0.01
    with pytest.raises(ValueError, match="unknown variant"):
        build("bogus")


def test_sweep_keeps_going_past_a_failure_and_tables_it(capsys):
    from benchmarks.common import print_table, run_variants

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
    from bricklax.sim import designs
    from bricklax.sim import env as E
    from bricklax.sim.env_config import EnvConfig

    for name in VARIANTS:  # every listed variant is a valid EnvConfig
        EnvConfig(**parse_variant(name)["env"])
    spec = parse_variant("kinematic+image+policy-bf16+unfused+solver2+reach/pallas")
    assert spec["policy"] == "bfloat16" and spec["reach"] and spec["first_conv"] == "plain"
    assert parse_variant("rigid+image+policy-bf16+s2d")["first_conv"] == "space_to_depth"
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
                      EnvConfig(**longer)).control_dt == pytest.approx(0.04)
    for bad in ("kinematc+image", "kinematic+imag", "kinematic/warp", "kinematic+solver0",
                "kinematic+fused+unfused", "kinematic+sub0"):
        with pytest.raises(ValueError, match="unknown"):
            parse_variant(bad)


@pytest.mark.slow
def test_reach_actions_put_the_tcp_at_each_worlds_target():
    """benchmarks.common.reach_actions: each world's action is its own placement pose, inside
    the range."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from benchmarks.common import reach_actions
    from bricklax.sim import contract, designs
    from bricklax.sim import env as E
    from bricklax.sim.batch import reset_batch
    from bricklax.sim.env_config import EnvConfig
    from bricklax.sim.kinematics import ArmChain

    env = E.BrickEnv(designs.training_pool(2).designs,
                     EnvConfig(image_height=16, image_width=16, render=False,
                               wall_contacts="kinematic"))
    state = reset_batch(env, jax.random.PRNGKey(3), 3)
    actions = np.asarray(jax.jit(lambda s: reach_actions(env, s))(state))
    assert actions.shape == (3, contract.ACTION_DIM) and np.all(np.abs(actions) <= 1.0)
    chain = ArmChain(env.mj_model, env.ids)
    targets = np.asarray(state.info["target_pos"])
    assert len({tuple(t) for t in np.round(targets, 4)}) == 3  # three different targets
    for a, target in zip(actions, targets, strict=True):
        pos, _, _ = chain.tcp(contract.denormalize_joints(jnp.asarray(a)))
        assert np.linalg.norm(np.asarray(pos) - target) < 0.01


def _x(name, ts, dur, pid, tid, **args):
    return {"ph": "X", "name": name, "ts": ts, "dur": dur, "pid": pid, "tid": tid, "args": args}


def _meta(pid, process, threads):
    return ([{"ph": "M", "pid": pid, "name": "process_name", "args": {"name": process}}]
            + [{"ph": "M", "pid": pid, "tid": tid, "name": "thread_name", "args": {"name": name}}
               for tid, name in threads.items()])


def test_trace_summary_counts_the_gpu_streams_once():
    """Kernels on the device's stream threads only: not the derived "XLA Ops" line that
    repeats them, nor the host's events; shares of the streams' busy time."""
    from benchmarks.common import markdown, summarize_trace

    events = (_meta(1, "/device:GPU:0", {7: "Stream #7(Kernel)", 9: "Stream #9(MemcpyD2D)",
                                         0xDEADBEEF + 5: "XLA Ops"})
              + _meta(701, "/host:CPU", {3: "tf_XLAPjRtCpuClient/1"})
              + [_x("loop_add_fusion_2", 0.0, 30.0, 1, 7, hlo_op="add_fusion.2"),
                 _x("sm90_gemm", 30.0, 50.0, 1, 7, hlo_op="custom-call.1"),
                 _x("loop_add_fusion_2", 80.0, 10.0, 1, 7, hlo_op="add_fusion.2"),
                 _x("MemcpyD2D", 95.0, 10.0, 1, 9),
                 _x("add_fusion.2", 0.0, 90.0, 1, 0xDEADBEEF + 5),
                 _x("add_fusion.2", 0.0, 500.0, 701, 3, hlo_op="add_fusion.2"),
                 {"ph": "i", "name": "marker", "ts": 1.0, "pid": 1, "tid": 7}])
    out = summarize_trace({"traceEvents": events}, top=2)
    assert out["source"] == "device" and out["events"] == 4 and out["ops"] == 3
    assert out["busy_us"] == 100.0 and out["span_us"] == 105.0
    assert [(op["name"], op["calls"], op["total_us"], op["share"]) for op in out["top"]] == [
        ("sm90_gemm", 1, 50.0, 0.5), ("loop_add_fusion_2", 2, 40.0, 0.4)]
    assert out["top"][1]["hlo_op"] == "add_fusion.2"
    assert {t["thread"] for t in out["threads"]} == {"Stream #7(Kernel)", "Stream #9(MemcpyD2D)"}
    lines = markdown(out, "one step").splitlines()
    assert lines[0].startswith("Top 2 of 3 ops, one step; device time")
    assert "0.10 ms busy over a" in lines[0]
    assert lines[4].startswith("| 1 | `sm90_gemm` | 1 | 0.050 | 50.0% | 50.0 |")


def test_trace_summary_falls_back_to_the_xla_thunks_on_the_host():
    """No device process (the CPU backend): the host events that carry an hlo_op, each by its
    self time, so a while loop does not count its body twice; the title says so."""
    from benchmarks.common import markdown, summarize_trace

    events = (_meta(701, "/host:CPU", {1: "python", 2: "tf_XLAEigen/1", 3: "tf_XLAEigen/2"})
              + [_x("PjitFunction(step)", 0.0, 200.0, 701, 1),
                 _x("while.4", 10.0, 100.0, 701, 2, hlo_op="while.4"),
                 _x("fusion.1", 20.0, 30.0, 701, 2, hlo_op="fusion.1"),
                 _x("end: fusion.1", 50.0, 1.0, 701, 2),
                 _x("fusion.1", 60.0, 40.0, 701, 2, hlo_op="fusion.1"),
                 _x("fusion.2", 10.0, 5.0, 701, 3, hlo_op="fusion.2")])
    out = summarize_trace({"traceEvents": events})
    assert out["source"] == "host" and out["events"] == 4
    totals = {op["name"]: op["total_us"] for op in out["top"]}
    assert totals == {"fusion.1": 70.0, "while.4": 30.0, "fusion.2": 5.0}
    assert out["busy_us"] == 105.0 and out["span_us"] == 100.0
    assert "no device events in this trace" in markdown(out).splitlines()[0]
    empty = summarize_trace({"traceEvents": events[:4]})
    assert empty["top"] == [] and empty["busy_us"] == 0.0
    assert "no XLA op events on the host either" in markdown(empty)


def test_hlo_sources_name_each_instruction_s_jax_op_and_line():
    from benchmarks.common import annotate, hlo_sources

    text = "\n".join([
        "HloModule jit_step, is_scheduled=true", "",
        "FileNames", '1 "/src/bricklax/sim/env.py"', '2 "/src/bricklax/sim/render.py"', "",
        "FunctionNames", '1 "step"', '2 "render_rgbd"', "",
        "FileLocations",
        "1 {file_name_id=1 function_name_id=1 line=304 end_line=304 column=1 end_column=9}",
        "2 {file_name_id=2 function_name_id=2 line=88 end_line=90 column=5 end_column=7}", "",
        "StackFrames", "1 {file_location_id=1 parent_frame_id=1}",
        "2 {file_location_id=2 parent_frame_id=1}", "",
        "ENTRY %main {",
        '  %add_fusion.2 = f32[4]{0} fusion(%p), kind=kLoop, calls=%fc, '
        'metadata={op_name="jit(step)/while/body/render/add" stack_frame_id=2}',
        '  ROOT %custom-call.1 = f32[4,4]{1,0} custom-call(%a, %b), '
        'metadata={op_name="jit(step)/dot_general" source_file="/x/policy.py" source_line=12}',
        "  %param = f32[4]{0} parameter(0)",
        "}",
    ])
    sources = hlo_sources(text)
    assert sources == {
        "add_fusion.2": {"op_name": "while/body/render/add", "source": "render.py:88"},
        "custom-call.1": {"op_name": "dot_general", "source": "policy.py:12"},
    }
    summary = {"top": [{"name": "sm90_gemm", "hlo_op": "custom-call.1"},
                       {"name": "add_fusion_2", "hlo_op": ""},
                       {"name": "unknown_kernel"}]}
    top = annotate(summary, sources)["top"]
    assert [op["source"] for op in top] == ["policy.py:12", "render.py:88", ""]


def test_env_rows_merge_by_variant_and_show_a_missing_peak_as_na():
    from benchmarks.env_throughput import COLUMNS, merge_reports, peak_gib, profile_dir

    assert peak_gib(None) is None and peak_gib({"bytes_in_use": 1}) is None
    assert peak_gib({"peak_bytes_in_use": 3 * 2**29}) == 1.5
    assert dict(COLUMNS)["peak GiB"]({"peak_gib": None}) == "n/a"
    assert profile_dir(Path("p"), 16, "kinematic+image/pallas") == Path(
        "p/16-kinematic+image@pallas")
    reports = [{"header": "device: a", "rows": [{"worlds": 4096, "variant": "v1"}]},
               {"header": "device: a", "rows": [{"worlds": 256, "variant": "v2"},
                                                {"worlds": 256, "variant": "v1",
                                                 "error": "out of memory"}]}]
    header, rows = merge_reports(reports)
    assert header == "device: a"
    assert [(r["worlds"], r["variant"]) for r in rows] == [(256, "v1"), (4096, "v1"), (256, "v2")]


@pytest.mark.slow
def test_env_throughput_profiles_one_step_on_the_cpu(tmp_path, capsys):
    """The real --profile flag at 2 worlds and a 16 px image: the row carries the top-ten
    table of one traced step (host thunks on the CPU), also written beside the trace."""
    import json

    from benchmarks.env_throughput import main

    out = tmp_path / "rows.json"
    assert main(["--worlds", "2", "--steps", "1", "--image", "16", "--variants",
                 "kinematic+image", "--profile", str(tmp_path / "prof"), "--out", str(out)]) == 0
    (row,) = json.loads(out.read_text())["rows"]
    prof = row["profile"]
    assert row["peak_gib"] is None and row["compile_s"] > 0
    assert prof["source"] == "host" and len(prof["top"]) == 10 and prof["busy_us"] > 0
    assert 0.0 < sum(op["share"] for op in prof["top"]) <= 1.0
    # every op is traced back to its jax op, except the copies and the like that XLA inserts
    # itself (no jax op behind them; one can rank in the top ten on a loaded machine)
    xla_own = {"copy", "bitcast", "tuple", "get-tuple-element", "parameter", "constant"}
    unnamed = [op for op in prof["top"]
               if not op["op_name"] and op["name"].split(".")[0] not in xla_own]
    assert len(unnamed) <= 1, unnamed  # a loaded machine has ranked one such op in the ten
    assert sum(op["share"] for op in prof["top"] if op["op_name"]) >= 0.8 * sum(
        op["share"] for op in prof["top"])
    assert (tmp_path / "prof" / "2-kinematic+image" / "summary.md").exists()
    text = capsys.readouterr().out
    assert "| n/a |" in text and "Top 10 of" in text and "no device events" in text
    assert main(["--tables", str(out)]) == 0
    assert f"| 2 | kinematic+image | {row['engine']} | scan |" in capsys.readouterr().out
    assert row["engine"].startswith("native/")  # "auto" on the CPU


@pytest.mark.slow
def test_dagger_profile_splits_the_iteration_into_its_collect_and_update(tmp_path, capsys):
    """The real script at 4 worlds and 16 px: the iteration, its COLLECT and UPDATE, and the
    parts alone, each row counted per iteration as the config runs them."""
    import json

    from benchmarks.dagger_profile import main

    out = tmp_path / "profile.json"
    assert main(["--preset", "smoke", "--repeats", "1", "--fill", "1", "--out", str(out),
                 "--set", "n_worlds=4", "chunk_steps=2", "updates_per_chunk=3", "batch_size=8",
                 "env.image_height=16", "env.image_width=16", "dataset_capacity=64"]) == 0
    result = json.loads(out.read_text())
    rows = {r["part"]: r for r in result["rows"]}
    assert result["in_loop"] == 3 and result["iteration_s"] > 0
    assert rows["UPDATE: one Adam step of 8 rows"]["per_iteration"] == 3
    assert rows["COLLECT: 2 steps of 4 worlds"]["per_iteration"] == 1
    assert rows["collect: teacher (IK expert)"]["per_iteration"] == 2
    assert all(r["ms_per_call"] > 0 for r in result["rows"][result["in_loop"]:])
    assert "| *each part alone, outside the loops:* |" in capsys.readouterr().out


def test_policy_at_step_writes_that_checkpoints_params(tmp_path, capsys):
    """benchmarks/diagnose/policy_at_step.py reads the params that lead a DAgger checkpoint's
    leaves and writes them as a policy that eval.py loads, with the step's episodes in
    config.json."""
    import jax
    import numpy as np

    from benchmarks.diagnose import policy_at_step
    from bricklax import checkpoint
    from bricklax import evaluation as ev
    from bricklax.learn import dagger, networks, rundir
    from bricklax.learn.train_config import train_env

    cfg = dagger.DaggerConfig(env=train_env(16))
    src = tmp_path / "src"
    rundir.write_config(src, "dagger", cfg)
    params = {s: networks.init_policy(jax.random.PRNGKey(s), (16, 16, 4)) for s in (1, 2)}
    with checkpoint.Checkpointer(src / "checkpoints" / "dagger") as c:
        for step, p in params.items():  # the params first, then the rest of a state
            state = dagger.DaggerState(p, (), np.zeros(4), np.ones(2), np.zeros((3, 5)),
                                       np.zeros(2, np.uint32))
            rundir.save_state(c, state, step, 100.0 * step, cfg, wall_s=60.0 * step)
    out = tmp_path / "out"
    assert policy_at_step.main([str(src), "1", str(out)]) == 0
    assert "iteration 1 (100 episodes, 1.0 min" in capsys.readouterr().out
    policy = ev.load_policy(out)
    for a, b in zip(jax.tree.leaves(policy.params), jax.tree.leaves(params[1]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert rundir.read_config(out)["dagger"]["checkpoint_of"]["episodes"] == 100.0
    assert policy_at_step.main([str(src), "7", str(tmp_path / "none")]) == 2
    assert "kept: [1, 2]" in capsys.readouterr().err


def test_lever_table_sets_each_row_against_the_first(tmp_path, capsys):
    import json

    from benchmarks import lever_table

    def report(strict, se):
        return {"success_rate": 0.99, "success_rate_strict": strict,
                "settled_success_rate_strict": 0.9, "settled_placed_rate": 0.8,
                "dropped_rate": 0.01, "n_episodes": 3600,
                "standard_error": {"success_rate": 0.001, "success_rate_strict": se,
                                   "settled_success_rate_strict": 0.003},
                "position_error_m": {"median": 0.0021}, "orientation_error_deg": {"median": 0.2}}

    for name, strict in (("a", 0.90), ("b", 0.95)):
        (tmp_path / name / "eval").mkdir(parents=True)
        (tmp_path / name / "eval" / "report.json").write_text(json.dumps(report(strict, 0.003)))
        (tmp_path / name / "metrics.csv").write_text("episodes,wall_s\n1,60\n2,600\n")
    assert lever_table.main([f"base={tmp_path / 'a'}", f"lever={tmp_path / 'b'}"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and "| base | 10.0 | 99.0% (0.10) | 90.0% (0.30) |" in lines[2]
    # (0.95 - 0.90) / hypot(0.003, 0.003) = 11.8 standard errors; settled strict unchanged
    assert "| +11.8 SE | +0.0 SE | 80.0% | 1.0% | 2.10 mm / 0.20 deg | 3,600 |" in lines[3]
    assert lever_table.main([f"x={tmp_path / 'none'}"]) == 2
    assert "run `python eval.py" in capsys.readouterr().err


def test_settle_failures_reads_the_pose_in_the_bricks_frame():
    from scipy.spatial.transform import Rotation

    from benchmarks.diagnose.settle_failures import course_place, kind_of, relative_pose

    yaw = Rotation.from_euler("z", 30, degrees=True)
    target_q = np.roll(yaw.as_quat(), 1)  # wxyz
    # 5 mm along the brick's length, 3 deg more yaw, and the brick upside down (its symmetry)
    pos = yaw.apply([0.005, 0.0, 0.0]) + np.array([1.0, 0.0, 0.1])
    turned = yaw * Rotation.from_euler("z", 3, degrees=True) * Rotation.from_euler("x", 180,
                                                                                   degrees=True)
    offset, rpy = relative_pose([1.0, 0.0, 0.1], target_q, pos, np.roll(turned.as_quat(), 1))
    np.testing.assert_allclose(offset, [0.005, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(rpy, [0.0, 0.0, 3.0], atol=1e-6)
    assert kind_of(offset, rpy) == "twisted in place"
    assert kind_of(np.array([0.0, 0.0, -0.05]), np.zeros(3)) == "fell"
    assert kind_of(np.array([0.0, 0.0, 0.05]), np.zeros(3)) == "thrown up"
    assert kind_of(np.zeros(3), np.array([5.0, 0.0, 0.0])) == "tipped"
    assert [course_place(k) for k in (0, 3, 5, 6, 11, 17)] == [
        "course end", "inside", "course end", "course end", "course end", "course end"]
