"""``objimp montecarlo CONFIG --out DIR``: robustness of one experiment over sampled worlds.

Each world draws its uncertain quantities with ``jax.random`` from the config's seed and
the world's index (``fold_in(PRNGKey(seed), world)``), so a world's draw does not depend on
the chunk size or on how many worlds run, and the same config gives identical results.
What can be uncertain (see :data:`objimp_jax.experiments.config.UNCERTAIN_KEYS` and the
:mod:`objimp_jax.experiments.config` docstring): the true object's mass, inertia and centre of mass,
the grasps' positions and orientations on it, the arm links' masses and inertias and the
joints' friction (the plant then differs from the controller's nominal models, applied by
:func:`objimp_jax.perturb.apply`), the controller's nominal object mass and inertia (model
mismatch the other way), white noise and a constant bias on the wrist force/torque
readings, joint encoder noise, an actuation delay and a per-window jitter of the control
instant (:mod:`objimp_jax.mjx_loop`).

Outputs in DIR: ``summary.json`` (``n_worlds``, ``pass_rate`` and its Wilson 95 % interval,
overall and per bound; quantiles of each metric; counts of diverged worlds — a diverged
world counts as a failure of every bound, never dropped), ``results.csv`` and, where
pyarrow is installed, ``results.parquet`` (parameters and metrics per world),
``metrics.png`` (the empirical CDF of each metric; a panel with a bound marks it with the
fraction of worlds that pass it), ``worst_*.json`` (the worst worlds
with the seed and parameters that reproduce them) and ``chunks/``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import engine, outputs, perturb, progress, runtime
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import batched, chunks, feasibility, tables
from objimp_jax.experiments.config import (
    LATENCY_KEYS,
    UNCERTAIN_KEYS,
    UNCERTAIN_SHAPES,
    Dist,
    MonteCarloConfig,
    experiment_of,
    fingerprint,
    solver_caveat,
    timing_of,
)
from objimp_jax.experiments.sweep import headline

# Wrist torque noise and bias, per N of force noise and bias (N·m per N).
TORQUE_PER_FORCE = 0.1
NOISE_STREAM = 1000  # fold_in index of a world's sensor-noise stream
JITTER_STREAM = 1001  # fold_in index of a world's per-window jitter stream
# What a world is when the config leaves a quantity out.
NOMINAL = {
    "object_mass_scale": 1.0, "model_mass_scale": 1.0, "wrench_std": 0.0, "wrench_bias": 0.0, "q_std": 0.0,
    "object_com": 0.0, "grasp_pos": 0.0, "grasp_rot": 0.0, "link_mass_scale": 1.0, "damping_scale": 1.0,
    "frictionloss_scale": 1.0, "control_delay": 0.0, "period_jitter": 0.0,
}  # fmt: skip
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
N_WORST = 3


def world_key(seed: int, world: int) -> jax.Array:
    return jax.random.fold_in(jax.random.PRNGKey(seed), world)


# Draws are made in float32 whatever the run's precision (JAX's x64 mode changes the default
# dtype, and with it the bits a draw uses): world w is the same world in float32 and float64.
DRAW_DTYPE = jnp.float32


def _draw(d: Dist, key: jax.Array, shape: tuple[int, ...] = ()) -> np.ndarray:
    low, high = d.array("low"), d.array("high")
    if d.dist == "uniform":
        u = jax.random.uniform(key, shape, DRAW_DTYPE)
        return low + (high - low) * np.asarray(u, np.float64)
    z = np.asarray(jax.random.normal(key, shape, DRAW_DTYPE), np.float64)
    return np.clip(d.array("mean") + d.array("std") * z, low, high)


def _shape(name: str, k: int, n: int) -> tuple[int, ...]:
    return tuple({"k": k, "n": n}.get(a, a) for a in UNCERTAIN_SHAPES.get(name, ()))


def sample_world(cfg: MonteCarloConfig, k: int, world: int, n: int) -> dict[str, np.ndarray]:
    """The uncertain quantities of one world of ``k`` arms of ``n`` joints (nominal where
    the config leaves one out).

    Each quantity draws from its own stream ``fold_in(world_key, position in
    UNCERTAIN_KEYS)``; ``control_delay`` and ``period_jitter`` are whole physics steps.
    """
    kw = world_key(cfg.seed, world)
    out = {}
    for j, name in enumerate(UNCERTAIN_KEYS):
        shape = _shape(name, k, n)
        if name in cfg.uncertain:
            v = np.asarray(_draw(cfg.uncertain[name], jax.random.fold_in(kw, j), shape))
        else:
            v = np.full(shape, NOMINAL[name])
        out[name] = np.rint(v).astype(np.int32) if name in LATENCY_KEYS else v
    return out


def jitter_of(cfg: MonteCarloConfig, world: int, amplitude: int, n_windows: int) -> np.ndarray:
    """(n_windows,) the world's per-window jitter, integers uniform over -J..J (J = amplitude)."""
    u = jax.random.uniform(jax.random.fold_in(world_key(cfg.seed, world), JITTER_STREAM), (n_windows,), DRAW_DTYPE)
    return (np.floor(np.asarray(u) * (2 * amplitude + 1)) - amplitude).astype(np.int32)


