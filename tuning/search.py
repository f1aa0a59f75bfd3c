"""Gradient descent, grid, random search and CMA-ES over the same robust objective.

All work in the log-space coordinates ``theta`` of a :class:`~objimp_jax.tuning.space.Space` on the
same training worlds (the same draws and noise keys at every evaluation: common random
numbers), so their objectives compare directly:

* :func:`gradient_descent`: Adam (or SGD) from :mod:`objimp_jax.tuning.optim` on the forward-mode
  gradient ``∂/∂theta robust_w J_w = Σ_w weight_w ∂J_w/∂theta`` (the CVaR weights are held at
  each step, a subgradient); one batched rollout of the W training worlds per iteration.
* :func:`grid_thetas` / :func:`random_thetas` and :func:`search`: every candidate on every
  training world, batched (``vmap`` over (candidate, world) pairs in chunks).
* :func:`cmaes_search`: CMA-ES (:mod:`objimp_jax.tuning.cmaes`) from the start, its
  candidates clipped into the search box, each generation one batched :func:`search`.

:func:`best_so_far` puts every method on one axis: the best objective found against the
world rollouts spent.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import json
import pathlib
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import outputs
from objimp_jax.engine import World
from objimp_jax.tuning import cmaes, evaluate, lstsq, objective, optim
from objimp_jax.tuning.evaluate import Problem


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """Where gradient descent keeps its state after every iteration: the next iterate, the
    optimiser's state and the history so far, in one ``.npz`` file stamped with ``key`` (the
    config's fingerprint); a file of another key, or unreadable, is not resumed from."""

    path: pathlib.Path
    key: str

    def save(self, next_iteration: int, theta: Any, state: Any, history: list[dict[str, Any]]) -> None:
        """Write the state atomically (a crash leaves the previous checkpoint whole)."""
        leaves = {f"state_{i}": np.asarray(x) for i, x in enumerate(jax.tree_util.tree_leaves(state))}
        buf = io.BytesIO()
        np.savez(buf, key=np.asarray(self.key), next_iteration=np.asarray(next_iteration),
                 theta=np.asarray(theta), history=np.asarray(json.dumps(history)), **leaves)  # fmt: skip
        outputs.write_bytes(self.path, buf.getvalue())

    def load(self, theta: Any, state: Any) -> tuple[int, Any, Any, list[dict[str, Any]]] | None:
        """``(next_iteration, theta, state, history)`` with the dtypes and structure of the
        given ``theta`` and ``state``; ``None`` where there is no checkpoint of this key."""
        try:
            with np.load(self.path) as z:
                if str(z["key"]) != self.key:
                    return None
                leaves, tree = jax.tree_util.tree_flatten(state)
                saved = [z[f"state_{i}"] for i in range(len(leaves))]
                out_state = jax.tree_util.tree_unflatten(
                    tree, [jnp.asarray(x, jnp.asarray(t).dtype) for x, t in zip(saved, leaves, strict=True)]
                )
                th = jnp.asarray(z["theta"], jnp.asarray(theta).dtype)
                return int(z["next_iteration"]), th, out_state, json.loads(str(z["history"]))
        except (OSError, KeyError, ValueError):
            return None


@dataclasses.dataclass(frozen=True)
class Store:
    """A tune's checkpoint folder: gradient descent's :class:`Checkpoint` (``gradient.npz``),
    each finished search method (``search_<name>.npz``) and each evaluated chunk of the final
    evaluation (``evaluation_<i>.npz``), every file stamped with ``key`` (the config's
    fingerprint; a file of another key is ignored) and written atomically."""

    folder: pathlib.Path
    key: str

    @property
    def gradient(self) -> Checkpoint:
        return Checkpoint(self.folder / "gradient.npz", self.key)

    def save(self, name: str, arrays: dict[str, Any]) -> None:
        """``arrays`` (a flat dict of arrays and numbers) as ``<name>.npz``."""
        buf = io.BytesIO()
        np.savez(buf, _key=np.asarray(self.key), **{k: np.asarray(v) for k, v in arrays.items()})
        outputs.write_bytes(self.folder / f"{name}.npz", buf.getvalue())

    def load(self, name: str) -> dict[str, np.ndarray] | None:
        """What :meth:`save` kept under ``name``; ``None`` if absent, unreadable or of another key."""
        try:
            with np.load(self.folder / f"{name}.npz") as z:
                if str(z["_key"]) != self.key:
                    return None
                return {k: z[k] for k in z.files if k != "_key"}
        except (OSError, KeyError, ValueError):
            return None


