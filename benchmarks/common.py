"""What the benchmark scripts share, each function used by two scripts or more.

- the device line every table opens with, and the sweep over world counts and variants that
  keeps going when one size fails (an out-of-memory is a result);
- the arm's swing to the wall, which decides how much of the image the moving geoms cover;
- DAgger's teacher and the one-episode-per-world evaluation of a trained student;
- the PyBullet reference env's control steps per second;
- the top operations of a profiled call, read from the Chrome-format trace that
  `jax.profiler.trace(dir, create_perfetto_trace=True)` writes, each traced back to its jax op
  and source line through the compiled HLO's text (benchmarks/trace_summary.py tells how).
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import platform
import re
import time
from collections import defaultdict
from collections.abc import Callable, Iterable
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from bricklax.expert import ExpertConfig, make_expert_policy
from bricklax.expert.core import TcpIK, solve_placement
from bricklax.learn import networks
from bricklax.sim import contract, designs
from bricklax.sim import env as E
from bricklax.sim.batch import reset_batch, step_batch

# The device line and the sweep over (world count, variant) pairs

def device_header() -> str:
    dev = jax.devices()[0]
    return (f"device: {dev.device_kind} ({dev.platform}), jax {jax.__version__}, "
            f"mujoco {mujoco.__version__}, python {platform.python_version()}")


def run_variants(worlds: Iterable[int], variants: Iterable[str],
                 measure: Callable[[int, str], dict],
                 skip: Callable[[int, str], bool] = lambda n, v: False) -> list[dict]:
    """`measure(n_worlds, variant)` for every pair, each row printed as JSON when it is done; a
    pair that raises becomes a row with its error's first line."""
    variants = list(variants)
    rows = []
    for n in worlds:
        for variant in variants:
            if skip(n, variant):
                continue
            try:
                row = measure(n, variant)
            except Exception as exc:  # noqa: BLE001 - a failure at a size is a result
                row = {"worlds": n, "variant": variant, "error": str(exc).splitlines()[0][:160]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def print_table(header: str, rows: list[dict], columns: list[tuple[str, Callable[[dict], str]]]):
    """The rows as a Markdown table after the device line: `columns` are (title, cell) with
    `cell(row) -> str`; the first two columns are always worlds and variant (left-aligned
    variant, the rest right-aligned), and a failed row shows its error instead of cells."""
    print(f"\n{header}")
    print("| worlds | variant | " + " | ".join(title for title, _ in columns) + " |")
    print("|---:|---|" + "---:|" * len(columns))
    for r in rows:
        cells = ([r["error"]] + [""] * (len(columns) - 1) if "error" in r
                 else [cell(r) for _, cell in columns])
        print(f"| {r['worlds']} | {r['variant']} | " + " | ".join(cells) + " |")


# The arm over the wall: a benchmark that only holds the post-pick pose, over the pile and
# mostly out of view, would flatter the render's culling

def reach_actions(env: E.BrickEnv, states) -> jax.Array:
    """(n, 6) actions in [-1, 1]: each world's placement pose for its own target brick (the
    expert's IK from its current joints). Held as the command, the arm swings from the pile to
    the wall at the rated joint speeds and stays there (a world reset meanwhile keeps the old
    world's pose: what matters here is that the arm is over the wall, in view)."""
    ik = TcpIK(env)

    def one(data, info):
        q = data.qpos[env.ids.arm_qpos]
        _, q_place, _, _ = solve_placement(ik, q, info["target_pos"], info["target_quat"], data)
        return contract.normalize_joints(q_place)

    return jax.vmap(one)(states.pipeline_state, states.info)


def reach_states(env: E.BrickEnv, key, n_worlds: int, steps: int = 15):
    """Batched env states `steps` control steps into `reach_actions`' swing (15: the arm
    over the wall, where the moving geoms cover the most of the image; benchmarks/RESULTS.md)."""

    @jax.jit
    def run(key):
        state = reset_batch(env, key, n_worlds)
        action = reach_actions(env, state)
        return jax.lax.fori_loop(0, steps, lambda _, s: step_batch(env, s, action), state)

    return run(key)


# DAgger's teacher and the student measured on a pool of designs

def teacher_factory(env, expert: ExpertConfig | None = None):
    """The batched expert as DAgger's teacher (ExpertConfig defaults unless given)."""
    return make_expert_policy(env, expert or ExpertConfig())


def expert_config(overrides: dict):
    """An ExpertConfig with these fields replaced; unknown names are a ValueError."""
    known = {f.name for f in dataclasses.fields(ExpertConfig)}
    if unknown := sorted(set(overrides) - known):
        raise ValueError(f"unknown ExpertConfig setting(s) {unknown}")
    return ExpertConfig(**overrides)


def make_evaluator(cfg, pool, n_worlds: int, seed: int):
    """params -> rates of one deterministic episode per world on `pool` (one compile for any
    params of this shape): success, strict success, collision, timeout, mean return, and what
    the failures looked like: for time-outs the final position / angle error, the brick's
    speed and the share that sat inside the paper's tolerance (kept from success only by not
    coming to rest); for collisions the mean step at which they happened."""
    env = E.BrickEnv(pool, dataclasses.replace(cfg.env, auto_reset=False))
    module = networks.policy_module()
    names = ("success", "strict_success", "collision", "timeout")
    brick_speed = jax.vmap(lambda d: jnp.linalg.norm(env.held_brick_velocity(d)[0]))

    @jax.jit
    def run(params):
        state = reset_batch(env, jax.random.PRNGKey(seed), n_worlds)

        def body(carry, _):
            state, finished, ret, acc, last = carry
            state = step_batch(env, state, networks.apply_policy(params, state.obs, module))
            live = ~finished
            ret = ret + jnp.where(live, state.reward, 0.0)
            first = (state.done > 0) & live
            acc = {k: acc[k] + jnp.sum(jnp.where(first, state.metrics[k], 0.0)) for k in acc}
            speed = brick_speed(state.pipeline_state)
            now = {"pos": state.metrics["position_error"],
                   "ang": state.metrics["angle_error_deg"], "speed": speed,
                   "steps": state.metrics["episode_steps"],
                   "timeout": state.metrics["timeout"], "collision": state.metrics["collision"]}
            last = {k: jnp.where(first, now[k], last[k]) for k in last}
            return (state, finished | first, ret, acc, last), None

        zeros = jnp.zeros(n_worlds)
        init = (state, jnp.zeros(n_worlds, bool), zeros, {k: jnp.zeros(()) for k in names},
                {k: zeros for k in ("pos", "ang", "speed", "steps", "timeout", "collision")})
        (_, finished, ret, acc, last), _ = jax.lax.scan(body, init, None, length=cfg.env.max_steps)
        return finished.sum(), ret.mean(), acc, last

    def evaluate(params) -> dict:
        n, ret, acc, last = run(params)
        n = max(int(n), 1)
        out = {
            "episodes": int(n),
            "mean_return": float(ret),
            **{f"{k}_rate": float(v) / n for k, v in acc.items()},
        }
        return {**out, **failure_summary(last)}

    return evaluate


def failure_summary(last) -> dict:
    """Medians over the time-outs, and the mean collision step, of the terminal readings."""
    last = {k: np.asarray(v) for k, v in last.items()}
    out = {}
    timeouts = last["timeout"] > 0
    if timeouts.any():
        t = {k: v[timeouts] for k, v in last.items()}
        out["timeout_pos_err_m"] = float(np.median(t["pos"]))
        out["timeout_ang_err_deg"] = float(np.median(t["ang"]))
        out["timeout_speed_m_s"] = float(np.median(t["speed"]))
        out["timeout_in_tolerance"] = float(np.mean((t["pos"] < 0.15) & (t["ang"] < 7.0)))
    collisions = last["collision"] > 0
    if collisions.any():
        out["collision_mean_step"] = float(last["steps"][collisions].mean())
    return out


def parse_overrides(pairs) -> dict:
    """KEY=VALUE config overrides: VALUE read as JSON (numbers, true/false), else a string."""
    out = {}
    for pair in pairs or ():
        key, _, value = pair.partition("=")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


# The PyBullet reference env

def measure_reference(
    n_steps: int = 500, render_camera: bool = True, servo: str = "matched", image_size: int = 64
) -> float:
    """Control steps per second of one reference env (random actions, auto-reset)."""
    # imported here: only this function needs pybullet, which announces itself on import
    from bricklax.reference import PyBulletBrickEnv, ReferenceConfig

    config = ReferenceConfig(
        image_height=image_size, image_width=image_size, render_camera=render_camera, servo=servo
    )
    env = PyBulletBrickEnv(designs.training_pool(10).designs, config)
    try:
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        env.step(np.zeros(6))  # compiles the jitted reward once, outside the timing
        actions = rng.uniform(-1.0, 1.0, (n_steps, 6))
        start = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return n_steps / (time.perf_counter() - start)
    finally:
        env.close()


# Chrome-format traces of one profiled call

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
    events of XLA execution): complete events with a duration. On a GPU the kernels and copies
    on the "Stream #..." threads of the "/device:..." processes (derived lines such as "XLA
    Ops" would count them twice); a device process with no stream threads counts whole; with
    no device events, the host events that carry an "hlo_op" argument (the CPU's thunks)."""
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
