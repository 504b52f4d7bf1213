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
import gzip
import json
import re
import sys
from collections import defaultdict
from pathlib import Path

TRACE_NAME = "perfetto_trace.json.gz"


def find_trace(path: Path) -> Path:
    """The newest `perfetto_trace.json.gz` under `path` (or `path` itself when it is a file):
    jax writes it to `<dir>/plugins/profile/<timestamp>/`."""
    path = Path(path)
    if path.is_file():
        return path
    found = sorted(path.rglob(TRACE_NAME), key=lambda p: p.stat().st_mtime)
    if not found:
        raise FileNotFoundError(f"no {TRACE_NAME} under {path}")
    return found[-1]


def load_trace(path: Path) -> dict:
    """The trace file as a dict with "traceEvents" (a bare event list is wrapped)."""
    with gzip.open(find_trace(path), "rt") as f:
        trace = json.load(f)
    return trace if isinstance(trace, dict) else {"traceEvents": trace}


def names(events: list[dict]) -> tuple[dict, dict]:
    """Process names by pid and thread names by (pid, tid), from the "M" metadata events."""
    procs, threads = {}, {}
    for e in events:
        if e.get("ph") != "M":
            continue
        name = e.get("args", {}).get("name", "")
        if e.get("name") == "process_name":
            procs[e.get("pid")] = name
        elif e.get("name") == "thread_name":
            threads[(e.get("pid"), e.get("tid"))] = name
    return procs, threads


def self_times(events: list[dict]) -> list[tuple[dict, float]]:
    """(event, self time in us) for complete events, each thread's events nested by their
    intervals: an event's self time is its duration less its direct children's."""
    by_thread = defaultdict(list)
    for e in events:
        by_thread[(e.get("pid"), e.get("tid"))].append(e)
    out = []
    for evs in by_thread.values():
        evs.sort(key=lambda e: (e["ts"], -e["dur"]))
        stack: list[list] = []  # [event, end, self time]
        for e in evs:
            end = e["ts"] + e["dur"]
            while stack and e["ts"] >= stack[-1][1]:
                out.append(tuple(stack.pop()[::2]))
            if stack:  # the part inside the enclosing event, should the two overlap
                stack[-1][2] -= min(end, stack[-1][1]) - e["ts"]
            stack.append([e, end, float(e["dur"])])
        out.extend(tuple(s[::2]) for s in reversed(stack))
    return [(e, max(t, 0.0)) for e, t in out]


def select_events(trace: dict) -> tuple[str, list[dict]]:
    """("device", the device timelines' events) when the trace has any, else ("host", the host
    events of XLA execution): complete events with a duration, as described in the module."""
    events = [e for e in trace.get("traceEvents", [])
              if e.get("ph") == "X" and isinstance(e.get("dur"), int | float)]
    procs, threads = names(trace.get("traceEvents", []))
    device_pids = {pid for pid, name in procs.items() if name.startswith("/device:")}
    on_device = [e for e in events if e.get("pid") in device_pids]
    streams = [e for e in on_device
               if threads.get((e.get("pid"), e.get("tid")), "").startswith("Stream")]
    if streams or on_device:
        return "device", streams or on_device
    return "host", [e for e in events if "hlo_op" in e.get("args", {})]


def summarize_trace(trace: dict, top: int = 10) -> dict:
    """The `top` operations by total self time over the selected events (grouped by name):
    calls, total us and share of the selected events' busy time; also that busy time, the
    span from the first selected event's start to the last one's end, and per thread the
    selected events' count and busy time (to see what was counted)."""
    source, events = select_events(trace)
    procs, threads = names(trace.get("traceEvents", []))
    totals: dict[str, list] = defaultdict(lambda: [0, 0.0, ""])
    per_thread: dict[tuple, list] = defaultdict(lambda: [0, 0.0])
    for e, t in self_times(events):
        op = totals[e.get("name", "?")]
        op[0] += 1
        op[1] += t
        op[2] = op[2] or e.get("args", {}).get("hlo_op", "")
        key = (procs.get(e.get("pid"), str(e.get("pid"))),
               threads.get((e.get("pid"), e.get("tid")), str(e.get("tid"))))
        per_thread[key][0] += 1
        per_thread[key][1] += t
    busy = sum(op[1] for op in totals.values())
    span = (max(e["ts"] + e["dur"] for e in events) - min(e["ts"] for e in events)
            if events else 0.0)
    ranked = sorted(totals.items(), key=lambda kv: -kv[1][1])[:top]
    return {
        "source": source,
        "busy_us": round(busy, 3),
        "span_us": round(span, 3),
        "events": len(events),
        "ops": len(totals),
        "top": [{"name": name, "hlo_op": hlo_op, "calls": calls, "total_us": round(t, 3),
                 "share": round(t / busy, 4) if busy else 0.0}
                for name, (calls, t, hlo_op) in ranked],
        "threads": [{"process": p, "thread": th, "events": n, "busy_us": round(t, 3)}
                    for (p, th), (n, t) in sorted(per_thread.items(), key=lambda kv: -kv[1][1])],
    }


