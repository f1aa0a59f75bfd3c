"""Batched closed-loop runs shared by sweeps and Monte Carlo: one compiled rollout per
(scene, timing, horizon, chunk size, dtype), resumable chunks written atomically, tables.

A chunk of worlds is one call of a ``jax.jit`` of ``jax.vmap`` over the rollout of one
world. Per world: the controller (gains and nominal models), the plant's perturbation
(:class:`objimp_jax.perturb.PlantPerturbation`: true object mass, inertia and centre of
mass, grasp offsets, arm link masses, joint friction), sensor noise and a PRNG key, and —
in a runner built with ``latency=True`` — an actuation delay and per-window jitter
(physics steps; see :mod:`objimp_jax.rollout`). The compiled function returns the
experiment's metrics only (not the trajectories), so chunks stay small.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import io
import json
import math
import os
import pathlib
import shutil
import time
import zipfile
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import metrics, perturb, plant, programs, progress, rollout, solvers
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import paper
from objimp_jax.grasp import GraspSet
from objimp_jax.outputs import LOCK, write_bytes, write_text  # the jobs write through these
from objimp_jax.params import gain_columns

AXES = "xyz"


@contextlib.contextmanager
def precision(name: str):
    """Run in ``name`` ("float32" or "float64"): MJX in float32 needs JAX's x64 mode off
    (with it on, parts of the step promote to float64). The previous mode is restored."""
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", name == "float64")
    try:
        yield jnp.float64 if name == "float64" else jnp.float32
    finally:
        jax.config.update("jax_enable_x64", previous)


@functools.cache
def batched_program(
    x64: bool,
    scene_name: str,
    coulomb_scale: float,
    timing: rollout.Timing,
    n_windows: int,
    kind: str,
    latency: bool,
    task_per_world: bool = False,
    bounds: metrics.Bounds = metrics.PAPER_BOUNDS,
):
    """The jitted, vmapped rollout of one world returning its metrics against ``bounds``;
    the task is shared by every world, or (``task_per_world``) batched with them, so that
    worlds of different moves of one scene and horizon run in one call. ``x64``: JAX's x64
    mode, in which the scene's nominal models are built and become the program's constants
    (a scene loaded in float32 would round a float64 run's models)."""
    scene = plant.load_scene(scene_name, coulomb_scale=coulomb_scale)
    run = rollout.make_mjx_rollout(scene, timing, n_windows)

    def one(mx0, d0, ctrl, task, pert, noise, key, delay, jitter):
        lat = (delay, jitter) if latency else ()
        d0 = d0.replace(qpos=perturb.held_home(scene, d0.qpos, pert))
        out = run(perturb.apply(mx0, scene, pert), d0, ctrl, task, noise, key, *lat)
        return metrics.rollout_metrics(kind, out, scene.grasps, bounds)

    task_axis = 0 if task_per_world else None
    return scene, jax.jit(jax.vmap(one, in_axes=(None, None, 0, task_axis, 0, 0, 0, 0, 0))), {}


@functools.cache
def home(scene_name: str, coulomb_scale: float, dtype: Any):
    scene = plant.load_scene(scene_name, coulomb_scale=coulomb_scale)
    return rollout.mjx_home(scene, dtype)


class Runner:
    """Everything fixed across the worlds of one run: experiment, scene, task, compiled code."""

    def __init__(self, exp: paper.Experiment, dtype: Any, timing: rollout.Timing | None = None, latency: bool = False):
        """``exp.solver`` is the plant's constraint-solver setting (:mod:`objimp_jax.solvers`)."""
        self.exp = exp
        self.dtype = dtype
        self.timing = paper.timing_for(exp) if timing is None else timing
        self.latency = latency
        self.n_windows = self.n_windows_for(exp)
        mx, self.d0 = home(exp.scene, exp.coulomb_scale, dtype)
        state = sum(int(np.asarray(x).nbytes) for x in jax.tree_util.tree_leaves(self.d0))
        scene = plant.load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
        self.world_bytes = world_bytes(self.n_windows, scene.k, dtype, state)
        chunk_size(1, 1, self.world_bytes)  # refuses a horizon that does not fit the device before anything is built
        self.scene, self._fn, self._exe = batched_program(
            bool(jax.config.jax_enable_x64),
            exp.scene,
            exp.coulomb_scale,
            self.timing,
            self.n_windows,
            exp.kind,
            latency,
            bounds=exp.bounds,
        )
        self.task = paper.build_task(exp, self.scene, dtype)
        self.mx = solvers.apply_solver(mx, exp.solver)
        self.compile_s = 0.0
        self.programs: dict[str, int] = {}  # compiled programs by where they came from (traced, cache)
        self.records: list[dict[str, Any]] = []  # each compiled program's source and seconds (Program.record)

    def n_windows_for(self, exp: paper.Experiment) -> int:
        scene = plant.load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
        return max(1, round(exp.duration / (self.timing.arm_every * scene.dt)))

    def controller(self, **gain_overrides: Any) -> rollout.Controller:
        gains = paper.make_gains(self.exp, self.scene, dtype=self.dtype, **gain_overrides)
        return rollout.nominal_controller(self.scene, gains, self.timing, self.dtype)

    def zero_noise(self) -> plant.SensorNoise:
        k = self.scene.k
        z = lambda *s: jnp.zeros(s, self.dtype)  # noqa: E731
        return plant.SensorNoise(wrench_std=z(6), wrench_bias=z(k, 6), q_std=z())

    def nominal_plants(self, obj_scale: Any) -> perturb.PlantPerturbation:
        """Plants that differ from the scene only by a factor on the object's mass (B,)."""
        scale = jnp.asarray(obj_scale, self.dtype)
        p = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(x, (len(scale), *x.shape)), perturb.nominal(self.scene, self.dtype)
        )
        return p.replace(object_mass_scale=scale)

    def run_gains(self, gains: list[dict[str, Any]], object_mass_scale: Any = None, seeds: Any = None):
        """Run one world per entry of ``gains`` (keyword overrides of the experiment's
        gains), each on the nominal plant with its object's mass times
        ``object_mass_scale`` (B,) (default 1), without sensor noise; per-world metrics.
        ``seeds`` (B,) name each world's (unused) noise stream, default 0..B-1."""
        b = len(gains)
        ctrls = stack([self.controller(**g) for g in gains])
        scale = np.ones(b) if object_mass_scale is None else np.asarray(object_mass_scale, float)
        noise = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b, *x.shape)), self.zero_noise())
        seeds = jnp.arange(b) if seeds is None else jnp.asarray(seeds)
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(0), i))(seeds)
        return self(ctrls, scale, noise, keys)

    def __call__(self, ctrls, plants, noise, keys, delay=None, jitter=None) -> dict[str, np.ndarray]:
        """Run one chunk; every argument has a leading world axis. ``plants`` is a batch of
        :class:`~objimp_jax.perturb.PlantPerturbation` or, for plants that differ only in
        the object's mass, (B,) factors on it; ``delay`` (B,) and ``jitter`` (B, n_windows)
        integers (physics steps) need a runner built with ``latency=True``."""
        args = self.program_args(ctrls, plants, noise, keys, delay, jitter)
        leaves, treedef = jax.tree_util.tree_flatten(args)
        key = treedef, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves)
        if key not in self._exe:
            t0 = time.perf_counter()
            prog = self.compile(args)
            self._exe[key] = prog
            self.programs[prog.source] = self.programs.get(prog.source, 0) + 1
            self.compile_s += time.perf_counter() - t0
        out = jax.block_until_ready(self._exe[key](*args))
        return jax.tree_util.tree_map(np.asarray, out)

    def program_args(self, ctrls, plants, noise, keys, delay=None, jitter=None) -> tuple:
        """The compiled rollout's arguments for one chunk (see :meth:`__call__`)."""
        if not isinstance(plants, perturb.PlantPerturbation):
            plants = self.nominal_plants(plants)
        plants = jax.tree_util.tree_map(lambda x: jnp.asarray(x, self.dtype), plants)
        b = len(plants.object_mass_scale)
        if (delay is not None or jitter is not None) and not self.latency:
            raise ValueError("this runner was built without latency")
        delay = jnp.zeros(b, jnp.int32) if delay is None else jnp.asarray(delay, jnp.int32)
        jitter = jnp.zeros((b, self.n_windows), jnp.int32) if jitter is None else jnp.asarray(jitter, jnp.int32)
        per_world = (ctrls, plants, noise, keys, delay, jitter)
        n_dev = len(jax.local_devices())
        if n_dev > 1 and b % n_dev == 0:
            per_world = rollout.shard_worlds(per_world)
        ctrls, plants, noise, keys, delay, jitter = per_world
        return (self.mx, self.d0, ctrls, self.task, plants, noise, keys, delay, jitter)

    def compile(self, args: tuple) -> programs.Program:
        """The batched rollout compiled for ``args`` (:meth:`program_args`), from the program
        cache where it holds it; recorded in :attr:`records`."""
        exp, t = self.exp, self.timing
        parts = {"scene": exp.scene, "coulomb_scale": exp.coulomb_scale, "kind": exp.kind, "latency": self.latency,
                 "n_windows": self.n_windows, "timing": t.key()}  # fmt: skip
        if exp.bounds != metrics.PAPER_BOUNDS:  # the metrics' bounds are part of the program
            parts["bounds"] = dataclasses.asdict(exp.bounds)
        prog = programs.compile_program("batched", self._fn, args, parts)
        self.records.append(prog.record())
        return prog