def has_latency(cfg: MonteCarloConfig) -> bool:
    return any(k in cfg.uncertain for k in LATENCY_KEYS)


def make_runner(cfg: MonteCarloConfig, dtype: Any) -> batched.Runner:
    """The batched runner of ``cfg``: its experiment, periods and (if drawn) latency."""
    exp = experiment_of(cfg.common)
    return batched.Runner(exp, dtype, timing_of(cfg.common, {}), latency=has_latency(cfg))


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo, hi = max(0.0, mid - half), min(1.0, mid + half)
    return (0.0 if k == 0 else lo, 1.0 if k == n else hi)  # exact at the ends (no rounding residue)


def run_montecarlo(cfg: MonteCarloConfig, out: str | pathlib.Path, force: bool = False) -> dict[str, Any]:
    """Run the Monte Carlo ``cfg`` into ``out`` (resuming from its chunks); the
    ``summary.json`` document. ``out`` is checked first (:func:`objimp_jax.outputs.check_output_dir`)."""
    out = outputs.check_output_dir(out, "montecarlo")
    with runtime.precision(cfg.common.precision) as dtype:
        return _run(cfg, out, force, dtype)


def _run(cfg: MonteCarloConfig, out: pathlib.Path, force: bool, dtype: Any) -> dict[str, Any]:
    """Run all worlds of ``cfg`` (resuming from ``out``); returns the ``summary.json`` document."""
    t_start = time.perf_counter()
    out = pathlib.Path(out)
    exp = experiment_of(cfg.common)
    fp = fingerprint(cfg.raw)
    runner = make_runner(cfg, dtype)
    k, n_joints = runner.scene.k, runner.scene.n_joints
    ctrl0 = runner.controller()
    draws = [sample_world(cfg, k, w, n_joints) for w in range(cfg.n_worlds)]

    def run_chunk(idx: np.ndarray) -> dict[str, np.ndarray]:
        return runner(world_batch(cfg, runner, ctrl0, draws, idx))

    chunk = batched.chunk_size(cfg.common.chunk, cfg.n_worlds, runner.world_bytes)
    # after every refusal: a refused run leaves DIR as it was
    chunks.prepare_dir(out, cfg.raw, fp, force, job="montecarlo")
    if note := solver_caveat(cfg.common):
        progress.write(f"montecarlo: {note}")
    res, timing = chunks.run_chunks(out, cfg.n_worlds, chunk, run_chunk, "montecarlo")
    cols = tables.flat_columns(res)
    feas = feasibility.infeasible_worlds(exp.kind, runner.scene, draws, exp.bounds)
    params = [_world_params(cfg, w, d, feas) for w, d in enumerate(draws)]
    tables.write_results(out, params, cols)
    summary = summarize(cols, feas["infeasible"])
    summary["feasibility"] = {
        "rule": feas["rule"],
        "infeasible_worlds": np.flatnonzero(feas["infeasible"]).tolist(),
        "oracle": oracle_run(cfg, runner, ctrl0, draws, np.flatnonzero(feas["infeasible"]), chunk),
    }
    doc = {
        "experiment": exp.name,
        "scene": exp.scene,
        "duration_s": exp.duration,
        "move": exp.move,
        "seed": cfg.seed,
        **summary,
        "uncertain": {k: vars(v) for k, v in cfg.uncertain.items()},
        "timing_steps": {
            "object_every": runner.timing.object_every,
            "arm_every": runner.timing.arm_every,
            "object_lag_windows": runner.timing.object_lag,
        },
        "fingerprint": fp,
        "config": cfg.raw,
        "versions": tables.versions(),
        "timings": {**timing, "compile_s": runner.compile_s, "total_s": time.perf_counter() - t_start},
        "physics_steps": runner.n_windows * runner.timing.arm_every,
        "programs": runner.records,
    }
    outputs.write_text(out / "summary.json", json.dumps(tables.jsonable(doc), indent=2) + "\n")
    _write_worst(cfg, exp.kind, cols, params, draws, out)
    plot_cdfs(exp.kind, cols, out / "metrics.png", exp.bounds)
    return doc