def robust_np(J: np.ndarray, spec: objective.ObjectiveSpec) -> float:
    return float(objective.robust(jnp.asarray(J), spec.robust, spec.cvar_alpha))


def summary_of(J: np.ndarray, spec: objective.ObjectiveSpec) -> dict[str, float]:
    """Robust objective (the one tuned) and both aggregates of per-world values ``J``."""
    return {
        "objective": robust_np(J, spec),
        "mean": float(np.mean(J)),
        "cvar": float(objective.robust(jnp.asarray(J), "cvar", spec.cvar_alpha)),
        "max": float(np.max(J)),
    }


def gradient_descent(
    problem: Problem,
    theta0: np.ndarray,
    worlds: World,
    optimizer: str,
    iterations: int,
    learning_rate: float,
    clip_norm: float | None = None,
    log: Any = None,
    schedule: str = "constant",
    progress: Any = None,
    on_iterate: Any = None,
    checkpoint: Checkpoint | None = None,
    deadline: float | None = None,
    trust_radius: float = 0.5,
) -> dict[str, Any]:
    """Run ``iterations`` gradient evaluations (``iterations − 1`` steps) from ``theta0``;
    ``log`` takes a line per iteration, ``progress`` (a :class:`objimp_jax.progress.Bar`
    counting world rollouts) advances by each iteration's worlds. ``worlds`` is the same
    object at every iteration (common random numbers). ``on_iterate(iteration, theta)``
    may return a dict merged into that iteration's entry (e.g. the held-out pass rate of
    the iterate); its rollouts and time are not the method's (not in ``rollouts``, ``wall_s``).

    With ``checkpoint``, the state is saved after every iteration and a run resumes from
    it; with ``deadline`` (a ``time.perf_counter()``), no iteration is started that the
    slowest so far (its compile left out) would end after it.

    ``optimizer``: ``"adam"`` or ``"sgd"`` (steps of ``learning_rate``, clipped to
    ``clip_norm``), or ``"lm"``: Levenberg–Marquardt on the objective's components
    (:mod:`objimp_jax.tuning.lstsq`), a trust region of ``trust_radius`` log units to start
    (at most four times that), a step kept only where the true objective falls; each
    iteration evaluates one trial point, the next step is computed from the best point so far.

    Returns ``history`` (one entry per evaluation: objective, its aggregates, the true peak
    over worlds, worlds passing, theta, gradient norm, rollouts and wall time so far, and for
    ``"lm"`` whether the point was accepted, ``ρ`` and the trust radius), the best ``theta``
    (lowest objective) and its iteration, and ``complete`` (every iteration done, not stopped
    at the deadline).
    """
    spec = problem.spec
    theta = jnp.asarray(theta0, problem.dtype)
    n_res = problem.n_worlds_of(worlds) * objective.n_components(spec) if optimizer == "lm" else 0
    init, advance = _stepper(optimizer, learning_rate, clip_norm, schedule, iterations, trust_radius, n_res)
    state = init(theta)
    history, start = [], 0
    if checkpoint is not None and (ck := checkpoint.load(theta, state)) is not None:
        start, theta, state, history = ck
    t0, aside, slowest = time.perf_counter(), 0.0, 0.0
    spent, wall0 = (history[-1]["rollouts"], history[-1]["wall_s"]) if history else (0, 0.0)
    complete = True
    for it in range(start, iterations):
        t_it, c_it = time.perf_counter(), getattr(problem, "compile_s", 0.0)
        if deadline is not None and t_it + slowest > deadline:
            complete = False
            break
        r = problem.value_and_jacobian(theta, worlds)
        spent += len(r["J"])
        w = np.asarray(objective.robust_weights(jnp.asarray(r["J"]), spec.robust, spec.cvar_alpha))
        grad = w @ r["jac"]
        nxt, new_state, info = advance(theta, r, w, state)
        entry = {
            "iteration": it,
            **summary_of(r["J"], spec),
            "peak_max": float(np.max(r["peak"])),
            "n_pass": int(np.sum(r["metrics"]["pass"])),
            "theta": np.asarray(theta, float).tolist(),
            "grad_norm": float(np.linalg.norm(grad)),
            "rollouts": spent,
            "wall_s": wall0 + time.perf_counter() - t0 - aside,
            **{k: np.asarray(v).item() for k, v in info.items()},
        }
        if on_iterate is not None:
            t1 = time.perf_counter()
            entry.update(on_iterate(it, np.asarray(theta, float)))
            aside += time.perf_counter() - t1
        history.append(entry)
        if progress is not None:
            progress.update(len(r["J"]), f"gradient {it}: objective {entry['objective']:.4g}")
        if log:
            log(f"gradient {it:3d}: objective {entry['objective']:.4f} (peak {entry['peak_max']:.3f}, "
                f"{entry['n_pass']}/{len(r['J'])} pass, |g| {entry['grad_norm']:.3g})")  # fmt: skip
        if it < iterations - 1:
            theta, state = nxt, new_state
        if checkpoint is not None:
            checkpoint.save(it + 1, theta, state, history)
        slowest = max(slowest, time.perf_counter() - t_it - (getattr(problem, "compile_s", 0.0) - c_it))
    if not history:
        return {"history": [], "best_iteration": None, "theta": np.asarray(theta, float), "complete": False}
    best = int(np.argmin([h["objective"] for h in history]))
    return {"history": history, "best_iteration": best, "theta": np.asarray(history[best]["theta"]),
            "complete": complete and len(history) == iterations}  # fmt: skip