# Worlds per chunk when the config sets none (the config's ``chunk`` is an upper bound on
# it): on a GPU, the batch where the bench found the throughput's knee, per device; on a CPU,
# a batch that keeps the cores busy without a long wait for the first chunk.
GPU_CHUNK_PER_DEVICE = 16384
CPU_CHUNK = 32
# Fraction of the device's memory a chunk may plan to use (the rest for XLA's own buffers).
MEMORY_FRACTION = 0.5


def device_memory_bytes() -> int:
    """Memory of the first local device (a GPU's limit as JAX reports it; the host's RAM)."""
    dev = jax.local_devices()[0]
    stats = dev.memory_stats() if dev.platform != "cpu" else None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"])
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


# Host memory of one world (or sweep configuration) beyond the device's: its draws, its row
# of the results and of the tables, bytes; an upper estimate (4.9 kB measured with
# tracemalloc for the draws and table row of a world of montecarlo_demo.toml).
HOST_BYTES_PER_WORLD = 8192


def check_worlds(n: int, what: str) -> None:
    """Refuse ``n`` worlds (or configurations) whose draws and results would not fit in
    :data:`MEMORY_FRACTION` of the host's memory, before any is drawn.

    Raises:
      ObjimpError: with the estimate and the limit.
    """
    need = n * HOST_BYTES_PER_WORLD
    limit = int(MEMORY_FRACTION * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    if need > limit:
        raise ObjimpError(
            f"{n} {what} need about {need / 2**30:.3g} GiB of host memory for their draws and results and "
            f"{limit / 2**30:.3g} GiB can be used ({MEMORY_FRACTION:.0%} of the host's): run fewer"
        )


def world_bytes(n_windows: int, k: int, dtype: Any, state_bytes: int) -> int:
    """An estimate of one world's device memory in a batched rollout of ``k`` arms: its
    records over ``n_windows`` arm ticks (30 + 21 k numbers each: object pose and command,
    grasp positions and wrenches, joints, torques, estimates; the metrics read them, with
    temporaries of the same size, hence 3 times), and 4 times its plant state of
    ``state_bytes`` (the state and a step's temporaries)."""
    return int(3 * n_windows * (30 + 21 * k) * np.dtype(dtype).itemsize + 4 * state_bytes)


def chunk_size(requested: int | None, n_worlds: int, per_world_bytes: int) -> int:
    """Worlds per chunk: the device's default (:data:`GPU_CHUNK_PER_DEVICE` per GPU,
    :data:`CPU_CHUNK` on a CPU) bounded by ``requested`` (the config's ``chunk``), by the
    number of worlds and by what fits in :data:`MEMORY_FRACTION` of the device's memory.

    Raises:
      ObjimpError: where not even one world fits (a horizon too long for this device).
    """
    limit = int(MEMORY_FRACTION * device_memory_bytes())
    if per_world_bytes > limit:
        raise ObjimpError(
            f"one world needs about {per_world_bytes / 2**30:.3g} GiB of device memory and {limit / 2**30:.3g} GiB "
            f"can be used ({MEMORY_FRACTION:.0%} of the device's): shorten the duration"
        )
    devices = jax.local_devices()
    auto = GPU_CHUNK_PER_DEVICE * len(devices) if devices[0].platform == "gpu" else CPU_CHUNK
    chunk = min(auto, n_worlds, limit // per_world_bytes, *(() if requested is None else (requested,)))
    return max(1, int(chunk))


def stack(trees: list[Any]) -> Any:
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *trees)


def padded_chunks(n: int, chunk: int) -> list[np.ndarray]:
    """Index arrays of ``chunk`` worlds each; the last is padded by repeating its last index
    (so every chunk has one shape and one compiled executable); padding is dropped later."""
    out = []
    for i0 in range(0, n, chunk):
        idx = np.arange(i0, min(i0 + chunk, n))
        out.append(np.concatenate([idx, np.full(chunk - len(idx), idx[-1])]))
    return out


# ---------------------------------------------------------------- output folder and chunks


def prepare_dir(out: pathlib.Path, raw: dict[str, Any], fingerprint: str, force: bool, job: str | None = None) -> None:
    """Claim ``out`` for this config: refuse a different config's chunks unless ``force``.
    The lock file records the fingerprint and the ``job`` (``"sweep"``, ``"montecarlo"``)
    that owns the folder (:func:`objimp_jax.outputs.run_kind` reads it)."""
    lock = out / LOCK
    if lock.exists():
        try:
            old = json.loads(lock.read_text()).get("fingerprint")
        except (OSError, json.JSONDecodeError):
            old = None
        if old != fingerprint:
            if not force:
                raise ObjimpError(
                    f"{out} holds results of a different config (fingerprint {old}, this one {fingerprint}); "
                    "use another --out or pass --force to discard them"
                )
            shutil.rmtree(out / "chunks", ignore_errors=True)
    elif force:
        shutil.rmtree(out / "chunks", ignore_errors=True)
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    doc = {"fingerprint": fingerprint, **({"job": job} if job else {}), "config": raw}
    write_text(lock, json.dumps(doc, indent=2, default=str) + "\n")


def lock_fingerprint(out: pathlib.Path) -> str | None:
    """The fingerprint in ``out``'s lock file (``None`` without one)."""
    try:
        return json.loads((out / LOCK).read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        return None


def process_share(n_chunks: int, index: int | None = None, count: int | None = None) -> list[int]:
    """The chunks this process runs: every ``count``-th from ``index`` (JAX's process index
    and count by default; all chunks in a single-process run). Under JAX's multi-process
    runtime (``jax.distributed.initialize``) the processes of several hosts share one
    output folder on a shared filesystem and each runs its share."""
    index = jax.process_index() if index is None else index
    count = jax.process_count() if count is None else count
    return [c for c in range(n_chunks) if c % count == index]


WAIT_POLL_S = 2.0
# How long a process of a multi-process run waits for a peer's chunk before it gives up
# (``OBJIMP_PEER_TIMEOUT_S`` overrides it); at least 5 times its own slowest chunk.
PEER_TIMEOUT_S = 600.0
WORLDS_KEY = "_worlds"  # each chunk file holds the world indices it was run for
FINGERPRINT_KEY = "_fingerprint"  # ... and the fingerprint of the config it was run for


def load_chunk(path: pathlib.Path, idx: np.ndarray, fingerprint: str | None = None) -> dict[str, np.ndarray] | None:
    """The results in a chunk file if it is whole, holds exactly the worlds ``idx`` and (where
    ``fingerprint`` is given) was run for that config; ``None`` for a damaged, cut-short or
    foreign file (another run's, another chunk size). A chunk is an uncompressed zip
    (``np.savez``) whose members carry a CRC-32, checked as they are read: a flipped byte
    or a cut reads as damaged, not as other numbers."""
    try:  # the file opened here, so that it is closed where numpy's reader fails
        with open(path, "rb") as f, np.load(f) as z:
            res = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):  # CRC, truncation, not an npz
        return None
    worlds = res.pop(WORLDS_KEY, None)
    stamp = res.pop(FINGERPRINT_KEY, None)
    if fingerprint is not None and (stamp is None or str(stamp) != fingerprint):
        return None
    if worlds is None or worlds.shape != idx.shape or not np.array_equal(worlds, idx):
        return None
    if not res or any(np.shape(v)[:1] != (len(idx),) for v in res.values()):
        return None
    return res


def save_chunk(path: pathlib.Path, idx: np.ndarray, res: dict[str, np.ndarray], fingerprint: str | None = None) -> None:
    """Write a chunk's results atomically, with the world indices it holds and the config's
    fingerprint."""
    buf = io.BytesIO()
    stamp = {} if fingerprint is None else {FINGERPRINT_KEY: np.asarray(fingerprint)}
    np.savez(buf, **res, **{WORLDS_KEY: np.asarray(idx)}, **stamp)
    write_bytes(path, buf.getvalue())


class OutOfTime(Exception):
    """A job stopped between chunks at the time limit of :func:`time_limit` (its finished
    chunks are on disk: a rerun resumes)."""


_DEADLINE: list[float] = []  # time.perf_counter() by which no new chunk may be started


@contextlib.contextmanager
def time_limit(deadline: float | None):
    """Inside, :func:`run_chunks` starts no chunk it expects to end after ``deadline`` (a
    ``time.perf_counter()``; the slowest chunk so far is the estimate) and raises
    :class:`OutOfTime` instead; ``None``: no limit."""
    _DEADLINE.append(math.inf if deadline is None else deadline)
    try:
        yield
    finally:
        _DEADLINE.pop()


def run_chunks(
    out: pathlib.Path,
    n: int,
    chunk: int,
    run_chunk: Callable[[np.ndarray], dict[str, np.ndarray]],
    label: str,
    chunks: list[np.ndarray] | None = None,
    share: list[int] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Run (or load) every chunk of ``n`` worlds; returns per-world results (in world
    order) and timings.

    ``chunks`` (default: :func:`padded_chunks`) are index arrays of ``chunk`` worlds, each
    padded by repeating its last index; together they cover every world once (groups of
    worlds that need their own compiled rollout get chunks of their own). A chunk already on
    disk is loaded, not rerun, if it is whole and was run for the config of ``out``'s lock
    file (:func:`load_chunk`); a damaged or foreign one is run again, with a one-line
    warning. A new chunk is written atomically as soon as it is done, so an interrupted run
    continues where it stopped. This process runs the chunks of ``share`` (default
    :func:`process_share`) and waits for the other processes' chunks to appear. Progress:
    one bar (:mod:`objimp_jax.progress`).
    """
    chunks = padded_chunks(n, chunk) if chunks is None else chunks
    mine = set(process_share(len(chunks)) if share is None else share)
    paths = [out / "chunks" / f"chunk_{c:05d}.npz" for c in range(len(chunks))]
    fp = lock_fingerprint(out)
    loaded: dict[int, dict[str, np.ndarray]] = {}
    t_start, ran, reused = time.perf_counter(), 0, 0
    worlds_in = [len(np.unique(idx)) for idx in chunks]
    for c in sorted(mine):  # this process's chunks already on disk first, so the ETA counts only new work
        if paths[c].exists():
            got = load_chunk(paths[c], chunks[c], fp)
            if got is None:
                progress.write(f"{label}: {paths[c].name} is damaged or from another run; running it again")
            else:
                loaded[c], reused = got, reused + 1

    slowest = 0.0
    timeout = float(os.environ.get("OBJIMP_PEER_TIMEOUT_S", PEER_TIMEOUT_S))
    done = sum(worlds_in[c] for c in loaded)
    todo = [c for c in sorted(mine) if c not in loaded] + [c for c in range(len(chunks)) if c not in mine]
    with progress.Bar(n, label, "world", initial=done) as bar:
        for c in todo:
            idx, path = chunks[c], paths[c]
            if c not in mine:  # another process's chunk: wait for it, but not for ever
                t_wait = time.perf_counter()
                while (got := load_chunk(path, idx, fp) if path.exists() else None) is None:
                    if time.perf_counter() - t_wait > max(timeout, 5 * slowest):
                        raise ObjimpError(
                            f"{label}: no complete {path.name} from process {c % max(1, jax.process_count())} after "
                            f"{time.perf_counter() - t_wait:.0f} s: a peer process has stopped; rerun to resume"
                        )
                    time.sleep(WAIT_POLL_S)
                loaded[c] = got
            else:
                t_chunk = time.perf_counter()
                if _DEADLINE and t_chunk + slowest > _DEADLINE[-1]:
                    raise OutOfTime(f"{label}: time limit, {ran} chunks run and {reused} resumed of {len(chunks)}")
                r = run_chunk(idx)
                save_chunk(path, idx, r, fp)
                slowest = max(slowest, time.perf_counter() - t_chunk)
                loaded[c] = r
                ran += 1
            bar.update(worlds_in[c])
    results, order = [], []
    for c, idx in enumerate(chunks):
        n_real = worlds_in[c]
        results.append({k: v[:n_real] for k, v in loaded[c].items()})
        order.append(idx[:n_real])
    where = np.argsort(np.concatenate(order), kind="stable")
    if len(where) != n:
        raise ValueError(f"chunks cover {len(where)} worlds, not {n}")
    merged = {k: np.concatenate([r[k] for r in results])[where] for k in results[0]}
    return merged, {"chunks": len(chunks), "chunks_run": ran, "chunks_reused": reused, "chunk_size": chunk,
                    "wall_s": time.perf_counter() - t_start}  # fmt: skip


# ------------------------------------------------------------------------------- tables


def flat_columns(res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per-world metrics as 1-D columns: a (n, 3) metric becomes ``name_x``, ``_y``, ``_z``."""
    cols = {}
    for k, v in res.items():
        v = np.asarray(v)
        if v.ndim == 1:
            cols[k] = v
        else:
            flat = v.reshape(len(v), -1)
            names = AXES if flat.shape[1] == 3 else [str(i) for i in range(flat.shape[1])]
            for j, s in enumerate(names):
                cols[f"{k}_{s}"] = flat[:, j]
    return cols


def ordered(cols: dict[str, np.ndarray]) -> list[str]:
    """Metrics first, then ``pass_*``, then ``pass`` and the run's flags."""
    flags = ("pass", "diverged", "near_singular", "torque_saturated")
    m = [k for k in cols if not k.startswith("pass_") and k not in flags]
    return m + [k for k in cols if k.startswith("pass_")] + [k for k in flags if k in cols]


def _cell(v: Any) -> Any:
    if isinstance(v, np.bool_ | bool):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return repr(float(v))
    return v


def table(params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None) -> dict[str, Any]:
    """The columns of a results table: each row's parameters, then its metrics
    (:func:`ordered`). A vector gain (a tuple) becomes one numeric column per component,
    ``kp_x`` ... ``kp_rz`` or ``kp_trans``, ``kp_rot`` as it was given
    (:func:`objimp_jax.params.gain_columns`; ``grasps`` names per-component values); the
    value as configured stays in the run's JSON record."""
    out: dict[str, Any] = {}
    for n in list(params[0]) if params else []:
        vals = [p[n] for p in params]
        if any(isinstance(v, tuple) for v in vals):
            for suffix, col in gain_columns(n, vals, grasps).items():
                out[f"{n}_{suffix}" if suffix else n] = col
        else:
            out[n] = vals
    for k in ordered(cols):
        out[k] = np.asarray(cols[k])
    return out


def write_csv(
    path: pathlib.Path, params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None
) -> None:
    """:func:`table` as CSV (numbers at full precision), written atomically."""
    t = table(params, cols, grasps)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(list(t))
    for i in range(len(params)):
        w.writerow([_cell(c[i]) for c in t.values()])
    write_text(path, buf.getvalue())


def write_parquet(
    path: pathlib.Path, params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None
) -> bool:
    """:func:`table` as Parquet (typed columns, the same names and order as the CSV),
    written atomically; ``False`` (nothing written) where pyarrow is absent."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    buf = pa.BufferOutputStream()
    pq.write_table(pa.table(table(params, cols, grasps)), buf)
    write_bytes(path, buf.getvalue().to_pybytes())
    return True


def write_results(
    out: pathlib.Path, params: list[dict[str, Any]], cols: dict[str, np.ndarray], grasps: GraspSet | None = None
) -> list[str]:
    """``results.csv``, and ``results.parquet`` where pyarrow is installed; the names written."""
    write_csv(out / "results.csv", params, cols, grasps)
    parquet = write_parquet(out / "results.parquet", params, cols, grasps)
    return ["results.csv", *(["results.parquet"] if parquet else [])]


def versions() -> dict[str, str]:
    """The versions a job ran with (:func:`objimp_jax.backends.versions`) and its devices."""
    from objimp_jax import backends

    return {**backends.versions(), "device": str(jax.devices()[0]), "n_devices": str(len(jax.local_devices()))}


def jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        x = float(x)
        return x if np.isfinite(x) else None
    return x
