"""Batched MJX closed-loop rollouts (``per_batch``, and ``scaling`` over devices): the tracing and
compilation of every batched program of the bench (:class:`Compiler`), and the throughput of
``jax.vmap`` over worlds under one ``jax.jit`` at each batch size.

The rollouts measured are the jobs' own program (:func:`objimp_jax.experiments.batched.batched_program`:
sweeps and Monte Carlo run it, with the figure's metrics of every world), compiled through the
program cache under the jobs' key: a job of the same shape after a bench, or a bench after it,
compiles nothing again."""

from __future__ import annotations

import concurrent.futures
import dataclasses
import threading
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import engine, perturb, plant, programs, sharding
from objimp_jax.bench.common import (
    Setup,
    log,
    median,
    memory_analysis,
    now,
    scaled,
    time_runs,
    windows_for,
    world_scales,
)
from objimp_jax.experiments import batched


def batched_rollout(setup: Setup, n_windows: int) -> Callable:
    """The jobs' batched program of the setup's experiment on ``n_windows``, ``(mx, d0, task,
    worlds) -> per-world metrics`` (jitted)."""
    exp = setup.exp
    x64 = bool(jax.config.jax_enable_x64)
    return batched.batched_program(x64, exp.scene, exp.coulomb_scale, setup.timing, n_windows, exp.kind,
                                   bounds=exp.bounds)[1]  # fmt: skip


def world_batch(setup: Setup, batch: int, n_windows: int) -> engine.World:
    """``batch`` worlds of the nominal plant, without sensor noise, world ``i`` with its
    target stiffness and damping scaled by :func:`world_scales`'s ``i``-th factor (the C
    engine's bench runs the same worlds)."""
    dtype = setup.dtype
    s = world_scales(batch, dtype)
    ctrls = jax.vmap(lambda x: scaled(setup.ctrl, x))(s)
    k = setup.scene.k
    each = lambda tree: jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (batch, *jnp.shape(x))), tree)  # noqa: E731
    plants, noise = each(perturb.nominal(setup.scene, dtype)), each(plant.SensorNoise.none(k, dtype))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(0), i))(jnp.arange(batch))
    return engine.worlds(ctrls, plants, noise, keys, n_windows, dtype)


@dataclasses.dataclass
class _Program:
    """A traced program on its way to be compiled and run."""

    name: str
    args: tuple
    batch: int = 1
    n_windows: int = 0
    lowered: Any = None
    lower_s: float = 0.0
    compiled: Any = None
    compile_s: float = 0.0
    alone: bool = False
    future: Any = None
    n_devices: int = 1
    task: Callable[[], tuple[Any, float]] | None = None  # compiles it: (executable, compile s)
    source: str = "traced"  # where a program-cache compile found it (programs.Program.source)
    executable: Any = None  # XLA's executable (memory_analysis)


# Compiler options of the MJX programs; --quick trades run speed for compile time
# (programs.FAST_COMPILER_OPTIONS), since an MJX rollout compiles for minutes on a small CPU.
COMPILER_OPTIONS: dict[str, Any] = {}  # those of the current run, set by objimp_jax.bench.run.run


def compile_timed(lowered: Any) -> tuple[Any, float]:
    """Compile ``lowered`` with :data:`COMPILER_OPTIONS`; returns the executable and the seconds it took."""
    t = now()
    c = lowered.compile(compiler_options=dict(COMPILER_OPTIONS)) if COMPILER_OPTIONS else lowered.compile()
    return c, now() - t


class Compiler:
    """Traces on the caller's thread, compiles on ``workers`` threads.

    With ``first_alone``, the first program compiles with no other compilation beside it
    (only the tracing of the next programs): its time is the honest compile time. The
    others wait for it, then compile side by side. ``wait`` returns once all are compiled,
    so that no compilation overlaps a timed run.
    """

    def __init__(self, workers: int, first_alone: bool = True):
        self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, workers))
        self.first_alone = first_alone
        self.first: Any = None
        self.queue: list[_Program] = []
        self.lock = threading.Lock()
        self.programs: list[_Program] = []
        self.errors: dict[str, str] = {}

    def add(self, name: str, fn: Callable, args: tuple, **fields: Any) -> _Program:
        """Trace ``fn`` for ``args`` here and queue its compile."""
        p = _Program(name=name, args=args, **fields)
        t = now()
        p.lowered = jax.jit(fn).lower(*args)
        p.lower_s = now() - t
        p.task = lambda: compile_timed(p.lowered)
        log(f"  {name}: traced in {p.lower_s:.1f} s")
        return self._queue(p)

    def add_lowered(self, name: str, lowered: programs.Lowered, args: tuple, **fields: Any) -> _Program:
        """Queue a program traced (or read) through the program cache
        (:func:`objimp_jax.programs.lower_program`): only XLA's compile is left."""
        p = _Program(name=name, args=args, lower_s=lowered.trace_s, source=lowered.source, **fields)

        def task() -> tuple[Any, float]:
            prog = lowered.compile()
            p.executable = prog.executable
            return prog, prog.compile_s

        p.task = task
        how = "traced" if p.source == "traced" else f"read from the program {p.source}"
        log(f"  {name}: {how} in {p.lower_s:.1f} s")
        return self._queue(p)

    def _queue(self, p: _Program) -> _Program:
        self.programs.append(p)
        with self.lock:
            if self.first is None and self.first_alone:
                p.alone = True
                p.future = self.first = self.pool.submit(p.task)
                self.first.add_done_callback(lambda _: self._flush())
            elif self.first is not None and not self.first.done():
                self.queue.append(p)
            else:
                p.future = self.pool.submit(p.task)
        return p

    def _flush(self) -> None:
        with self.lock:
            for p in self.queue:
                p.future = self.pool.submit(p.task)
            self.queue = []

    def wait(self, deadline: float | None = None) -> list[str]:
        """Wait for every compilation, or until ``deadline`` (a ``time.perf_counter()``);
        returns the names of the programs still compiling then."""

        def left() -> float | None:
            return None if deadline is None else max(0.0, deadline - now())

        late = []
        if self.first is not None:
            concurrent.futures.wait([self.first], timeout=left())
            if self.first.done():
                self._flush()
        for p in self.programs:
            if p.compiled is not None:
                continue
            if p.future is None:  # still queued behind the first
                late.append(p.name)
                continue
            try:
                p.compiled, p.compile_s = p.future.result(timeout=left())
            except concurrent.futures.TimeoutError:
                late.append(p.name)
                continue
            except Exception as e:  # a program that does not compile is reported, not fatal
                self.errors[p.name] = f"{type(e).__name__}: {str(e)[:800]}"
                log(f"  {p.name}: compilation failed: {self.errors[p.name][:300]}")
                continue
            p.lowered = None
            log(f"  {p.name}: compiled in {p.compile_s:.1f} s{' (alone)' if p.alone else ''}")
        self.pool.shutdown(wait=not late, cancel_futures=True)
        self.late = late
        return late


