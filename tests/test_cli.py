"""bricklax.cli, what the entry points share: one-line argument errors, flags -> dotted
overrides, and the worker thread that keeps Ctrl-C live (a graceful stop, a heartbeat)."""

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from bricklax import cli


def test_a_bad_flag_is_one_line_naming_the_program(capsys):
    p = cli.parser("tool.py", "What the tool does.")
    p.add_argument("--mode", choices=("a", "b"))
    sub = p.add_subparsers(dest="command")
    sub.add_parser("run").add_argument("--n", type=int, required=True)
    for argv, says in ((["--mode", "c"], "tool.py: argument --mode: invalid choice: 'c'"),
                       (["run"], "tool.py run: the following arguments are required: --n")):
        with pytest.raises(SystemExit) as exit_:
            p.parse_args(argv)
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and err.count("\n") == 1, err
        assert err.startswith(says) and err.endswith(" (see --help)\n"), err


def test_flags_and_set_are_one_override_path():
    p = cli.parser("tool.py", "")
    for flag in ("--size", "--seed"):
        p.add_argument(flag, type=int)
    p.add_argument("--full", action="store_true")
    p.add_argument("--set", action="append", default=[])
    flags = {"size": ("env.height", "env.width"), "seed": ("seed",), "full": ("full",)}
    args = p.parse_args(["--size", "32", "--seed", "0"])
    assert cli.overrides_of(args, flags) == {"env.height": 32, "env.width": 32, "seed": 0}
    args = p.parse_args(["--full", "--size", "8", "--set", "env.width=16", "--set", "dt=0.5"])
    assert cli.overrides_of(args, flags, {"dt": 0.1}) == {
        "env.height": 8, "env.width": "16", "full": True, "dt": "0.5"}  # --set wins
    with pytest.raises(ValueError, match="write KEY=VALUE"):
        cli.overrides_of(p.parse_args(["--set", "seed"]), flags)


def test_the_worker_returns_or_raises_what_the_work_does():
    assert cli.run_interruptible(lambda: 42, "t", print) == 42
    with pytest.raises(ZeroDivisionError):
        cli.run_interruptible(lambda: 1 / 0, "t", print)


def test_a_heartbeat_while_nothing_progresses():
    said, done = [], []

    def work():
        time.sleep(0.8)  # silent: beats
        done.append(1)  # progress: the clock restarts
        time.sleep(0.05)
        return "ok"

    beat = cli.Heartbeat(lambda: len(done), lambda: f"still working, {len(done)} done", 0.3)
    assert cli.run_interruptible(work, "t", said.append, heartbeat=beat) == "ok"
    assert said and set(said) == {"still working, 0 done"}, said


def test_ctrl_c_without_a_graceful_stop_reaches_the_caller():
    import _thread

    release = threading.Event()

    def work():
        time.sleep(0.3)
        _thread.interrupt_main()
        release.wait(10)

    with pytest.raises(KeyboardInterrupt):
        cli.run_interruptible(work, "t", print)
    release.set()


SECOND_CTRL_C = """
import _thread, threading, time
from bricklax import cli

stop = cli.GracefulStop(threading.Event(), "stopping", "quitting")

def work():
    time.sleep(0.3)
    _thread.interrupt_main()
    assert stop.event.wait(10)
    time.sleep(0.3)
    _thread.interrupt_main()  # the second Ctrl-C while the work goes on
    time.sleep(30)

cli.run_interruptible(work, "t", print, stop)
print("not reached")
"""


def test_a_second_ctrl_c_quits_at_once_with_130():
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", SECOND_CTRL_C], capture_output=True, text=True,
                          timeout=60, cwd=Path(__file__).parents[1])
    assert done.returncode == cli.INTERRUPTED, done.stderr
    assert done.stdout.split() == ["stopping", "quitting"]
    assert time.perf_counter() - t0 < 20
