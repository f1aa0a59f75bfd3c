"""``objimp tune --compare CONFIG [CONFIG ...] --out DIR``: the tuner's gradient methods
against the search methods a user would pick instead, on the same objective, worlds and
compute.

Per config (a problem) and per seed ``s`` (``--seeds``): the training worlds are the
config's with ``seed + s`` (a fresh set per seed; every method of a seed sees the same
ones), and every method starts from the config's start gains and searches its box
(``[search.ranges]``, else the start × :data:`~objimp_jax.tuning.config.DEFAULT_SPAN`):

* ``adam``, ``lm``: the config's iterations of Adam (its learning rate) and of
  Levenberg–Marquardt (its trust radius) on the forward-mode gradient;
* ``random``, ``grid``, ``cmaes``: the project's searches (:mod:`objimp_jax.tuning.search`),
  ``--trials`` candidates (the grid: ``⌊trials^(1/P)⌋`` points per entry, at least 2; where
  those 2^P points exceed the trials, ``trials`` of them drawn without replacement);
* ``tpe``, ``optuna-cmaes``: Optuna's ``TPESampler`` and ``CmaEsSampler`` (seed ``s``),
  ``--trials`` trials asked ``--batch`` at a time (TPE with its constant liar) and run as
  one batched evaluation, each trial log-uniform over the box, the first one the start.

Compute is counted in world-rollout equivalents: one world's evaluation costs 1, one
world's gradient evaluation (the rollout with its P tangents) costs ``tangent_cost``, the
wall time of the gradient program per world over the evaluation program's, both compiled,
measured on the same worlds and machine at the start of each problem.

For each method and seed the trace is the best objective found against compute; the table
(``compare.md``) gives per problem and method the best objective at the method's full
budget (median, min and max over seeds) and the compute at which the method first came
within :data:`~objimp_jax.tuning.tune.WITHIN` of what TPE reached with its whole budget on
the same seed, as a fraction of TPE's compute (median over seeds; ∞ where not reached).
``compare.png`` plots the traces (median over seeds, the band their range). Every finished
(problem, seed, method) is kept in ``DIR.parts.jsonl`` beside ``DIR`` and reused by a
rerun of the same configs (a run cut short resumes); it is removed once ``DIR`` is written.

Optuna is an optional dependency (``pip install 'objimp-jax[compare]'``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import time
from typing import Any

import numpy as np

from objimp_jax import outputs, progress, runtime
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import config as exp_config
from objimp_jax.experiments import tables
from objimp_jax.tuning import search
from objimp_jax.tuning.config import TuneConfig, load_tune

METHODS = ("adam", "lm", "random", "grid", "cmaes", "tpe", "optuna-cmaes")
GRADIENT = ("adam", "lm")
OPTUNA = ("tpe", "optuna-cmaes")
WITHIN = 0.01


def _log(msg: str) -> None:
    progress.write(f"compare: {msg}")


def _need_optuna() -> Any:
    try:
        import optuna
    except ImportError:
        raise ObjimpError(
            "tune --compare runs Optuna's samplers: install them with pip install 'objimp-jax[compare]'"
        ) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def check_args(configs: list[str], seeds: int, trials: int, batch: int) -> list[TuneConfig]:
    """Every config parsed and the counts checked before anything runs (one-line errors)."""
    for name, v, lo in (("--seeds", seeds, 1), ("--trials", trials, 2), ("--batch", batch, 1)):
        if v < lo:
            raise ObjimpError(f"tune --compare: {name} must be at least {lo}, got {v}")
    _need_optuna()
    return [load_tune(c) for c in configs]


def _tangent_cost(problem: Any, theta0: np.ndarray, train: tuple, n: int, chunk: int) -> dict[str, float]:
    """The wall time of one world's gradient evaluation over one world's evaluation, both
    programs compiled first (each timed on its second call)."""
    thetas = np.asarray(theta0, float)[None]
    times = {}
    for name, fn in (("gradient", lambda: problem.value_and_jacobian(theta0, train)),
                     ("evaluate", lambda: search.search(problem, thetas, train, n, chunk))):  # fmt: skip
        fn()
        runs = []
        for _ in range(3):  # the fastest of three: another process's load only slows a run
            t0 = time.perf_counter()
            fn()
            runs.append(time.perf_counter() - t0)
        times[name] = min(runs)
    per_eval = times["evaluate"] / max(chunk, n)  # the evaluation runs padded chunks of `chunk` pairs
    per_grad = times["gradient"] / n
    return {"gradient_s_per_world": per_grad, "evaluate_s_per_world": per_eval, "tangent_cost": per_grad / per_eval}


def _optuna_thetas(trials: list[Any], labels: list[str], lows: np.ndarray, highs: np.ndarray) -> np.ndarray:
    return np.log([[t.suggest_float(lab, float(lo), float(hi), log=True)
                    for lab, lo, hi in zip(labels, lows, highs, strict=True)] for t in trials])  # fmt: skip


def _run_optuna(name: str, problem: Any, theta0: np.ndarray, lows: np.ndarray, highs: np.ndarray, train: tuple,
                n: int, chunk: int, trials: int, batch: int, seed: int, labels: list[str]) -> np.ndarray:  # fmt: skip
    """Every trial's objective, in the order asked."""
    optuna = _need_optuna()
    if name == "tpe":
        sampler = optuna.samplers.TPESampler(seed=seed, constant_liar=True)
    else:
        sampler = optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    study = optuna.create_study(sampler=sampler, direction="minimize")
    # The first trial is the start, as for every other method (CMA-ES's own mean starts at the
    # box's centre: Optuna deprecated its x0 in 4.9).
    study.enqueue_trial({lab: float(np.clip(np.exp(t), lo, hi))
                         for lab, t, lo, hi in zip(labels, theta0, lows, highs, strict=True)})  # fmt: skip
    objs: list[float] = []
    while len(objs) < trials:
        ask = [study.ask() for _ in range(min(batch, trials - len(objs)))]
        r = search.search(problem, _optuna_thetas(ask, labels, lows, highs), train, n, chunk)
        for t, v in zip(ask, r["objectives"], strict=True):
            study.tell(t, float(v))
        objs.extend(float(v) for v in r["objectives"])
    return np.asarray(objs)


