"""The top operations of one profiled call, read from the Chrome-format trace that
`jax.profiler.trace(dir, create_perfetto_trace=True)` writes (no TensorBoard plugin needed).

    python benchmarks/trace_summary.py DIR_OR_TRACE [--top 10]

Which events count as the call's device time:

- on a GPU, the kernels and copies on the "Stream #..." threads of the "/device:..." processes
  (CUPTI's timelines; derived lines such as "XLA Ops" would count them twice and are left out);
  any other device process (no stream threads) counts whole;
- with no device events (the CPU backend, or a GPU trace without CUPTI), the host events of
  XLA execution: those carrying an "hlo_op" argument (the CPU runtime's thunks, one per HLO
  op), and the table's title says so.

A while loop or call thunk encloses the thunks of its body on the same thread, so each event
counts its self time (its duration less that of the events directly inside it); the ops' times
then add up to the busy time of the threads, not more.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from benchmarks.common import TRACE_NAME, find_trace, load_trace, markdown, summarize_trace


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("trace", type=Path, help=f"a {TRACE_NAME} or a directory above one")
    parser.add_argument("--top", type=int, default=10)
    args = parser.parse_args(argv)
    path = find_trace(args.trace)
    print(markdown(summarize_trace(load_trace(path), args.top), str(path)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