# Uncertain quantities that need world_batch (a perturbed plant or latency), not world_inputs.
PLANT_ONLY_IN_BATCH = (
    "object_com", "grasp_pos", "grasp_rot", "link_mass_scale", "damping_scale", "frictionloss_scale", *LATENCY_KEYS,
)  # fmt: skip


def world_batch(cfg: MonteCarloConfig, runner: batched.Runner, ctrl0: Any, draws: Any, idx) -> engine.World:
    """The worlds ``idx`` for :class:`objimp_jax.experiments.batched.Runner`: controllers,
    plant perturbations, sensor noise, noise keys, and — for a runner with latency — delays
    (B,) and per-window jitters (B, n_windows) (zero without)."""
    dtype, b = runner.dtype, len(idx)
    col = lambda name: jnp.asarray(np.stack([np.asarray(draws[i][name]) for i in idx]), dtype)  # noqa: E731
    ctrls = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b, *x.shape)), ctrl0)
    ms = col("model_mass_scale")
    ctrls = ctrls.replace(
        obj=ctrls.obj.replace(mass=ctrls.obj.mass * ms, inertia=ctrls.obj.inertia * ms.reshape(b, 1, 1))
    )
    f_std = col("wrench_std")[:, None]
    bias = col("wrench_bias")
    noise = runner.zero_noise().replace(
        wrench_std=f_std * jnp.asarray([1, 1, 1, TORQUE_PER_FORCE, TORQUE_PER_FORCE, TORQUE_PER_FORCE], dtype),
        wrench_bias=jnp.concatenate([bias, TORQUE_PER_FORCE * bias], axis=-1),
        q_std=col("q_std"),
    )
    keys = jnp.stack([jax.random.fold_in(world_key(cfg.seed, int(i)), NOISE_STREAM) for i in idx])
    plants = perturb.PlantPerturbation(
        object_mass_scale=col("object_mass_scale"), object_com=col("object_com"), grasp_pos=col("grasp_pos"),
        grasp_rot=col("grasp_rot"), link_mass_scale=col("link_mass_scale"), damping_scale=col("damping_scale"),
        frictionloss_scale=col("frictionloss_scale"),
    )  # fmt: skip
    if not runner.latency:
        return runner.worlds(ctrls, plants, noise, keys)
    delay = np.array([int(draws[i]["control_delay"]) for i in idx], np.int32)
    jitter = np.stack([jitter_of(cfg, int(i), int(draws[i]["period_jitter"]), runner.n_windows) for i in idx])
    return runner.worlds(ctrls, plants, noise, keys, delay, jitter)


def world_inputs(cfg: MonteCarloConfig, runner: batched.Runner, ctrl0: Any, draws: Any, idx):
    """Batched inputs of the worlds ``idx`` as (controllers, object mass factors, noise,
    keys): the part of :func:`world_batch` whose plants differ only by the object's mass.
    A config with other plant uncertainties or latency is refused (they would be dropped)."""
    dropped = [k for k in cfg.uncertain if k in PLANT_ONLY_IN_BATCH]
    if dropped:
        raise ObjimpError(f"uncertain {', '.join(dropped)}: not supported here (only with the batched Monte Carlo)")
    w = world_batch(cfg, runner, ctrl0, draws, idx)
    return w.ctrl, np.asarray(w.plants.object_mass_scale), w.noise, w.key


