"""Joining a multi-process JAX run (`jax.distributed`): from the command line's
`--coordinator HOST:PORT --num-processes N --process-id I`, or, with none of them, from a
cluster environment JAX detects by itself (SLURM, Open MPI). A plain single run starts nothing:
`join` returns None and JAX stays as it was.

`join` must run before anything touches JAX's devices (JAX fixes them at its first backend
call). On a CPU the cross-process collectives go through gloo, chosen first.

JAX ends a process whose run failed from C++ (an abort with a stack trace): when the
coordinator is not reached within `timeout_s`, and when another process dies (the coordination
service notices within a second or two through its closed connection, else after
`heartbeat_s`). So an entry point runs its multi-process work in a child process (`supervise`):
the parent passes its output through without JAX's C++ log lines, and when the child ends
abnormally it prints one line saying what happened and exits non-zero. The child dies with its
parent (Linux's parent-death signal), so killing a process kills its work too.

A foundation module: it imports nothing from bricklax, so that every floor may use it.
"""

from __future__ import annotations

import dataclasses
import os
import re
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence

TIMEOUT_S = 60  # how long a process waits for all the others to reach the coordinator
TIMEOUT_ENV = "BRICKLAX_JOIN_TIMEOUT_S"  # sets that wait, in seconds (tests use a few)
HEARTBEAT_S = 30  # how long the coordination service waits for a silent process
BARRIER_TIMEOUT_S = 1800  # how long a process waits at a barrier for the slowest one
_BARRIERS = [0]  # barriers passed so far in this process
SUPERVISED = "BRICKLAX_SUPERVISED"  # set in the child that `supervise` starts
JOINED = "joined the run as"  # in the child's first line once every process is there
# JAX's C++ log lines (glog's "F1221 20:37:36.243774 17306 file.cc:80] ..."), stack frames and
# the gRPC details that follow them: hidden, their gist goes into one line
_NOISE = re.compile(r"^([IWEF]\d{4} |\s+@ |\*\*\* |\[Gloo\]|Additional GRPC|:UNKNOWN:|RPC: /)")
_FATAL = re.compile(r"^F\d{4} .*?\] (.*)$")

# cluster environments that `jax.distributed.initialize()` detects alone: (name, the variable
# that shows it, the variable that holds the process count)
CLUSTERS = (
    ("SLURM", "SLURM_JOB_ID", "SLURM_NTASKS"),
    ("Open MPI", "OMPI_MCA_orte_hnp_uri", "OMPI_COMM_WORLD_SIZE"),
)


class DistributedError(RuntimeError):
    """Joining the multi-process run failed; the message (one line) says why and what to do."""


@dataclasses.dataclass(frozen=True)
class Cluster:
    """Where a process joins: the coordinator's HOST:PORT, the process count and this
    process's index; all None: JAX detects them from the cluster environment named `source`."""

    coordinator: str | None
    num_processes: int | None
    process_id: int | None
    source: str = "flags"

    def __post_init__(self):
        if self.source != "flags":
            return
        host, _, port = (self.coordinator or "").rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise DistributedError(
                f"--coordinator {self.coordinator!r}: give HOST:PORT, e.g. localhost:12355 "
                "(the machine of process 0 and a free port there)")
        if self.num_processes is None or self.num_processes < 1:
            raise DistributedError(f"--num-processes {self.num_processes}: give 1 or more")
        if self.process_id is None or not 0 <= self.process_id < self.num_processes:
            raise DistributedError(
                f"--process-id {self.process_id}: give 0..{self.num_processes - 1} (one per "
                "process, 0 on the coordinator's machine)")


def cluster_of(coordinator: str | None, num_processes: int | None, process_id: int | None,
               environ: Mapping[str, str] = os.environ) -> Cluster | None:
    """The run to join: from the three flags (all or none, else a one-line error), else from a
    detected cluster environment of more than one process, else None (a plain single run)."""
    given = [v is not None for v in (coordinator, num_processes, process_id)]
    if any(given):
        if not all(given):
            raise DistributedError(
                "--coordinator, --num-processes and --process-id go together: give all three "
                "(or none, inside a SLURM or Open MPI job)")
        return Cluster(coordinator, num_processes, process_id)
    for name, shows, count in CLUSTERS:
        if shows in environ and _int(environ.get(count)) > 1:
            return Cluster(None, None, None, source=name)
    return None


def _int(text: str | None) -> int:
    try:
        return int(text or 0)
    except ValueError:
        return 0


def join_timeout(environ: Mapping[str, str] = os.environ) -> int:
    """Seconds to wait for every process at the start: $BRICKLAX_JOIN_TIMEOUT_S, else 60."""
    value = _int(environ.get(TIMEOUT_ENV))
    return value if value > 0 else TIMEOUT_S


def join(cluster: Cluster | None, timeout_s: int | None = None,
         heartbeat_s: int = HEARTBEAT_S) -> Cluster | None:
    """Join the run `cluster` describes (None: do nothing, a single process). Raises
    `DistributedError` when the coordinator is not reached within `timeout_s` (None:
    `join_timeout()`); JAX may instead end the process (see the module docstring)."""
    if cluster is None:
        return None
    import jax

    timeout_s = join_timeout() if timeout_s is None else timeout_s

    # the CPU client's collectives across processes; no effect on a GPU's
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            coordinator_address=cluster.coordinator, num_processes=cluster.num_processes,
            process_id=cluster.process_id, initialization_timeout=int(timeout_s),
            heartbeat_timeout_seconds=int(heartbeat_s),
        )
        jax.devices()  # the backend starts here: every process must reach the coordinator
    except Exception as error:  # jax raises several types, with multi-line C++ messages
        where = cluster.coordinator or f"the {cluster.source} job's coordinator"
        raise DistributedError(
            f"could not join the multi-process run at {where} within {timeout_s} s "
            f"({first_line(error)}): check the address, that process 0 runs there and that "
            "every process got the same --num-processes") from None
    return cluster


