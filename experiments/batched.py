"""Batched closed-loop runs shared by sweeps and Monte Carlo: one compiled metrics program
per (scene, timing, horizon, chunk size, dtype) and the device memory a chunk of worlds needs.

A chunk of worlds is one call of a ``jax.jit`` of ``jax.vmap`` over the rollout of one
world (:func:`objimp_jax.engine.world_rollout`) on a batch of
:class:`~objimp_jax.engine.World`; the compiled program returns the experiment's metrics
only (not the trajectories), so chunks stay small. Chunks on disk:
:mod:`objimp_jax.experiments.chunks`; tables: :mod:`objimp_jax.experiments.tables`.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import controller, engine, metrics, mjx_loop, perturb, plant, programs, sharding, solvers
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import paper


@functools.cache
def batched_program(
    x64: bool,
    scene_name: str,
    coulomb_scale: float,
    timing: controller.Timing,
    n_windows: int,
    kind: str,
    task_per_world: bool = False,
    bounds: metrics.Bounds = metrics.PAPER_BOUNDS,
):
    """The jitted, vmapped rollout of one world returning its metrics against ``bounds``,
    called as ``(mx, d0, task, worlds)``; the task is shared by every world, or
    (``task_per_world``) batched with them, so that worlds of different moves of one scene
    and horizon run in one call. ``x64``: JAX's x64 mode, in which the scene's nominal
    models are built and become the program's constants (:func:`objimp_jax.engine.scene`)."""
    scene = engine.scene(scene_name, coulomb_scale)
    rollout, in_axes = engine.world_rollout(scene, timing, n_windows, task_per_world)

    def one(mx0, d0, task, world):
        return metrics.rollout_metrics(kind, rollout(mx0, d0, task, world), scene.nominal.grasps, bounds)

    return scene, jax.jit(jax.vmap(one, in_axes=in_axes)), {}


@functools.cache
def home(scene_name: str, coulomb_scale: float, dtype: Any):
    return mjx_loop.mjx_home(engine.scene(scene_name, coulomb_scale), dtype)


class Runner:
    """Everything fixed across the worlds of one run: experiment, scene, task, compiled code."""

    def __init__(
        self, exp: paper.Experiment, dtype: Any, timing: controller.Timing | None = None, latency: bool = False
    ):
        """``exp.solver`` is the plant's constraint-solver setting (:mod:`objimp_jax.solvers`);
        ``latency``: the run draws its worlds' actuation delays and jitters (the program is
        the same either way: every world carries them, zero where none is drawn)."""
        self.exp = exp
        self.dtype = dtype
        self.timing = paper.timing_for(exp) if timing is None else timing
        self.latency = latency
        self.scene = engine.scene(exp.scene, exp.coulomb_scale)
        self.n_windows = self.n_windows_for(exp)
        mx, self.d0 = home(exp.scene, exp.coulomb_scale, dtype)
        state = sum(int(np.asarray(x).nbytes) for x in jax.tree_util.tree_leaves(self.d0))
        self.world_bytes = world_bytes(self.n_windows, self.scene.k, dtype, state)
        chunk_size(1, 1, self.world_bytes)  # refuses a horizon that does not fit the device before anything is built
        _, self._fn, self._exe = batched_program(
            bool(jax.config.jax_enable_x64),
            exp.scene,
            exp.coulomb_scale,
            self.timing,
            self.n_windows,
            exp.kind,
            bounds=exp.bounds,
        )
        self.task = paper.build_task(exp, self.scene, dtype)
        self.mx = solvers.apply_solver(mx, exp.solver)
        self.compile_s = 0.0
        self.programs: dict[str, int] = {}  # compiled programs by where they came from (traced, cache)
        self.records: list[dict[str, Any]] = []  # each compiled program's source and seconds (Program.record)

    def n_windows_for(self, exp: paper.Experiment) -> int:
        scene = engine.scene(exp.scene, exp.coulomb_scale)
        return self.timing.windows(exp.duration, scene.dt)

    def controller(self, **gain_overrides: Any) -> controller.Controller:
        gains = paper.make_gains(self.exp, self.scene, dtype=self.dtype, **gain_overrides)
        return controller.nominal_controller(self.scene, gains, self.timing, self.dtype)

    def zero_noise(self) -> plant.SensorNoise:
        return plant.SensorNoise.none(self.scene.k, self.dtype)

    def nominal_plants(self, obj_scale: Any) -> perturb.PlantPerturbation:
        """Plants that differ from the scene only by a factor on the object's mass (B,)."""
        scale = jnp.asarray(obj_scale, self.dtype)
        p = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(x, (len(scale), *x.shape)), perturb.nominal(self.scene, self.dtype)
        )
        return p.replace(object_mass_scale=scale)

    def worlds(self, ctrls, plants, noise, keys, delay=None, jitter=None) -> engine.World:
        """A batch of worlds (a leading world axis on every argument): ``plants`` is a batch
        of :class:`~objimp_jax.perturb.PlantPerturbation` or, for plants that differ only in
        the object's mass, (B,) factors on it; ``delay`` (B,) and ``jitter`` (B, n_windows)
        integers (physics steps, zero where not given)."""
        if not isinstance(plants, perturb.PlantPerturbation):
            plants = self.nominal_plants(plants)
        return engine.worlds(ctrls, plants, noise, keys, self.n_windows, self.dtype, delay, jitter)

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
        return self(self.worlds(ctrls, scale, noise, keys))

    def __call__(self, worlds: engine.World) -> dict[str, np.ndarray]:
        """Run one chunk of ``worlds`` (:meth:`worlds`); per-world metrics."""
        args = self.program_args(worlds)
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

    def program_args(self, worlds: engine.World) -> tuple:
        """The compiled program's arguments ``(mx, d0, task, worlds)`` for one chunk, the
        worlds spread over the local devices where their number divides."""
        n_dev = len(jax.local_devices())
        if n_dev > 1 and worlds.n % n_dev == 0:
            worlds = sharding.shard_worlds(worlds)
        return (self.mx, self.d0, self.task, worlds)

    def compile(self, args: tuple) -> programs.Program:
        """The batched rollout compiled for ``args`` (:meth:`program_args`), from the program
        cache where it holds it; recorded in :attr:`records`."""
        prog = lower_batched(self._fn, args, self.exp, self.timing, self.n_windows).compile()
        self.records.append(prog.record())
        return prog


def lower_batched(
    fn: Any,
    args: tuple,
    exp: paper.Experiment,
    timing: controller.Timing,
    n_windows: int,
    compiler_options: dict[str, Any] | None = None,
) -> programs.Lowered:
    """:func:`batched_program`'s ``fn`` of ``exp`` for ``args``, traced or read from the program
    cache under one key for every caller (the jobs' runner, the bench), not compiled yet."""
    parts = {"scene": exp.scene, "coulomb_scale": exp.coulomb_scale, "kind": exp.kind, "n_windows": n_windows,
             "timing": timing.key()}  # fmt: skip
    if exp.bounds != metrics.PAPER_BOUNDS:  # the metrics' bounds are part of the program
        parts["bounds"] = dataclasses.asdict(exp.bounds)
    return programs.lower_program("batched", fn, args, parts, compiler_options)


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
    records over ``n_windows`` arm ticks (30 + 23 k numbers each: object pose and command,
    grasp positions and wrenches, joints, torques, self-motion, estimates; the metrics read them, with
    temporaries of the same size, hence 3 times), and 4 times its plant state of
    ``state_bytes`` (the state and a step's temporaries)."""
    return int(3 * n_windows * (30 + 23 * k) * np.dtype(dtype).itemsize + 4 * state_bytes)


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