def oracle_run(
    cfg: MonteCarloConfig, runner: batched.Runner, ctrl0: Any, draws: Any, worlds: np.ndarray, chunk: int
) -> dict[str, Any] | None:
    """The worlds ``worlds`` run again with their wrist-sensor biases and object-mass error
    removed (:func:`objimp_jax.experiments.feasibility.oracle_draws`), in chunks of the
    run's size (its compiled rollout); their pass flags, count and Wilson interval, or
    ``None`` where there is no such world."""
    if len(worlds) == 0:
        return None
    fixed = {int(w): feasibility.oracle_draws(draws[int(w)]) for w in worlds}
    flags: dict[str, list[np.ndarray]] = {}
    for idx in chunks.padded_chunks(len(worlds), chunk):
        ids = np.asarray(worlds)[idx]
        r = runner(world_batch(cfg, runner, ctrl0, fixed, ids))
        for k, v in r.items():
            if k == "pass" or k.startswith("pass_"):
                flags.setdefault(k, []).append(np.asarray(v, bool)[: len(np.unique(idx))])
    passed = {k: np.concatenate(v) for k, v in flags.items()}
    return feasibility.oracle_summary(worlds, passed, wilson)


def _world_params(
    cfg: MonteCarloConfig, w: int, d: dict[str, Any], feas: dict[str, Any] | None = None
) -> dict[str, Any]:
    """One row of ``results.csv``: the world's draws (a multi-component draw by its extreme
    components; ``worst_*.json`` keeps every component) and, given ``feas``
    (:func:`objimp_jax.experiments.feasibility.infeasible_worlds`), its predicted
    contact-force offset and whether it is infeasible."""
    out: dict[str, Any] = {"world": w, "seed": cfg.seed}
    out["object_mass_scale"] = float(d["object_mass_scale"])
    out["model_mass_scale"] = float(d["model_mass_scale"])
    out["wrench_std_N"] = float(d["wrench_std"])
    out["wrench_bias_max_N"] = float(np.max(np.abs(d["wrench_bias"])))
    out["q_std_rad"] = float(d["q_std"])
    for a, v in zip("xyz", np.asarray(d["object_com"]), strict=True):
        out[f"object_com_{a}_m"] = float(v)
    out["grasp_pos_max_m"] = float(np.max(np.abs(d["grasp_pos"])))
    out["grasp_rot_max_rad"] = float(np.max(np.abs(d["grasp_rot"])))
    for name in ("link_mass_scale", "damping_scale", "frictionloss_scale"):
        out[f"{name}_min"], out[f"{name}_max"] = float(np.min(d[name])), float(np.max(d[name]))
    out["control_delay_steps"] = int(d["control_delay"])
    out["period_jitter_steps"] = int(d["period_jitter"])
    if feas is not None:
        out["contact_force_offset_N"] = float(feas["offset_N"][w])
        out["infeasible"] = bool(feas["infeasible"][w])
    return out