def first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}"[:240]


def process_index() -> int:
    """This process's index (0 in a plain single run)."""
    import jax

    return jax.process_index()


def is_main() -> bool:
    """True on process 0, the one that writes the run's files and log lines."""
    return process_index() == 0


def describe() -> str:
    """One line naming this process and its devices, e.g. "process 1 of 2: cpu devices 2, 3
    (4 in all)"."""
    import jax

    local = jax.local_devices()
    ids = ", ".join(str(d.id) for d in local)
    return (f"process {jax.process_index()} of {jax.process_count()}: {local[0].platform} "
            f"device(s) {ids} ({jax.device_count()} in all)")


def barrier(name: str) -> None:
    """Wait until every process got here (nothing in a single process): a device collective,
    for processes that reach it together (gloo waits 30 s for the others)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def wait_for_all(name: str, timeout_s: int = BARRIER_TIMEOUT_S) -> None:
    """Wait until every process got here, for up to `timeout_s` (nothing in a single process).

    Through the coordination service's barrier, not a device collective: gloo gives up on a
    collective whose peers are not all there within 30 s, and a process may be minutes behind
    another (a slower compile, fewer chunks of an evaluation). So this goes before a
    collective that the processes may reach far apart."""
    import jax

    if jax.process_count() == 1:
        return
    from jax._src import distributed as jax_distributed

    client = jax_distributed.global_state.client
    if client is None:  # joined by other means than jax.distributed.initialize
        barrier(name)
        return
    # every process passes these in the same order, so the count makes the ids agree (the
    # coordination service wants a fresh id for each)
    _BARRIERS[0] += 1
    client.wait_at_barrier(f"{name} #{_BARRIERS[0]}", int(timeout_s * 1000))


def announce(prog: str) -> None:
    """Print the line naming this process and its devices (every process prints it)."""
    print(f"{prog}: {JOINED} {describe()}", flush=True)


def supervised(environ: Mapping[str, str] = os.environ) -> bool:
    """True in the child process that `supervise` started."""
    return environ.get(SUPERVISED) == "1"


def _die_with_parent() -> None:
    """In the child before it runs: SIGKILL when the parent dies (Linux prctl; elsewhere
    nothing)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def supervise(prog: str, cluster: Cluster, argv: Sequence[str],
              timeout_s: int | None = None) -> int:
    """Run `argv` (this entry point again) as a child with SUPERVISED set; pass its output
    through without JAX's C++ log lines; return its exit code, after one line on stderr that
    says what happened when it ended abnormally. Ctrl-C reaches the child (same process group),
    which stops gracefully; the parent waits for it."""
    env = {**os.environ, SUPERVISED: "1"}
    timeout_s = join_timeout() if timeout_s is None else timeout_s
    child = subprocess.Popen(list(argv), env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, bufsize=1,
                             preexec_fn=_die_with_parent)
    seen = {"joined": False, "fatal": None}

    def pump(src, dst, watch):
        in_log = False  # inside a C++ log message, whose lines after the first go unmarked
        for line in src:
            if watch and JOINED in line:
                seen["joined"] = True
            if (m := _FATAL.match(line)) is not None and seen["fatal"] is None:
                seen["fatal"] = m.group(1)
            if _NOISE.match(line):
                in_log = True
            elif in_log and not line.startswith(("Traceback", f"{prog}:", "[")):
                continue
            else:
                in_log = False
                dst.write(line)
                dst.flush()

    threads = [threading.Thread(target=pump, args=(child.stdout, sys.stdout, True), daemon=True),
               threading.Thread(target=pump, args=(child.stderr, sys.stderr, False), daemon=True)]
    for t in threads:
        t.start()
    while True:
        try:
            code = child.wait()
            break
        except KeyboardInterrupt:  # the child got it too and handles it
            continue
    for t in threads:
        t.join(timeout=5)
    if code == 0 or (0 < code < 128 and seen["fatal"] is None):
        return code  # done, or a Python error the child already printed in one line
    print(f"{prog}: {failure_line(cluster, code, seen['fatal'], seen['joined'], timeout_s)}",
          file=sys.stderr, flush=True)
    return code if code > 0 else 128 - code


def failure_line(cluster: Cluster, code: int, fatal: str | None, joined: bool,
                 timeout_s: int) -> str:
    """The one line said when a supervised child ended abnormally (exit `code`, negative: a
    signal), from JAX's fatal log message `fatal` and whether every process had joined."""
    me = "" if cluster.process_id is None else f"process {cluster.process_id}: "
    where = cluster.coordinator or f"the {cluster.source} job's coordinator"
    if not joined:
        return (f"{me}could not join the multi-process run at {where} within {timeout_s} s: "
                "check the address, that process 0 runs there and that every process got the "
                "same --num-processes")
    if fatal is not None:
        status = fatal.rpartition("absl::Status: ")[2].split(":")[0] or "fatal error"
        return (f"{me}another process of the run died or lost contact (JAX's coordination "
                f"service: {status}); this one stopped too. Start them all again with --resume "
                "to continue from the last checkpoint")
    how = f"signal {-code}" if code < 0 else f"exit {code}"
    return f"{me}ended abnormally ({how}); start every process again with --resume to continue"
