"""eval.py across two processes (jax.distributed over gloo) on one CPU: the chunks split over
the processes, process 0 merges them, and its report equals one process's, episode for episode.

This file is also the worker's script (`python tests/evaluation/test_multiprocess_eval.py DIR
NAME [eval.py flags]`): it runs eval.py's `main` with the flags given (the process flags
among them for the two-process run) and, on process 0, saves the per-episode table that
`evaluate` returned to DIR/NAME.npz. The worker sets BRICKLAX_SUPERVISED so that eval.py joins
in this process rather than in a supervised child (tests/learn/test_multiprocess.py runs the
supervised path through train.py).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# the expert on 2 designs, 3 bricks each: 6 episodes in 3 chunks of 2 worlds, so process 0 runs
# chunks 0 and 2 and process 1 chunk 1; one video, so that a recorded trajectory crosses over
FLAGS = ("--policy", "expert", "--unseen", "2", "--episodes-per-design", "3", "--worlds", "2",
         "--image-size", "16", "--max-steps", "8", "--settle-steps", "2", "--video", "2",
         "--snapshots", "0", "--snapshot-size", "48", "--seed", "3")


def _worker(out: Path, name: str, flags: list[str]) -> int:
    sys.path.insert(0, str(ROOT))
    import numpy as np

    import eval as eval_py

    run = eval_py.run

    def run_keeping_episodes(args):
        # after eval.py joined the run: importing bricklax.evaluation starts JAX's backend
        import jax

        from bricklax import evaluation as ev

        evaluate = ev.evaluate

        def keep(*a, **kw):
            result = evaluate(*a, **kw)
            if jax.process_index() == 0:
                e = result.episodes
                np.savez(out / f"{name}.npz", design=e.design, brick=e.brick,
                         final_qpos=e.final_qpos,
                         **{f"m_{k}": v for k, v in e.metrics.items()},
                         **{f"traj_{k}": v for k, v in e.traj.items()})
            return result

        ev.evaluate = keep
        return run(args)

    eval_py.run = run_keeping_episodes
    return eval_py.main([*flags, "--out", str(out / name / "report.json")])


def _start(out: Path, name: str, flags: list[str]) -> subprocess.Popen:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT),
           "BRICKLAX_SUPERVISED": "1", "BRICKLAX_JOIN_TIMEOUT_S": "60"}
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if not f.startswith("--xla_force_host_platform_device_count"))
    return subprocess.Popen([sys.executable, str(Path(__file__).resolve()), str(out), name,
                             *flags], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> str:
    stdout, stderr = proc.communicate(timeout=600)
    print(stdout[-3000:])
    assert proc.returncode == 0, stderr[-4000:]
    return stdout


@pytest.mark.slow
def test_two_processes_report_the_episodes_of_one(tmp_path):
    import numpy as np

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    two = [_start(tmp_path, "two", [*FLAGS, "--coordinator", f"localhost:{port}",
                                    "--num-processes", "2", "--process-id", str(i)])
           for i in range(2)]
    said = [_finish(p) for p in two]
    _finish(_start(tmp_path, "one", list(FLAGS)))

    assert "eval.py: joined the run as process 1 of 2" in said[1]
    assert "[eval]" in said[0] and "[eval]" not in said[1]  # process 0 alone logs and writes
    assert "chunk 1/3" in said[0] and "chunk 3/3" in said[0] and "chunk 2/3" not in said[0]
    a, b = np.load(tmp_path / "two.npz"), np.load(tmp_path / "one.npz")
    assert sorted(a.files) == sorted(b.files) and any(k.startswith("traj_") for k in a.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    reports = [json.loads((tmp_path / n / "report.json").read_text()) for n in ("two", "one")]
    for r in reports:
        r.pop("wall_clock_s")
    assert reports[0] == reports[1]
    assert len(list((tmp_path / "two").glob("report*.gif"))) == 2


def test_full_walls_in_several_processes_are_a_one_line_error():
    """The whole-wall runner stays in one process (checked before anything runs)."""
    from bricklax import evaluation as ev

    class TwoProcesses:
        @staticmethod
        def process_count():
            return 2

    import bricklax.evaluation.core as core

    jax_module, core.jax = core.jax, TwoProcesses
    try:
        cfg = ev.EvalConfig(full_wall=True, policy="expert")
        try:
            ev.evaluate(cfg, ev.Policy(cfg.policy), [])
            raise AssertionError("no error")
        except ValueError as exc:
            assert "--full-wall runs in one process" in str(exc) and "\n" not in str(exc)
    finally:
        core.jax = jax_module


if __name__ == "__main__":
    sys.exit(_worker(Path(sys.argv[1]), sys.argv[2], sys.argv[3:]))