def summarize(cols: dict[str, np.ndarray], infeasible: np.ndarray | None = None) -> dict[str, Any]:
    """Pass rates with Wilson intervals (a diverged world fails every bound) and quantiles.

    With ``infeasible`` (W,) (:func:`objimp_jax.experiments.feasibility.infeasible_worlds`),
    also the feasible and the infeasible worlds apart (``feasible``, ``infeasible``: counts,
    pass rates, intervals; ``feasible.per_bound``); the overall figures count every world."""
    n = len(cols["pass"])
    div = cols["diverged"].astype(bool)
    ok = cols["pass"].astype(bool) & ~div
    per_bound = {}
    for k in cols:
        if k.startswith("pass_"):
            kk = int(np.sum(cols[k].astype(bool) & ~div))
            per_bound[k[5:]] = {"n_pass": kk, "pass_rate": kk / n, "pass_rate_ci": list(wilson(kk, n))}
    split = {}
    if infeasible is not None:
        split = feasibility.split_summary(ok, infeasible, wilson)
        feas = ~np.asarray(infeasible, bool)
        nf = int(feas.sum())
        per_feasible = {}
        for k in cols:
            if k.startswith("pass_"):
                kk = int(np.sum(cols[k].astype(bool) & ~div & feas))
                per_feasible[k[5:]] = {"n_pass": kk, "pass_rate": kk / nf if nf else None,
                                       "pass_rate_ci": list(wilson(kk, nf))}  # fmt: skip
        split["feasible"]["per_bound"] = per_feasible
    flags = {"pass", "diverged", "near_singular", "torque_saturated"}
    quant = {}
    for k, v in cols.items():
        if k in flags or k.startswith("pass_") or v.dtype == bool:
            continue
        v = np.asarray(v, float)
        fin = np.isfinite(v)
        quant[k] = {
            "quantiles": dict(zip([str(q) for q in QUANTILES], np.quantile(v[fin], QUANTILES).tolist(), strict=True))
            if fin.any()
            else None,
            "mean": float(np.mean(v[fin])) if fin.any() else None,
            "n_not_finite": int(np.sum(~fin)),
        }
    return {
        "n_worlds": n,
        "n_pass": int(ok.sum()),
        "pass_rate": float(ok.sum()) / n,
        "pass_rate_ci": list(wilson(int(ok.sum()), n)),
        "ci_method": "Wilson score, 95 %",
        "per_bound": per_bound,
        "n_diverged": int(div.sum()),
        "n_near_singular": int(np.sum(cols["near_singular"])),
        "n_torque_saturated": int(np.sum(cols["torque_saturated"])),
        **split,
        "metrics": quant,
    }


def _write_worst(cfg, kind, cols, params, draws, out: pathlib.Path) -> None:
    """``worst_1.json`` ...: the worlds with the largest headline error (diverged first)."""
    name, v, _ = headline(kind, cols)[0]
    score = np.where(cols["diverged"].astype(bool) | ~np.isfinite(v), np.inf, v)
    order = np.argsort(-score, kind="stable")[: min(N_WORST, len(v))]
    for r, w in enumerate(order, start=1):
        doc = {
            "rank": r,
            "ranked_by": name,
            "world": int(w),
            "seed": cfg.seed,
            "replay": "world w of this config: keys fold_in(PRNGKey(seed), w); draws in 'parameters'",
            "parameters": params[w],
            "wrench_bias_N": draws[w]["wrench_bias"],
            "draws": draws[w],
            "metrics": {k: cols[k][w] for k in tables.ordered(cols)},
            "config": cfg.raw,
        }
        outputs.write_text(out / f"worst_{r}.json", json.dumps(tables.jsonable(doc), indent=2) + "\n")


def plot_cdfs(kind: str, cols: dict[str, np.ndarray], path: pathlib.Path, bounds: Any = None) -> None:
    """``metrics.png``: :func:`cdf_figure`, written atomically."""
    from objimp_jax.experiments.plots import figure_png

    outputs.write_bytes(path, figure_png(cdf_figure(kind, cols, bounds), dpi=100))


