"""Batched evaluation of the tuning objective on MJX, and its forward-mode gradient.

:class:`Problem` holds what one tuning run fixes: the experiment's scene, task, timing and
horizon, the parameter :class:`~objimp_jax.tuning.space.Space`, the base gains (the untuned ones) and
the :class:`~objimp_jax.tuning.objective.ObjectiveSpec`. It compiles two programs, each once per
batch shape:

* ``evaluate``: a ``jax.vmap`` over (gains, world) pairs of one closed-loop rollout, returning
  the surrogate, the true metrics and pass flags (:func:`objimp_jax.metrics.rollout_metrics`)
  and two per-tick series for plots. Grid and random search, held-out evaluation and the
  paper's gains all go through it.
* ``gradient``: for one ``theta`` shared by a batch of worlds, the per-world surrogate, its
  components (:func:`objimp_jax.tuning.objective.world_components`) and their Jacobians
  ``∂c_wk/∂theta`` (W, K, P) and ``∂J_w/∂theta`` (W, P) in **forward mode** (``jax.jacfwd``:
  one ``jvp`` per parameter, batched; the primal rollout is computed once), vmapped over
  worlds. The components' Jacobian is what the least-squares tuner needs and costs nothing
  more: the tangents are the same.

Why forward mode. MJX's constraint solver is a ``lax.while_loop`` (more than one solver
iteration), which JAX cannot differentiate in reverse (``jax.grad`` raises at trace time);
forward mode passes it. With P = 2–8 gains and thousands of stiff physics steps, a
``jvp`` per gain also keeps memory flat in the horizon (reverse mode would store every
step's residuals), and its cost is a small multiple of the rollout. See ``tuning/README.md``
for the measured check.

Solver. The plant runs the experiment's solver setting (:mod:`objimp_jax.solvers`,
``solver`` in the config to override it). With ``newton1`` (one Newton iteration, one
line-search step, exact where only the grasps' equalities are active) the forward-mode
program has no ``while_loop`` and runs several times faster on the CPU than with MJX's
default (100 / 50, a ``while_loop`` until converged).

Both programs are built on the per-world rollout of :func:`objimp_jax.engine.world_rollout`.
A world is an :class:`objimp_jax.engine.World` as
:func:`objimp_jax.experiments.montecarlo.world_batch` draws it (controller with its
per-world nominal object model, the plant's perturbation — object, grasps, arm links,
joint friction —, sensor noise, its key and, in a problem built with ``latency``, its
actuation delay and per-window jitter): the worlds a Monte Carlo run of the same config draws.
"""

from __future__ import annotations

import hashlib
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import controller, engine, metrics, programs
from objimp_jax.experiments import batched, chunks, paper
from objimp_jax.params import Gains
from objimp_jax.tuning import objective
from objimp_jax.tuning.space import Space