def _stepper(optimizer: str, learning_rate: float, clip_norm: float | None, schedule: str, iterations: int,
             trust_radius: float, n_residuals: int) -> tuple[Any, Any]:  # fmt: skip
    """``(init(theta) -> state, advance(theta, result, weights, state) -> (next theta, state,
    info))`` for one optimiser: first-order on the weighted gradient, or Levenberg–Marquardt."""
    if optimizer == "lm":
        upd = jax.jit(lstsq.update)

        def advance_lm(theta, r, w, state):
            wj = jnp.asarray(w, theta.dtype)
            res, a = lstsq.residuals(jnp.asarray(r["components"], theta.dtype),
                                     jnp.asarray(r["components_jac"], theta.dtype), wj)  # fmt: skip
            value = wj @ jnp.asarray(r["J"], theta.dtype)
            nxt, state, info = upd(state, theta, value, res, a, jnp.asarray(4.0 * trust_radius, theta.dtype))
            return nxt, state, {**info, "accepted": bool(info["accepted"])}

        return (lambda theta: lstsq.init(theta, n_residuals, trust_radius)), advance_lm
    # "cosine": the step decays to a tenth over the run. Adam's steps do not shrink with the
    # gradient, so on a flat, noisy objective a constant rate keeps the gains wandering.
    lr = optim.cosine_decay(learning_rate, max(iterations - 1, 1), 0.1) if schedule == "cosine" else learning_rate
    base = optim.adam(lr) if optimizer == "adam" else optim.sgd(lr)
    opt = optim.chain(optim.clip_by_global_norm(clip_norm), base) if clip_norm else base
    update = jax.jit(opt.update)

    def advance(theta, r, w, state):
        upd, state = update(jnp.asarray(w @ r["jac"], theta.dtype), state, theta)
        return optim.apply_updates(theta, upd), state, {}

    return opt.init, advance


def grid_thetas(theta0: np.ndarray, lows: np.ndarray, highs: np.ndarray, points: int) -> np.ndarray:
    """(points^P, P) every combination of ``points`` log-spaced values per entry (a single
    point: the start)."""
    if points == 1:
        return np.asarray(theta0, float)[None]
    axes = [np.linspace(lo, hi, points) for lo, hi in zip(np.log(lows), np.log(highs), strict=True)]
    return np.asarray(list(itertools.product(*axes)), float)


def random_thetas(lows: np.ndarray, highs: np.ndarray, samples: int, seed: int) -> np.ndarray:
    """(samples, P) log-uniform samples in the box."""
    u = np.asarray(jax.random.uniform(jax.random.PRNGKey(seed), (samples, len(lows)), minval=0.0, maxval=1.0))
    return np.log(lows) + u * (np.log(highs) - np.log(lows))