def cdf_figure(kind: str, cols: dict[str, np.ndarray], bounds: Any = None) -> Any:
    """The empirical CDF of every metric over the worlds, a panel each; a panel whose
    metric has a bound (``bounds``, a :class:`objimp_jax.metrics.Bounds`: the experiment's;
    the paper's by default) marks it (a vertical line) with the fraction of worlds that
    meet it there (a diverged world does not); a metric spread over decades is drawn on a
    log axis."""
    import matplotlib.pyplot as plt

    from objimp_jax import metrics
    from objimp_jax.experiments.plots import bound_of, mark_bound, passes

    names = [k for k, v in cols.items() if v.dtype != bool and not k.startswith("pass")]
    n = len(names)
    ncol = min(4, n)
    nrow = math.ceil(n / ncol)
    n_worlds = len(cols["pass"])
    fig, axs = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.8 * nrow), squeeze=False)
    for ax, k in zip(axs.ravel(), names, strict=False):
        v = np.sort(np.asarray(cols[k], float))
        v = v[np.isfinite(v)]
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / n_worlds, where="post")
        b = bound_of(k, metrics.PAPER_BOUNDS if bounds is None else bounds)
        if b is not None:
            mark_bound(ax, *b, fraction=float(np.mean(passes(cols[k], *b, cols["diverged"]))))
        shown = np.concatenate([v, [b[0]] if b is not None else []])
        if len(shown) and np.all(shown > 0) and shown.max() > 20 * shown.min():
            ax.set_xscale("log")
        ax.set_title(k, fontsize=8)
        ax.set_ylim(0, 1.02)
        ax.tick_params(labelsize=7)
    for ax in axs.ravel()[n:]:
        ax.axis("off")
    fig.suptitle(f"empirical CDF over {n_worlds} worlds ({kind} task); red: the bound, pass fraction", fontsize=8)
    fig.tight_layout()
    return fig


def replay(path: str | pathlib.Path, out: str | pathlib.Path, solver: str | None = None) -> dict[str, Any]:
    """Re-run one world of a ``worst_*.json`` (its config, seed and index) as a single MJX
    rollout (``objimp reproduce``'s program, with the world's plant, noise and key) and write
    what ``objimp reproduce`` writes (trajectory, metrics, figure), plus
    ``replay.json`` with the world's parameters. Returns the reproduce-style result.
    ``solver`` replaces the config's solver setting (:mod:`objimp_jax.solvers`)."""
    from objimp_jax.experiments import config, reproduce

    out = outputs.check_output_dir(out, "replay")
    p = pathlib.Path(path)
    try:
        doc = json.loads(p.read_text())
        raw, w = doc["config"], int(doc["world"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ObjimpError(f"{p}: not a worst-world file of objimp montecarlo ({e})") from None
    cfg = config.parse_montecarlo(raw, where=str(p))
    if not 0 <= w < cfg.n_worlds:
        raise ObjimpError(f"{p}: world {w} is not one of the config's {cfg.n_worlds} worlds")
    if solver is not None:
        cfg = dataclasses.replace(cfg, common=dataclasses.replace(cfg.common, solver=solver))
    with runtime.precision(cfg.common.precision) as dtype:
        exp = experiment_of(cfg.common)
        runner = make_runner(cfg, dtype)
        draw = sample_world(cfg, runner.scene.k, w, runner.scene.n_joints)
        one = jax.tree_util.tree_map(lambda x: x[0], world_batch(cfg, runner, runner.controller(), {w: draw}, [w]))
        lat = (one.delay, one.jitter) if runner.latency else ()
        t0 = time.perf_counter()
        mx, d0 = engine.perturbed(runner.scene, runner.mx, runner.d0, one.plants)
        args = (mx, d0, one.ctrl, runner.task, one.noise, one.key, *lat)
        exe = reproduce.world_program(exp, runner.timing, args, dtype)  # objimp reproduce's program
        t1 = time.perf_counter()
        res = jax.block_until_ready(exe(*args))
        t2 = time.perf_counter()
        result = {
            "experiment": exp,
            "scene": runner.scene,
            "rollout": res,
            "metrics": reproduce.experiment_metrics(exp, res, runner.scene.nominal.grasps),
            "engine": "mjx",
            "solver": exp.solver,
            "compile_s": t1 - t0,
            "run_s": t2 - t1,
            "program": exe.record(),
        }
        reproduce.write_outputs(result, out)
        one = feasibility.infeasible_worlds(exp.kind, runner.scene, [draw], exp.bounds)
        feas = {k: np.full(w + 1, v[0]) for k, v in one.items() if k != "rule"}  # indexed by world
        info = {"world": w, "seed": cfg.seed, "parameters": _world_params(cfg, w, draw, feas), "source": p.name}
        info["wrench_bias_N"] = draw["wrench_bias"]
        outputs.write_text(out / "replay.json", json.dumps(tables.jsonable(info), indent=2) + "\n")
    return result
