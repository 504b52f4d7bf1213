"""What the command-line entry points share (train.py, eval.py, `python -m bricklax.sim.designs`):
an argparse parser whose errors are one line, the flags -> dotted-overrides step, the flags
that join a multi-process run (`add_process_flags`, `start_processes`), and the worker thread
that keeps Ctrl-C live while JAX computes (a graceful stop, a heartbeat line).

A foundation module: it imports nothing from bricklax but `config` and `distributed`, so that
every floor may use it.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import NoReturn

from bricklax import config, distributed

INTERRUPTED = 130  # the exit code of Ctrl-C (128 + SIGINT)
HEARTBEAT_S = 60.0  # the longest an entry point stays silent while a long call runs
POLL_S = 0.25  # how often the main thread looks up from waiting on the worker


class OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr, `PROG: message (see --help)`, exit 2 (no
    usage block); its subcommands' parsers are of this class too."""

    def error(self, message):
        print(f"{self.prog}: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)


def parser(prog: str, doc: str) -> OneLineParser:
    """The parser of an entry point whose --help prints its module docstring `doc` as written."""
    return OneLineParser(prog=prog, description=doc,
                         formatter_class=argparse.RawDescriptionHelpFormatter)


def overrides_of(args: argparse.Namespace, setting_flags: Mapping[str, tuple[str, ...]],
                 derived: Mapping[str, object] | None = None) -> dict:
    """The dotted config overrides of a command line: each setting flag given (not None, nor a
    store_true flag left off) under every dotted key `setting_flags` maps it to, then `derived`
    (overrides the caller computes from the flags), then every `--set KEY=VALUE` (last, so that
    it wins; a malformed one is a one-line ValueError)."""
    out = {}
    for flag, keys in setting_flags.items():
        value = getattr(args, flag, None)
        if value is not None and value is not False:
            out.update(dict.fromkeys(keys, value))
    out.update(derived or {})
    out.update(config.parse_assignments(args.set))
    return out


def add_process_flags(p: argparse.ArgumentParser) -> None:
    """--coordinator, --num-processes and --process-id: join a multi-process JAX run."""
    g = p.add_argument_group(
        "several processes (jax.distributed; docs/training.md). None of these inside a SLURM "
        "or Open MPI job of several tasks: JAX reads the job's variables")
    g.add_argument("--coordinator", metavar="HOST:PORT",
                   help="process 0's machine and a free port there (the same for every process)")
    g.add_argument("--num-processes", type=int, metavar="N", help="how many processes in all")
    g.add_argument("--process-id", type=int, metavar="I", help="this process's index, 0..N-1")


def start_processes(prog: str, args: argparse.Namespace, script: str | Path,
                    argv: list[str] | None) -> int | None:
    """Join the multi-process run the flags (or the cluster's environment) describe, before
    anything touches JAX's devices. Returns None to go on in this process (a plain single run,
    or a joined process, which has printed the line naming it and its devices), or the exit
    code to end with: a one-line error (2), or the supervised child's code (`distributed.
    supervise`, which runs this entry point again as `script` with `argv`)."""
    try:
        cluster = distributed.cluster_of(args.coordinator, args.num_processes, args.process_id)
        if cluster is None:
            return None
        if not distributed.supervised():
            command = [sys.executable, str(script), *(sys.argv[1:] if argv is None else argv)]
            return distributed.supervise(prog, cluster, command)
        distributed.join(cluster)
    except distributed.DistributedError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    distributed.announce(prog)
    return None


class Worker:
    """`work()` in a daemon thread, so that the main thread stays free to see Ctrl-C while JAX
    computes in C++ (a chunk, a compile); `wait(s)` is True once it finished, `result()` its
    return value or its exception, re-raised here."""

    def __init__(self, work: Callable[[], object], name: str):
        self._box: dict = {}
        self.finished = threading.Event()  # not Thread.join: an interrupted join can leave
        # is_alive() false while the thread still runs

        def target():
            try:
                self._box["result"] = work()
            except BaseException as exc:  # re-raised in the main thread
                self._box["error"] = exc
            finally:
                self.finished.set()

        threading.Thread(target=target, name=name, daemon=True).start()

    def wait(self, seconds: float) -> bool:
        return self.finished.wait(seconds)

    def result(self):
        if "error" in self._box:
            raise self._box["error"]
        return self._box["result"]


@dataclasses.dataclass(frozen=True)
class GracefulStop:
    """Ctrl-C as a request: the first sets `event` (the work returns at its next safe point, a
    checkpoint saved) and says `stopping`; a second says `quitting` and ends the process at once
    (exit 130)."""

    event: threading.Event
    stopping: str
    quitting: str


@dataclasses.dataclass(frozen=True)
class Heartbeat:
    """`line()` said whenever `mark()` (the work's progress, e.g. episodes done) has not changed
    for `every_s` seconds."""

    mark: Callable[[], object]
    line: Callable[[], str]
    every_s: float = HEARTBEAT_S


def quit_now() -> NoReturn:
    """End the process at once, exit 130, output flushed: a worker thread may sit inside a JAX
    call that cannot be cancelled, and interpreter shutdown would wait for it."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(INTERRUPTED)


def run_interruptible(work: Callable[[], object], name: str, say: Callable[[str], None],
                      stop: GracefulStop | None = None, heartbeat: Heartbeat | None = None):
    """work() in a worker thread while the main thread waits, so that Ctrl-C is seen at once
    even while JAX computes in C++. With `stop`, Ctrl-C goes through it (`GracefulStop`);
    without, it raises KeyboardInterrupt here and leaves the worker running (the caller then
    ends the process). Returns work()'s result or raises its exception."""
    worker = Worker(work, name)
    last = time.perf_counter()
    seen = heartbeat.mark() if heartbeat else None
    while not worker.finished.is_set():
        try:
            if worker.wait(POLL_S) or heartbeat is None:
                continue
            if heartbeat.mark() != seen:
                last, seen = time.perf_counter(), heartbeat.mark()
            elif time.perf_counter() - last > heartbeat.every_s:
                say(heartbeat.line())
                last = time.perf_counter()
        except KeyboardInterrupt:
            if stop is None:
                raise
            if stop.event.is_set():
                say(stop.quitting)
                quit_now()
            stop.event.set()
            say(stop.stopping)
    return worker.result()
