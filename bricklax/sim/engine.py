"""What steps the physics of a control step: MJX, or native MuJoCo called from the jitted program.

Both engines take the env's MJX `Data` (one world, or a batch under `vmap`) and return it
`substeps` physics steps later, with every field the env reads after a step brought up to date:
qpos, qvel, act, time, the solver's warm start, the body, geom, site and camera poses, cdof,
subtree_com, and the held brick's contacts. The `Data` pytree stays the only state, so resets,
masking, checkpoints and brax's wrappers see no difference.

- `MjxEngine`: `mjx.step` in a `fori_loop`, on whatever device jax runs on.
- `NativeEngine`: one `jax.pure_callback` per control step for the whole batch (its
  `vmap_method="broadcast_all"` hands the callback every world at once). The callback loads each
  world's state into a `mujoco.batch.Batch` row, steps every world `substeps` times on MuJoCo's
  C thread pool from the same compiled `MjModel`, and copies the state and the derived fields
  back. On a CPU this is about a hundred times the MJX-JAX step (benchmarks/RESULTS.md);
  MuJoCo's own documentation says MJX is built for thousands of worlds on an accelerator.

The derived fields keep MJX's lag: `mj_step`, like `mjx.step`, runs the kinematics before it
integrates, so after a step `xpos`, `geom_xpos`, `cdof` and the contacts describe the state one
substep before `qpos`. The contacts come back reduced: MuJoCo's contact sensors (one per
contact pair of the held brick with an obstacle, `model.load_model(contact_sensors=True)`) give
the smallest distance of each pair, written into the first slots of MJX's contact arrays
(`geom1`, `geom2`, `dist`); the other slots read as far apart. That is all that the env's
collision test reads of them.

A world that diverges (MuJoCo's mjWARN_BADQPOS / BADQVEL / BADQACC: native MuJoCo resets such a
world by itself and goes on) comes back with NaN qpos and qvel, so that the env's finite check
counts and resets it as under MJX. An error MuJoCo raises in a world becomes a Python
`NativeStepError` that names the world and MuJoCo's message.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import threading
import time

import jax
import jax.numpy as jnp
import mujoco
import mujoco.batch
import numpy as np
from mujoco import mjx

from bricklax.sim import model

ENGINES = ("auto", "mjx", "native")
# state fields sent to the host each call (the rest of MuJoCo's integration state, history,
# userdata, plugin state, is zero in this cell and stays zero)
STATE_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "qfrc_applied",
                "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat")
# state fields the step changes, and the derived fields the env and its renderer read after it
STEPPED_FIELDS = ("time", "qpos", "qvel", "act", "qacc_warmstart")
DERIVED_FIELDS = ("xpos", "xquat", "xmat", "geom_xpos", "geom_xmat", "site_xpos", "site_xmat",
                  "cam_xpos", "cam_xmat", "cdof", "subtree_com")
DIVERGED = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                              mujoco.mjtWarning.mjWARN_BADQACC)]
FAR = 1.0  # m: the distance a contact slot with no contact reads


class NativeStepError(RuntimeError):
    """MuJoCo raised an error while stepping some worlds natively."""


def resolve(engine: str, backend: str | None = None) -> str:
    """The engine that `engine` means on `backend` (default: jax's): "auto" is native MuJoCo
    where jax computes on the CPU, MJX on an accelerator."""
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r} is invalid (choose from {', '.join(ENGINES)})")
    if engine != "auto":
        return engine
    return "native" if (backend or jax.default_backend()) == "cpu" else "mjx"


def contacts(data: mjx.Data):
    """MJX's contact arrays of `data` (geom1, geom2, dist, ...: one slot per contact the model
    can make). This and `with_contacts` are the one place that reaches into MJX's JAX
    implementation (`Data._impl`), where the contacts live."""
    return data._impl.contact


def with_contacts(data: mjx.Data, contact, **fields) -> mjx.Data:
    """`data` with these contact arrays (`contacts`' kind) and `fields` replaced."""
    return data.replace(**fields, _impl=data._impl.replace(contact=contact))


def cpu_threads() -> int:
    """The CPU cores this process may use (what `nthread=0` means)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class MjxEngine:
    """`substeps` calls of `mjx.step` (jittable, vmappable)."""

    name = "mjx"

    def __init__(self, mjx_model: mjx.Model, substeps: int):
        self.mjx_model, self.substeps = mjx_model, substeps

    def step(self, data: mjx.Data, eq_data: jax.Array | None = None) -> mjx.Data:
        """`eq_data`: this world's equality data in place of the model's (the grasp offset's
        weld); under vmap a batched field makes a batched model, as domain randomization does."""
        m = self.mjx_model if eq_data is None else self.mjx_model.replace(eq_data=eq_data)
        return jax.lax.fori_loop(0, self.substeps, lambda _, d: mjx.step(m, d), data)


@dataclasses.dataclass(frozen=True)
class ContactReport:
    """Which contact pairs come back, and where their sensors' values sit in `sensordata`."""

    geom1: np.ndarray  # (P,) geom ids
    geom2: np.ndarray  # (P,)
    found_adr: np.ndarray  # (P,) sensordata index of each sensor's "found" value
    dist_adr: np.ndarray  # (P,) and of its "dist"

    @classmethod
    def from_model(cls, mj_model: mujoco.MjModel, prefix: str) -> ContactReport:
        """The contact sensors named `prefix...` of `mj_model` (each: data="found dist",
        reduce="mindist", one geom against one geom)."""
        rows = []
        for i in range(mj_model.nsensor):
            sensor = mj_model.sensor(i)
            if not sensor.name.startswith(prefix):
                continue
            if (mj_model.sensor_type[i] != mujoco.mjtSensor.mjSENS_CONTACT
                    or mj_model.sensor_dim[i] != 2):
                raise ValueError(f"sensor {sensor.name!r} is not a 'found dist' contact sensor")
            adr = int(mj_model.sensor_adr[i])
            rows.append((int(mj_model.sensor_objid[i]), int(mj_model.sensor_refid[i]), adr,
                         adr + 1))
        cols = np.asarray(rows, np.int32).reshape(-1, 4).T
        return cls(*cols)

    @property
    def size(self) -> int:
        return len(self.geom1)


class NativeEngine:
    """`substeps` native `mj_step`s of every world, as one host call per control step.

    The host side is scratch: a pool of `mujoco.batch.Batch` objects, one per batch size and
    concurrent caller (shard_map calls once per device, from several threads), each fully
    written before it steps; nothing in it outlives a call."""

    name = "native"

    def __init__(self, mj_model: mujoco.MjModel, substeps: int, contacts: ContactReport,
                 contact_shape: int, nthread: int = 0):
        if contact_shape < contacts.size:
            raise ValueError(
                f"{contacts.size} reported contact pairs do not fit {contact_shape} contact slots")
        self.mj_model, self.substeps, self.contacts = mj_model, substeps, contacts
        self.nthread = nthread or cpu_threads()
        self._free: dict[int, list[mujoco.batch.Batch]] = {}
        # seconds spent in the host calls and in MuJoCo's step within them (benchmarks read
        # and clear it; nothing reads it inside the programs)
        self.timing: dict[str, float] = {}
        self._lock = threading.Lock()
        self._slot_geom1 = np.full(contact_shape, -1, np.int32)
        self._slot_geom2 = np.full(contact_shape, -1, np.int32)
        self._slot_geom1[: contacts.size] = contacts.geom1
        self._slot_geom2[: contacts.size] = contacts.geom2

    # --- the jax side -------------------------------------------------------------------------
    def step(self, data: mjx.Data, eq_data: jax.Array | None = None) -> mjx.Data:
        """`data` (one world, or a batch under vmap) `substeps` physics steps later; `eq_data`
        (each world's, as `MjxEngine.step`) is written into the batch's per-simulation copy of
        the model field. An engine's caller passes it always or never."""
        result_shape = {f: jax.ShapeDtypeStruct(getattr(data, f).shape, getattr(data, f).dtype)
                        for f in STEPPED_FIELDS + DERIVED_FIELDS}  # MJX's (3, 3) for MuJoCo's 9
        result_shape["contact_dist"] = jax.ShapeDtypeStruct((self._slot_geom1.size,), jnp.float32)
        inputs = {f: getattr(data, f) for f in STATE_FIELDS}
        if eq_data is not None:
            inputs["eq_data"] = eq_data
        shapes = {f: s.shape for f, s in result_shape.items()}
        out = jax.pure_callback(functools.partial(self._host_step, shapes=shapes), result_shape,
                                inputs, vmap_method="broadcast_all")
        dist = out.pop("contact_dist")
        contact = contacts(data)
        if contact.dist.shape[-1]:
            contact = contact.replace(
                dist=dist,
                geom1=jnp.broadcast_to(self._slot_geom1, contact.geom1.shape),
                geom2=jnp.broadcast_to(self._slot_geom2, contact.geom2.shape),
            )
        return with_contacts(data, contact, **out)

    # --- the host side ------------------------------------------------------------------------
    def _host_step(self, inputs: dict[str, np.ndarray], shapes) -> dict[str, np.ndarray]:
        start = time.perf_counter()
        lead = np.shape(inputs["qpos"])[:-1]  # () for one world, (n,) or more under vmap
        n = int(np.prod(lead, dtype=np.int64))
        batch = self._acquire(n)
        try:
            return self._run(batch, n, lead, inputs, shapes)
        finally:
            self._release(batch)
            self._count("call_s", time.perf_counter() - start)

    def _run(self, batch, n, lead, inputs, shapes):
        batch.state[:] = 0.0
        for field in STATE_FIELDS:
            value = np.asarray(inputs[field])
            if value.size:
                view = batch.bind(field)
                view[:] = value.reshape(view.shape)
        if "eq_data" in inputs:
            per_sim = batch.expand("eq_data")
            per_sim[:] = np.asarray(inputs["eq_data"]).reshape(per_sim.shape)
        batch.warning[:] = 0
        start = time.perf_counter()
        try:
            batch.step(nstep=self.substeps)
        except mujoco.batch.SimulationError as err:
            world = int(err.ids[0])
            raise NativeStepError(
                f"native MuJoCo failed in {len(err.ids)} of {n} worlds (first: world {world}): "
                f"{batch.error(world)}"
            ) from err
        self._count("step_s", time.perf_counter() - start)
        diverged = np.any(batch.warning[:, DIVERGED, 1] > 0, axis=1)
        out = {}
        for field in STEPPED_FIELDS + DERIVED_FIELDS:
            value = np.array(batch.bind(field), dtype=np.float32)
            if field in ("qpos", "qvel"):
                value[diverged] = np.nan
            out[field] = value.reshape(lead + shapes[field])
        dist = np.full((n, self._slot_geom1.size), FAR, np.float32)
        if self.contacts.size:
            sensors = batch.bind("sensordata")
            found = sensors[:, self.contacts.found_adr] > 0
            dist[:, : self.contacts.size] = np.where(found, sensors[:, self.contacts.dist_adr], FAR)
        out["contact_dist"] = dist.reshape(lead + (self._slot_geom1.size,))
        return out

    def _count(self, key: str, seconds: float) -> None:
        with self._lock:
            self.timing[key] = self.timing.get(key, 0.0) + seconds

    def _acquire(self, n: int) -> mujoco.batch.Batch:
        with self._lock:
            free = self._free.setdefault(n, [])
            if free:
                return free.pop()
        batch = mujoco.batch.Batch(self.mj_model, max(n, 1), nthread=self.nthread)
        # derived fields are copied out only where bound before the call
        for field in DERIVED_FIELDS + (("sensordata",) if self.contacts.size else ()):
            batch.bind(field)
        return batch

    def _release(self, batch: mujoco.batch.Batch) -> None:
        with self._lock:
            self._free.setdefault(batch.nsim, []).append(batch)


def make(name: str, mj_model: mujoco.MjModel, mjx_model: mjx.Model, ids, substeps: int,
         native_threads: int, contact_slots: int):
    """The engine `name` ("mjx" or "native", as `resolve` gives it) for the env's model; `ids`
    are its `model.SceneIds`, `contact_slots` the length of MJX's contact arrays."""
    if name == "mjx":
        return MjxEngine(mjx_model, substeps)
    contacts = ContactReport.from_model(mj_model, model.CONTACT_SENSOR_PREFIX)
    g1, g2, held = mj_model.pair_geom1, mj_model.pair_geom2, ids.brick_held_geom
    obstacle = np.isin(np.where(g1 == held, g2, g1), ids.obstacle_geoms)
    if contacts.size < int(np.sum(((g1 == held) | (g2 == held)) & obstacle)):
        raise ValueError(
            "engine='native' needs the held brick's contact sensors: build the model with "
            "bricklax.sim.model.load_model(..., contact_sensors=True)"
        )
    return NativeEngine(mj_model, substeps, contacts, contact_slots, native_threads)