class Problem:
    """A tuning problem on one experiment (see the module docstring)."""

    def __init__(
        self,
        exp: paper.Experiment,
        dtype: Any,
        space: Space,
        spec: objective.ObjectiveSpec,
        base_gains: Gains,
        compiler_options: dict[str, Any] | None = None,
        latency: bool = False,
        timing: controller.Timing | None = None,
    ):
        """The plant's solver setting is ``exp.solver`` (:mod:`objimp_jax.solvers`); with
        ``latency`` the worlds draw an actuation delay and jitter (zero without); ``timing``: the module
        periods and the object board's lag (:mod:`objimp_jax.mjx_loop`; default the paper's)."""
        self.exp, self.dtype, self.space, self.spec, self.base = exp, dtype, space, spec, base_gains
        self.latency = latency
        self.runner = batched.Runner(exp, dtype, timing, latency=latency)
        self.scene, self.task, self.timing = self.runner.scene, self.runner.task, self.runner.timing
        self.mx, self.d0 = self.runner.mx, self.runner.d0
        self.n_windows = self.runner.n_windows
        self.compiler_options = dict(compiler_options or {})
        self.compile_s = 0.0
        self.rollouts = 0  # world rollouts run (a gradient's P tangents ride on its rollout)
        self._exe: dict[Any, Any] = {}
        rollout, (mx_axis, d_axis, _, world_axis) = engine.world_rollout(self.scene, self.timing, self.n_windows)
        scene, task, kind = self.scene, self.task, exp.kind

        def world(gains, mx0, d0, w):  # the task is a constant of the programs, not an argument
            out = rollout(mx0, d0, task, w.replace(ctrl=w.ctrl.replace(gains=gains)))
            c, parts = objective.world_components(spec, out)
            return c, parts, out

        def evaluate_one(gains, mx0, d0, w):
            c, parts, out = world(gains, mx0, d0, w)
            J = objective.total(c)
            m = metrics.rollout_metrics(kind, out, scene.nominal.grasps, exp.bounds)
            rec = out.records
            series = {
                "pos_err_m": jnp.max(jnp.abs(rec.obj_pos - rec.obj_pos_cmd), axis=-1),
                "int_force_N": jnp.max(jnp.abs(metrics.internal_series(rec)[..., :3]), axis=(-2, -1)),
            }
            return {"J": J, **parts, "metrics": m, "series": series}

        def value_and_jac_one(theta, mx0, d0, w):
            def f(th):
                c, parts, out = world(space.gains(th, self.base), mx0, d0, w)
                m = metrics.rollout_metrics(kind, out, scene.nominal.grasps, exp.bounds)
                return c, {"J": objective.total(c), "components": c, **parts, "metrics": m}

            jac_c, aux = jax.jacfwd(f, has_aux=True)(theta)  # (K, P)
            jac_c = jnp.where(jnp.isfinite(jac_c) & (aux["J"] < objective.PENALTY), jac_c, 0.0)
            return {**aux, "jac": objective.total(jac_c), "components_jac": jac_c}

        self._evaluate = jax.jit(jax.vmap(evaluate_one, in_axes=(0, mx_axis, d_axis, world_axis)))
        self._gradient = jax.jit(jax.vmap(value_and_jac_one, in_axes=(None, mx_axis, d_axis, world_axis)))
        self.time_series_t = np.arange(self.n_windows) * self.timing.arm_every * self.scene.dt

    # ------------------------------------------------------------------ compiled calls

    def _call(self, name: str, fn: Any, args: tuple) -> Any:
        leaves, treedef = jax.tree_util.tree_flatten(args)
        key = name, treedef, tuple((np.shape(x), str(getattr(x, "dtype", type(x)))) for x in leaves)
        if key not in self._exe:
            t0 = time.perf_counter()
            exp, t = self.exp, self.timing
            parts = {
                "scene": exp.scene,
                "coulomb_scale": exp.coulomb_scale,
                "kind": exp.kind,
                "n_windows": self.n_windows,
                "timing": t.key(),
                "space": self.space.labels(),
                "objective": repr(self.spec),
                # The programs hold the task and the base gains as constants (they are not
                # arguments): their values key the program too, or another move or start
                # of the same experiment would get this one's program from the cache.
                "constants": _digest((self.task, self.base)),
            }
            self._exe[key] = programs.compile_program(f"tune-{name}", fn, args, parts, self.compiler_options or None)
            self.compile_s += time.perf_counter() - t0
        return jax.tree_util.tree_map(np.asarray, jax.block_until_ready(self._exe[key](*args)))

    def records(self) -> list[dict[str, Any]]:
        """Each compiled program's name, source (traced or cache) and seconds."""
        return [p.record() for p in self._exe.values()]

    def gains_of(self, theta: Any) -> Gains:
        """Concrete gains for ``theta`` (P,)."""
        return self.space.gains(jnp.asarray(theta, self.dtype), self.base)

    @staticmethod
    def n_worlds_of(worlds: engine.World) -> int:
        """The number of worlds in a batch."""
        return worlds.n

    def evaluate(self, gains: Gains, worlds: engine.World) -> dict[str, Any]:
        """One batch: ``gains`` and every leaf of ``worlds`` have the same leading axis B."""
        self.rollouts += worlds.n
        return self._call("evaluate", self._evaluate, (gains, self.mx, self.d0, worlds))

    def value_and_jacobian(self, theta: Any, worlds: engine.World) -> dict[str, Any]:
        """Per-world ``J`` (W,), ``jac`` (W, P), ``components`` (W, K), ``components_jac``
        (W, K, P), parts and metrics at ``theta`` (P,)."""
        self.rollouts += worlds.n
        return self._call("gradient", self._gradient, (jnp.asarray(theta, self.dtype), self.mx, self.d0, worlds))


def _digest(tree: Any) -> str:
    """A hash of a pytree's structure and of its leaves' dtypes, shapes and values."""
    h = hashlib.sha256(str(jax.tree_util.tree_structure(tree)).encode())
    for x in jax.tree_util.tree_leaves(tree):
        a = np.asarray(x)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def take(tree: Any, idx: np.ndarray) -> Any:
    """Rows ``idx`` of every leaf (leading axis)."""
    return jax.tree_util.tree_map(lambda x: x[np.asarray(idx)], tree)


def broadcast(tree: Any, n: int) -> Any:
    """Every leaf repeated ``n`` times along a new leading axis."""
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), tree)


def concat(trees: list[Any]) -> Any:
    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *trees)


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, np.ndarray]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = np.asarray(v)
    return out


def _unflat(flat: dict[str, np.ndarray]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in flat.items():
        *path, last = k.split("/")
        node = out
        for p in path:
            node = node.setdefault(p, {})
        node[last] = v
    return out


def evaluate_pairs(
    problem: Problem, gains: Gains, worlds: engine.World, chunk: int, progress: Any = None, store: Any = None,
    name: str = "evaluation",
) -> dict[str, np.ndarray]:  # fmt: skip
    """Evaluate N (gains, world) pairs (every leaf with leading axis N) in padded chunks of
    ``chunk`` (one compiled shape); returns the per-pair outputs, stacked (N, ...).
    ``progress`` (a :class:`objimp_jax.progress.Bar`) advances by each chunk's pairs. With
    ``store`` (a :class:`objimp_jax.tuning.search.Store`), each chunk's outputs are kept as
    ``<name>_<i>`` and a chunk kept by an earlier run of the same pairs is not run again."""
    n = worlds.n
    outs = []
    digest = None if store is None else _digest((gains, worlds))[:12]
    for i, idx in enumerate(chunks.padded_chunks(n, chunk)):
        n_real = len(np.unique(idx))
        kept = None if store is None else store.load(f"{name}_{digest}_{i}")
        if kept is not None:
            r = _unflat(kept)
        else:
            r = problem.evaluate(take(gains, idx), take(worlds, idx))
            problem.rollouts -= chunk - n_real  # padding is not counted
            r = jax.tree_util.tree_map(lambda x, m=n_real: np.asarray(x)[:m], r)
            if store is not None:
                store.save(f"{name}_{digest}_{i}", _flat(r))
        if progress is not None:
            progress.update(n_real)
        outs.append(r)
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x), *outs)
