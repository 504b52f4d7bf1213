"""Training across several processes (jax.distributed over gloo, bricklax/distributed.py) on
one CPU: two local processes of 2 forced host devices each, checked against one process of 4.

DAgger runs through train.py: two processes train until a checkpoint, one of them is killed
(the other ends with one line), and then both continue with --resume while one process of 4
devices resumes a copy of the same checkpoint (another process count); the two policies agree
to the tolerances of tests/learn/test_parallel.py, since the 4-device mesh of two processes is
the 4-device mesh of one, laid out the same. SAC runs through this file as the worker's script
(`python tests/learn/test_multiprocess.py MODE DIR PORT ID`): mode "two" in two processes
joined at localhost:PORT, mode "four" in one process of 4 devices, on test_parallel's config.
Free ports come from binding port 0.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_parallel as tp  # noqa: E402  (the configs, tolerances and comparison)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _env(n_devices: int) -> dict:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT),
           "BRICKLAX_JOIN_TIMEOUT_S": "60"}
    flags = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                     if not f.startswith("--xla_force_host_platform_device_count"))
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n_devices}".strip()
    return env


# ----- the subprocess side ---------------------------------------------------------------------


def _worker(mode: str, out: Path, port: int, pid: int) -> None:
    """Runs in a subprocess; writes its results under `out`."""
    from bricklax import distributed

    if mode == "two":
        distributed.join(distributed.cluster_of(f"localhost:{port}", 2, pid))
    import jax

    sys.path.insert(0, str(ROOT / "tests"))
    import conftest  # noqa: F401  (the persistent compilation cache)

    from bricklax.learn import sac

    main = jax.process_index() == 0
    report = {"devices": jax.device_count(), "local": jax.local_device_count(),
              "processes": jax.process_count()}
    tag = "2" if mode == "two" else "4"
    t0 = time.perf_counter()
    res = sac.train(tp._sac_cfg(), out / f"sac{tag}", log=print, stop_after=1)
    report["sac_grad_steps"] = res["grad_steps"]
    report["sac_s"] = time.perf_counter() - t0
    if main:
        tp._save_leaves(out / f"sac{tag}.npz", res["actor"])
        (out / f"{mode}.json").write_text(json.dumps(report))
    distributed.barrier("done")


# ----- the pytest side -------------------------------------------------------------------------


def _start(args: list[str], n_devices: int, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], env=_env(n_devices), cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _finish(proc: subprocess.Popen, timeout: float = 600) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("multiprocess")
    port = free_port()
    script = str(Path(__file__).resolve())
    # all three at once: compiling, the longest part, leaves the two cores idle at times
    procs = [_start([script, "two", str(out), str(port), str(i)], 2) for i in range(2)]
    procs.append(_start([script, "four", str(out), "0", "0"], 4))
    for name, proc in zip(("process 0", "process 1", "one process"), procs, strict=True):
        code, stdout, stderr = _finish(proc)
        print(f"{name}:", stdout[-3000:])
        assert code == 0, stderr[-4000:]
    two, four = (json.loads((out / f"{m}.json").read_text()) for m in ("two", "four"))
    print("2 processes", two, "\n1 process", four)
    return out, two, four


@pytest.mark.slow
def test_two_processes_span_four_devices(runs):
    _, two, four = runs
    assert (two["devices"], two["local"], two["processes"]) == (4, 2, 2)
    assert (four["devices"], four["local"], four["processes"]) == (4, 4, 1)
    assert two["sac_grad_steps"] == four["sac_grad_steps"] > 0


@pytest.mark.slow
def test_sac_on_two_processes_equals_one_process_of_four_devices(runs):
    out, _, _ = runs
    tp._compare(out / "sac2.npz", out / "sac4.npz")


# ----- train.py's command line ----------------------------------------------------------------

# a DAgger run of 4 worlds whose episodes end by the time limit every 2 iterations: 8 episodes
# in 4 iterations, a checkpoint after each
SMALL = ("--preset", "smoke", "--worlds", "4", "--image-size", "16", "--bc-episodes", "4",
         "--dagger-episodes", "4", "--set", "chunk_steps=4", "--set", "env.max_steps=8",
         "--set", "updates_per_chunk=4", "--set", "batch_size=16", "--set",
         "dataset_capacity=256", "--set", "designs_per_template=2", "--set",
         "checkpoint_every_s=0")


def _train(run_dir: Path, port: int, pid: int, *flags: str) -> subprocess.Popen:
    return _start(["train.py", "--phase", "dagger", *SMALL, "--run-dir", str(run_dir),
                   "--coordinator", f"localhost:{port}", "--num-processes", "2",
                   "--process-id", str(pid), *flags], 2, start_new_session=True)


def _one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr[-3000:]
    return lines[0]


def test_a_cluster_job_of_several_tasks_joins_and_a_plain_run_does_not():
    from bricklax import distributed as D

    assert D.cluster_of(None, None, None, {}) is None
    assert D.cluster_of(None, None, None, {"SLURM_JOB_ID": "7", "SLURM_NTASKS": "1"}) is None
    job = D.cluster_of(None, None, None, {"SLURM_JOB_ID": "7", "SLURM_NTASKS": "4"})
    assert job is not None and job.source == "SLURM" and job.coordinator is None
    flags = D.cluster_of("host0:12355", 2, 1, {"SLURM_JOB_ID": "7", "SLURM_NTASKS": "4"})
    assert (flags.coordinator, flags.num_processes, flags.process_id) == ("host0:12355", 2, 1)


@pytest.mark.slow
def test_malformed_process_flags_are_one_line_errors():
    for flags, said in (
        (["--coordinator", "nohost"], "--coordinator, --num-processes and --process-id go"),
        (["--coordinator", "nohost", "--num-processes", "2", "--process-id", "0"],
         "give HOST:PORT"),
        (["--coordinator", "localhost:1", "--num-processes", "2", "--process-id", "2"],
         "--process-id 2: give 0..1"),
    ):
        code, _, stderr = _finish(_start(["train.py", "--phase", "dagger", *flags], 1), 120)
        assert code == 2 and said in _one_line(stderr), stderr


@pytest.mark.slow
def test_wrong_coordinator_address_is_one_line_within_the_timeout(tmp_path):
    """Process 1 of 2 pointed at a port where no coordinator listens."""
    env = {**_env(2), "BRICKLAX_JOIN_TIMEOUT_S": "5"}
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "train.py", "--phase", "dagger", "--run-dir", str(tmp_path / "r"),
         "--coordinator", f"localhost:{free_port()}", "--num-processes", "2",
         "--process-id", "1"], env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
    took = time.perf_counter() - t0
    print(f"{took:.1f} s:", proc.stderr)
    assert proc.returncode != 0
    line = _one_line(proc.stderr)
    assert line.startswith("train.py: process 1: could not join the multi-process run at "
                           "localhost:"), line
    assert took < 60


def _policy_npz(policy_dir: Path, path: Path) -> Path:
    from bricklax.learn import rundir

    params, _ = rundir.load_policy(policy_dir, "")
    tp._save_leaves(path, params)
    return path


@pytest.mark.slow
def test_killed_process_then_resume_on_two_processes_and_on_one(tmp_path):
    """Kill process 1 after a checkpoint: process 0 ends non-zero with one clear line. Then
    both, started again with --resume, continue from the checkpoint to the end; so does one
    process of 4 devices from a copy of it, and the two end with the same policy."""
    run_dir, port = tmp_path / "run", free_port()
    procs = [_train(run_dir, port, i) for i in range(2)]
    metrics, t0 = run_dir / "metrics.csv", time.perf_counter()
    # the header and two rows: iteration 1's checkpoint is on disk (saved before iteration 2)
    while not (metrics.is_file() and len(metrics.read_text().splitlines()) >= 3):
        assert procs[0].poll() is None, procs[0].communicate()
        assert time.perf_counter() - t0 < 400, "no iteration in 400 s"
        time.sleep(0.5)
    os.kill(procs[1].pid, signal.SIGKILL)
    procs[1].wait()
    code, stdout, stderr = _finish(procs[0], 120)
    print(stdout[-2000:], stderr[-2000:])
    assert code != 0
    said = [line for line in stderr.splitlines() if line.strip()]
    assert said and said[-1].startswith("train.py: process 0: another process of the run died"), \
        stderr[-3000:]
    one_dir = tmp_path / "one"
    shutil.copytree(run_dir, one_dir)
    port = free_port()
    procs = [_train(run_dir, port, i, "--resume") for i in range(2)]
    procs.append(_start(["train.py", "--phase", "dagger", *SMALL, "--run-dir", str(one_dir),
                         "--resume", "--devices", "4"], 4))
    results = [_finish(p) for p in procs]
    print(results[0][1][-3000:], results[2][1][-3000:])
    assert [r[0] for r in results] == [0, 0, 0], [r[2][-3000:] for r in results]
    for r in (results[0], results[2]):
        assert "[dagger] resumed from iteration" in r[1]
        assert "[dagger] done:" in r[1]
    assert "[dagger]" not in results[1][1]  # process 0 alone logs
    assert "joined the run as process 1 of 2: cpu device(s)" in results[1][1]
    assert "data-parallel over 4 devices" in results[2][1]
    tp._compare(_policy_npz(run_dir / "policy_dagger", tmp_path / "two.npz"),
                _policy_npz(one_dir / "policy_dagger", tmp_path / "one.npz"))


if __name__ == "__main__":
    _worker(sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
