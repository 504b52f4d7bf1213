"""Training across several processes (jax.distributed over gloo, bricklax/distributed.py) on
one CPU: two local processes of 2 forced host devices each, checked against one process of 4.

This file is also the worker's script (`python tests/learn/test_multiprocess.py MODE DIR PORT
ID`): mode "two" runs in two processes joined at localhost:PORT, mode "four" in one process of
4 devices. Both train the configs of tests/learn/test_parallel.py, so the tolerances there
hold: the 4-device mesh of two processes is the 4-device mesh of one, laid out the same. The
command-line side (train.py's flags, a killed peer, --resume, a wrong address) runs train.py
itself. Free ports come from binding port 0.
"""

from __future__ import annotations

import json
import os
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

ITERATIONS = tp.ITERATIONS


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

    from bricklax.learn import dagger, sac

    main = jax.process_index() == 0
    report = {"devices": jax.device_count(), "local": jax.local_device_count(),
              "processes": jax.process_count()}
    tag = "2" if mode == "two" else "4"
    t0 = time.perf_counter()
    res = dagger.train(tp._dagger_cfg(), tp._teacher_factory, out / f"dagger{tag}", log=print,
                       stop_after=ITERATIONS)
    if main:
        tp._save_leaves(out / f"dagger{tag}.npz", res["params"])
    report["dagger_s"] = time.perf_counter() - t0
    if mode == "four":
        # one process of 4 devices resumes the two processes' checkpoint (another process
        # count; the same count resumes in test_killed_process_then_resume)
        res = dagger.train(tp._dagger_cfg(), tp._teacher_factory, out / "dagger2", log=print,
                           resume=True, stop_after=ITERATIONS + 1)
        report["resumed_iterations"] = res["iterations"]
    t1 = time.perf_counter()
    res = sac.train(tp._sac_cfg(), out / f"sac{tag}", log=print, stop_after=1)
    report["sac_grad_steps"] = res["grad_steps"]
    report["sac_s"] = time.perf_counter() - t1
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
    procs = [_start([script, "two", str(out), str(port), str(i)], 2) for i in range(2)]
    for i, proc in enumerate(procs):
        code, stdout, stderr = _finish(proc)
        print(f"process {i}:", stdout[-3000:])
        assert code == 0, stderr[-4000:]
    code, stdout, stderr = _finish(_start([script, "four", str(out), "0", "0"], 4))
    print("one process:", stdout[-3000:])
    assert code == 0, stderr[-4000:]
    two, four = (json.loads((out / f"{m}.json").read_text()) for m in ("two", "four"))
    print("2 processes", two, "\n1 process", four)
    return out, two, four


def test_two_processes_span_four_devices(runs):
    _, two, four = runs
    assert (two["devices"], two["local"], two["processes"]) == (4, 2, 2)
    assert (four["devices"], four["local"], four["processes"]) == (4, 4, 1)
    assert two["sac_grad_steps"] == four["sac_grad_steps"] > 0


def test_dagger_on_two_processes_equals_one_process_of_four_devices(runs):
    out, _, _ = runs
    tp._compare(out / "dagger2.npz", out / "dagger4.npz")


def test_one_process_resumes_the_checkpoint_of_two(runs):
    _, _, four = runs
    assert four["resumed_iterations"] == ITERATIONS + 1


def test_sac_on_two_processes_equals_one_process_of_four_devices(runs):
    out, _, _ = runs
    tp._compare(out / "sac2.npz", out / "sac4.npz")


if __name__ == "__main__":
    _worker(sys.argv[1], Path(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