def _section(lines: list[str], name: str) -> dict[int, str]:
    """The `id rest` lines of one of the HLO text's tables ("FileNames", "StackFrames", ...)
    as {id: rest}, rest unquoted: the table runs from its name to the next blank line."""
    out, inside = {}, False
    for line in lines:
        if line.strip() == name:
            inside = True
        elif inside and not line.strip():
            break
        elif inside:
            key, _, rest = line.strip().partition(" ")
            if key.isdigit():
                out[int(key)] = rest.strip('"')
    return out


def _fields(rest: str) -> dict[str, int]:
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", rest)}


def hlo_sources(hlo_text: str) -> dict[str, dict]:
    """Each HLO instruction's origin, from a compiled module's text (`compiled.as_text()`):
    {instruction name: {"op_name": jax's name path less its leading "jit(...)/",
    "source": "file.py:line" of the innermost traced user frame, or ""}}. The frame comes
    from the instruction's stack_frame_id through the module's StackFrames, FileLocations and
    FileNames tables, or from source_file / source_line where the text has those instead."""
    lines = hlo_text.splitlines()
    files = _section(lines, "FileNames")
    locations = {k: _fields(v) for k, v in _section(lines, "FileLocations").items()}
    frames = {k: _fields(v) for k, v in _section(lines, "StackFrames").items()}
    out = {}
    for line in lines:
        head = re.match(r"\s*(?:ROOT\s+)?%?([^\s=%]+)\s+=\s", line)
        op_name = re.search(r'metadata=\{[^}]*op_name="([^"]*)"', line)
        if not head or not op_name:
            continue
        source = ""
        frame = re.search(r"metadata=\{[^}]*stack_frame_id=(\d+)", line)
        loc = locations.get(frames.get(int(frame.group(1)), {}).get("file_location_id", 0)) \
            if frame else None
        if loc and loc.get("file_name_id") in files:
            source = f"{Path(files[loc['file_name_id']]).name}:{loc.get('line', 0)}"
        elif m := re.search(r'source_file="([^"]*)"\s+source_line=(\d+)', line):
            source = f"{Path(m.group(1)).name}:{m.group(2)}"
        out[head.group(1)] = {"op_name": re.sub(r"^jit\([^/]*\)/", "", op_name.group(1)),
                              "source": source}
    return out


def annotate(summary: dict, sources: dict[str, dict]) -> dict:
    """The summary with each top op's "op_name" and "source" (see `hlo_sources`), looked up by
    its event's hlo_op argument or else its name (a GPU kernel is named after its fusion,
    dots as underscores)."""
    by_kernel_name = {k.replace(".", "_"): v for k, v in sources.items()}
    top = []
    for op in summary["top"]:
        origin = (sources.get(op.get("hlo_op", "")) or sources.get(op["name"])
                  or by_kernel_name.get(op["name"]) or {"op_name": "", "source": ""})
        top.append({**op, **origin})
    return {**summary, "top": top}


def title(summary: dict, what: str = "one call") -> str:
    """The table's title: what was traced, where the time was read, busy time and span."""
    if summary["source"] == "device":
        where = "device time: the kernels and copies on the GPU streams"
    elif summary["ops"]:
        where = ("no device events in this trace, so host time: the XLA runtime's op thunks "
                 "on the host threads (self time)")
    else:
        where = "no device events in this trace and no XLA op events on the host either"
    return (f"Top {len(summary['top'])} of {summary['ops']} ops, {what}; {where}; "
            f"{summary['busy_us'] / 1e3:.2f} ms busy over a {summary['span_us'] / 1e3:.2f} ms span")


def markdown(summary: dict, what: str = "one call", width: int = 70) -> str:
    """The summary as a Markdown table under its title; op names cut to `width` characters."""
    lines = [title(summary, what), "",
             "| # | op | calls | total ms | share | us per call | source | jax op |",
             "|---:|---|---:|---:|---:|---:|---|---|"]
    for i, op in enumerate(summary["top"], 1):
        name, jax_op = _cut(op["name"], width), _cut(op.get("op_name", ""), width, tail=True)
        lines.append(f"| {i} | `{name}` | {op['calls']} | {op['total_us'] / 1e3:.3f} | "
                     f"{100 * op['share']:.1f}% | {op['total_us'] / op['calls']:.1f} | "
                     f"{op.get('source', '')} | {f'`{jax_op}`' if jax_op else ''} |")
    return "\n".join(lines)


def _cut(text: str, width: int, tail: bool = False) -> str:
    """`text` at most `width` characters (its start, or with `tail` its end), pipes escaped."""
    if len(text) > width:
        text = "..." + text[3 - width:] if tail else text[:width - 3] + "..."
    return text.replace("|", "\\|")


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