class MjxBench:
    """Throughput of batched MJX rollouts at each batch size: ``prepare`` traces and hands the
    programs to the compiler; ``measure`` runs them (median of ``repeats`` after a warm-up)."""

    def __init__(self, setup: Setup, compiler: Compiler):
        self.setup, self.compiler = setup, compiler
        self.progs: list[_Program] = []

    def prepare(self, batches: Sequence[int], steps: int, env_steps_per_run: float | None, min_windows: int) -> None:
        setup = self.setup
        for b in batches:
            nw = windows_for(b, steps, setup.timing.arm_every, env_steps_per_run, min_windows)
            args = (setup.mx, setup.d0, setup.task, world_batch(setup, b, nw))
            self.progs.append(self.add(f"rollout batch {b}", args, nw, batch=b))

    def add(self, name: str, args: tuple, n_windows: int, **fields: Any) -> _Program:
        """The jobs' program for ``args`` ``(mx, d0, task, worlds)``, traced here (or read from
        the program cache) and queued to compile."""
        setup, options = self.setup, dict(COMPILER_OPTIONS) or None
        fn = batched_rollout(setup, n_windows)
        lowered = batched.lower_batched(fn, args, setup.exp, setup.timing, n_windows, options)
        return self.compiler.add_lowered(name, lowered, args, n_windows=n_windows, **fields)

    def measure(self, repeats: int) -> list[dict[str, Any]]:
        arm_every = self.setup.timing.arm_every
        rows = []
        for p in self.progs:
            runs, out = time_runs(p.compiled, p.args, repeats)
            run_s = median(runs)
            n_steps = p.n_windows * arm_every
            row = {
                "batch": p.batch,
                "env_steps_per_s": p.batch * n_steps / run_s,
                "run_s": run_s,
                "runs_s": runs,
                "physics_steps": n_steps,
                "n_windows": p.n_windows,
                "lower_s": p.lower_s,
                "compile_s": p.compile_s,
                "compile_alone": p.alone,
                "program_source": p.source,
                "memory": memory_analysis(p.executable),
                "diverged_worlds": int(np.sum(np.asarray(out["diverged"]))),
                "pos_err_max_m": float(np.max(np.asarray(out["pos_err_max_m"]))),
            }
            rows.append(row)
            log(f"  batch {p.batch}: {row['env_steps_per_s']:.4g} env-steps/s ({run_s:.3f} s for {n_steps} steps)")
            p.compiled = None
        return sorted(rows, key=lambda r: r["batch"])


def device_counts(n_local: int) -> list[int]:
    """1, 2, 4, 8, ... up to the number of local devices (and that number itself)."""
    out = [n for n in (1, 2, 4, 8, 16, 32, 64) if n <= n_local]
    return out if out[-1] == n_local else [*out, n_local]


class ScalingBench(MjxBench):
    """Env-steps per second against the number of devices: ``per_device`` worlds on each of
    the first n local devices (the batch sharded over them with ``jax.sharding`` by
    :func:`objimp_jax.sharding.shard_worlds`), every device running the horizon a one-device
    run of ``per_device`` worlds runs. Scaling efficiency is the n-device rate over n times
    the one-device rate."""

    def prepare(self, per_device: int, steps: int, env_steps_per_run: float | None, min_windows: int) -> None:
        setup = self.setup
        devs = jax.local_devices()
        nw = windows_for(per_device, steps, setup.timing.arm_every, env_steps_per_run, min_windows)
        for n in device_counts(len(devs)):
            b = per_device * n
            shared = sharding.replicate((setup.mx, setup.d0, setup.task), devs[:n])
            args = (*shared, sharding.shard_worlds(world_batch(setup, b, nw), devs[:n]))
            self.progs.append(self.add(f"scaling {n} device(s)", args, nw, batch=b, n_devices=n))

    def measure(self, repeats: int) -> dict[str, Any]:
        n_dev = {p.batch: p.n_devices for p in self.progs}
        rows = super().measure(repeats)
        for r in rows:
            r["n_devices"] = n_dev[r["batch"]]
        one = next((r["env_steps_per_s"] for r in rows if r["n_devices"] == 1), None)
        for r in rows:
            r["efficiency"] = r["env_steps_per_s"] / (r["n_devices"] * one) if one else None
        return {"per_device_batch": rows[0]["batch"] // rows[0]["n_devices"] if rows else None, "rows": rows}