def _method(name: str, cfg: TuneConfig, su: Any, train: tuple, chunk: int, trials: int, batch: int,
            seed: int, cost: float) -> dict[str, Any]:  # fmt: skip
    """One method on one seed's worlds: its trace (compute, best objective) and best point."""
    p, n = su.problem, cfg.n_train
    t0, r0 = time.perf_counter(), p.rollouts
    if name in GRADIENT:
        g = search.gradient_descent(p, su.theta0, train, name, cfg.iterations, cfg.learning_rate, cfg.clip_norm,
                                    None, cfg.schedule, trust_radius=cfg.trust_radius)  # fmt: skip
        obj = np.asarray([h["objective"] for h in g["history"]])
        compute = _gradient_compute(len(obj), n, cost)
        theta = g["theta"]
    else:
        if name in OPTUNA:
            obj = _run_optuna(name, p, su.theta0, su.lows, su.highs, train, n, chunk, trials, batch, seed,
                              su.space.labels())  # fmt: skip
            theta = None
        elif name == "cmaes":
            pop = cfg.popsize
            s = search.cmaes_search(p, su.theta0, su.lows, su.highs, train, n, chunk, max(1, trials // pop), pop, seed)
            obj, theta = s["objectives"], s["theta"]
        else:
            if name == "grid":
                pts = max(2, math.floor(trials ** (1.0 / su.space.size) + 1e-9))
                thetas = search.grid_thetas(su.theta0, su.lows, su.highs, pts)
                if len(thetas) > trials:  # 2^P points beyond the budget: the same compute as the others
                    keep = np.random.default_rng(seed).choice(len(thetas), trials, replace=False)
                    thetas = thetas[np.sort(keep)]
            else:
                thetas = search.random_thetas(su.lows, su.highs, trials, seed)
            s = search.search(p, thetas, train, n, chunk)
            obj, theta = s["objectives"], s["theta"]
        compute = n * np.arange(1, len(obj) + 1, dtype=float)
    best = np.minimum.accumulate(obj)
    out = {"compute": compute.tolist(), "best": best.tolist(), "final_best": float(best[-1]),
           "evaluations": len(obj), "world_rollouts": p.rollouts - r0, "wall_s": time.perf_counter() - t0}  # fmt: skip
    if theta is not None:
        out["theta"] = np.asarray(theta, float).tolist()
    return out


def _gradient_compute(evaluations: int, n: int, cost: float) -> np.ndarray:
    """Compute after each of ``evaluations`` gradient evaluations of ``n`` worlds."""
    return cost * n * np.arange(1, evaluations + 1, dtype=float)


def _reach(trace: dict[str, Any], target: float) -> float:
    """The compute at which ``trace`` first came within WITHIN of ``target`` (inf if never)."""
    best, compute = np.asarray(trace["best"]), np.asarray(trace["compute"])
    hit = np.flatnonzero(best <= target + WITHIN * abs(target))
    return float(compute[hit[0]]) if len(hit) else math.inf


def summarise(problem: dict[str, Any]) -> dict[str, Any]:
    """Per method, over seeds: final best (median, min, max), compute, and the compute to
    reach TPE's final best as a fraction of TPE's (median; per seed too)."""
    seeds = problem["seeds"]
    out = {}
    for m in problem["methods"]:
        finals = [seeds[s][m]["final_best"] for s in seeds]
        fracs = []
        for s in seeds:
            tpe = seeds[s]["tpe"]
            fracs.append(_reach(seeds[s][m], tpe["final_best"]) / tpe["compute"][-1])
        out[m] = {
            "final_best_median": float(np.median(finals)),
            "final_best_min": float(np.min(finals)),
            "final_best_max": float(np.max(finals)),
            "compute": float(np.median([seeds[s][m]["compute"][-1] for s in seeds])),
            "fraction_of_tpe_compute_to_reach_tpe": fracs,
            "fraction_median": float(np.median(fracs)),  # inf (JSON: null) when not reached in most seeds
        }
    return out


def run_compare(cfgs: list[TuneConfig], names: list[str], out: str | pathlib.Path, seeds: int, trials: int,
                batch: int, log: Any = _log) -> dict[str, Any]:  # fmt: skip
    """Run every method on every config and seed; write compare.json, compare.md, compare.png."""
    from objimp_jax.tuning import report, tune

    out = outputs.check_output_dir(out, "compare")
    parts_path = out.parent / f"{out.name}.parts.jsonl"
    done = {}
    if parts_path.exists():
        for line in parts_path.read_text().splitlines():
            try:
                e = json.loads(line)
                done[e["key"]] = e["result"]
            except (ValueError, KeyError):
                continue
    problems = {}
    t_all = time.perf_counter()
    for cfg, name in zip(cfgs, names, strict=True):
        fp = exp_config.fingerprint(cfg.raw)
        prob: dict[str, Any] = {"config": name, "methods": list(METHODS), "seeds": {}, "trials": trials,
                                "batch": batch, "n_train": cfg.n_train, "iterations": cfg.iterations}  # fmt: skip
        with runtime.precision(cfg.mc.common.precision) as dtype:
            su = None  # built once a seed needs running: every seed shares its compiled programs
            for s in range(seeds):
                mc_s = dataclasses.replace(cfg.mc, seed=cfg.mc.seed + s)
                keys = {m: f"{fp}:{s}:{m}:{trials}:{batch}" for m in METHODS}
                if f"{fp}:cost" in done and all(k in done for k in keys.values()):
                    prob["seeds"][str(s)] = {m: dict(done[k]) for m, k in keys.items()}
                    continue
                su = tune.setup(cfg, dtype) if su is None else su
                train = su.batch(range(cfg.n_train), mc_s, tune.draw_worlds(mc_s, su.scene, cfg.n_train))
                chunk = tune.chunk_of(cfg, su)  # the tune's evaluation shape: its compiled program
                if f"{fp}:cost" not in done:
                    c = _tangent_cost(su.problem, su.theta0, train, cfg.n_train, chunk)
                    done[f"{fp}:cost"] = {"cost": c}
                    _append(parts_path, f"{fp}:cost", {"cost": c})
                    log(f"{name}: a gradient evaluation costs {c['tangent_cost']:.2f} world rollouts "
                        f"({su.space.size} tangents)")  # fmt: skip
                cost = done[f"{fp}:cost"]["cost"]["tangent_cost"]
                res = {}
                for m in METHODS:
                    if keys[m] not in done:
                        r = _method(m, cfg, su, train, chunk, trials, batch, s, cost)
                        done[keys[m]] = r
                        _append(parts_path, keys[m], r)
                        log(f"{name} seed {s} {m}: best {r['final_best']:.4g} after {r['compute'][-1]:.0f} "
                            f"world rollouts ({r['wall_s']:.0f} s)")  # fmt: skip
                    res[m] = done[keys[m]]
                prob["seeds"][str(s)] = res
        cost = done[f"{fp}:cost"]["cost"]
        for res in prob["seeds"].values():  # the gradient methods' compute from the cost measured last
            for m in GRADIENT:
                res[m]["compute"] = _gradient_compute(res[m]["evaluations"], cfg.n_train, cost["tangent_cost"]).tolist()
        prob["tangent_cost"] = cost
        prob["summary"] = summarise(prob)
        prob["experiment"] = cfg.mc.common.experiment
        prob["duration_s"] = cfg.mc.common.duration
        prob["params"] = list(cfg.params)
        problems[name] = prob
    doc = tables.jsonable({"problems": problems, "seeds": seeds, "trials": trials, "batch": batch,
                            "within": WITHIN, "versions": tables.versions(),
                            "total_s": time.perf_counter() - t_all,
                            "date": time.strftime("%Y-%m-%d")})  # fmt: skip
    files = {"compare.json": (json.dumps(doc, indent=2) + "\n").encode(), "compare.md": markdown(doc).encode(),
             "compare.png": report.compare_methods_png(doc)}  # fmt: skip
    outputs.write_files(out, files)
    parts_path.unlink(missing_ok=True)
    return doc


def _append(path: pathlib.Path, key: str, result: dict[str, Any]) -> None:
    with open(path, "a") as f:
        f.write(json.dumps({"key": key, "result": tables.jsonable(result)}) + "\n")


def _finite(v: float | None) -> float:
    return math.inf if v is None else v


def _frac(v: float | None) -> str:
    """A fraction of TPE's compute; ``None`` (JSON's inf) or inf: never reached."""
    return "∞" if v is None or not math.isfinite(v) else f"{v:.3f}"


def markdown(doc: dict[str, Any]) -> str:
    """``compare.md``: one table per problem (module docstring)."""
    v = doc["versions"]
    L = ["# objimp tune --compare", "",
         f"{doc['seeds']} seeds; search methods {doc['trials']} candidates each (Optuna's asked {doc['batch']} at a "
         f"time); compute in world-rollout equivalents; {v.get('device', '')} "
         f"({v.get('host_cpu', 'host CPU not recorded')}), jax {v.get('jax', '')}, "
         f"mujoco-mjx {v.get('mujoco-mjx', '')}, {doc['date']}.", ""]  # fmt: skip
    for name, p in doc["problems"].items():
        tc = p["tangent_cost"]
        L += [f"## {name}", "",
              f"{p['experiment']}, {p['duration_s']:g} s, {p['n_train']} training worlds, tuning "
              f"{', '.join(p['params'])}; gradient methods {p['iterations']} iterations; a gradient evaluation "
              f"costs {tc['tangent_cost']:.2f} world rollouts ({tc['gradient_s_per_world'] * 1e3:.1f} against "
              f"{tc['evaluate_s_per_world'] * 1e3:.1f} ms per world).", "",
              "| method | best objective, median (min–max) | compute | compute to reach TPE's best / TPE's "
              "compute, median (per seed) |",
              "| --- | ---: | ---: | --- |"]  # fmt: skip
        for m, s in p["summary"].items():
            per = ", ".join(_frac(f) for f in s["fraction_of_tpe_compute_to_reach_tpe"])
            L.append(f"| {m} | {s['final_best_median']:.4g} ({s['final_best_min']:.4g}–{s['final_best_max']:.4g}) | "
                     f"{s['compute']:.0f} | {_frac(s['fraction_median'])} ({per}) |")  # fmt: skip
        L.append("")
    return "\n".join(L) + "\n"


DEFAULTS = {"seeds": 5, "trials": 200, "batch": 8}


def main_from_args(args: Any) -> int:
    """``objimp tune --compare``: check, run, print one line per problem."""
    n = {k: DEFAULTS[k] if getattr(args, k) is None else getattr(args, k) for k in DEFAULTS}
    cfgs = check_args(args.config, n["seeds"], n["trials"], n["batch"])
    doc = run_compare(cfgs, [pathlib.Path(c).stem for c in args.config], args.out, n["seeds"], n["trials"],
                      n["batch"])  # fmt: skip
    for name, p in doc["problems"].items():
        best_g = min(GRADIENT, key=lambda m: _finite(p["summary"][m]["fraction_median"]))
        s = p["summary"][best_g]
        print(f"compare: {name}: {best_g} reaches TPE's best with {_frac(s['fraction_median'])} of TPE's compute "
              f"(median of {doc['seeds']} seeds); TPE {p['summary']['tpe']['final_best_median']:.4g}, {best_g} "
              f"{s['final_best_median']:.4g}")  # fmt: skip
    print(f"compare: -> {args.out} (compare.md, compare.json, compare.png)")
    return 0