def search(
    problem: Problem, thetas: np.ndarray, worlds: World, n_worlds: int, chunk: int, progress: Any = None
) -> dict[str, Any]:
    """Every candidate ``thetas`` (C, P) on every training world; returns each candidate's
    robust objective (C,), the best one, rollouts and wall time (``progress``: as
    :func:`objimp_jax.tuning.evaluate.evaluate_pairs`)."""
    t0, r0 = time.perf_counter(), problem.rollouts
    C = len(thetas)
    gains = jax.vmap(lambda th: problem.space.gains(th, problem.base))(jnp.asarray(thetas, problem.dtype))
    gains = jax.tree_util.tree_map(lambda x: jnp.repeat(x, n_worlds, axis=0), gains)
    ws = jax.tree_util.tree_map(lambda x: jnp.tile(x, (C,) + (1,) * (jnp.ndim(x) - 1)), worlds)
    r = evaluate.evaluate_pairs(problem, gains, ws, chunk, progress)
    J = r["J"].reshape(C, n_worlds)
    obj = np.array([robust_np(J[c], problem.spec) for c in range(C)])
    best = int(np.argmin(obj))
    return {
        "objectives": obj,
        "J": J,
        "n_pass": r["metrics"]["pass"].reshape(C, n_worlds).sum(axis=1),
        "best": best,
        "theta": np.asarray(thetas[best]),
        "rollouts": problem.rollouts - r0,
        "wall_s": time.perf_counter() - t0,
    }


def cmaes_search(
    problem: Problem,
    theta0: np.ndarray,
    lows: np.ndarray,
    highs: np.ndarray,
    worlds: World,
    n_worlds: int,
    chunk: int,
    generations: int,
    popsize: int | None = None,
    seed: int = 1,
    progress: Any = None,
) -> dict[str, Any]:
    """CMA-ES in log space from ``theta0`` (clipped into the box), step size a quarter of
    the box's mean log width; every candidate is clipped into the box ``[lows, highs]``
    (gains) before it is evaluated, and told as evaluated. Returns every candidate's
    objective in evaluation order, the best, rollouts and wall time, as :func:`search`."""
    t0 = time.perf_counter()
    lo, hi = np.log(lows), np.log(highs)
    es = cmaes.make(len(theta0), popsize)
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    state = cmaes.init(es, jnp.asarray(np.clip(theta0, lo, hi), dtype), float(0.25 * np.mean(hi - lo)))
    ask, tell = jax.jit(cmaes.ask, static_argnums=0), jax.jit(cmaes.tell, static_argnums=0)
    key = jax.random.PRNGKey(seed)
    objs, thetas, n_pass, rollouts, sigmas = [], [], [], 0, []
    for g in range(generations):
        x = np.clip(np.asarray(ask(es, state, jax.random.fold_in(key, g)), float), lo, hi)
        r = search(problem, x, worlds, n_worlds, chunk, progress)
        rollouts += r["rollouts"]
        objs.append(r["objectives"])
        thetas.append(x)
        n_pass.append(r["n_pass"])
        state = tell(es, state, jnp.asarray(x, dtype), jnp.asarray(r["objectives"], dtype))
        sigmas.append(float(state.sigma))
    obj, th = np.concatenate(objs), np.concatenate(thetas)
    best = int(np.argmin(obj))
    return {
        "objectives": obj,
        "n_pass": np.concatenate(n_pass),
        "best": best,
        "theta": th[best],
        "rollouts": rollouts,
        "wall_s": time.perf_counter() - t0,
        "popsize": es.popsize,
        "generations": generations,
        "sigma": sigmas,
        "mean": np.asarray(state.mean, float),
    }


def best_so_far(objectives: np.ndarray, rollouts_each: int) -> dict[str, list[float]]:
    """``rollouts`` and the lowest objective found once that many world rollouts were spent,
    for candidates evaluated in order, ``rollouts_each`` rollouts each."""
    obj = np.minimum.accumulate(np.asarray(objectives, float))
    return {"rollouts": (rollouts_each * np.arange(1, len(obj) + 1)).tolist(), "best_objective": obj.tolist()}
