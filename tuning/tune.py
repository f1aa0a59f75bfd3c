"""``objimp tune CONFIG --out DIR``: tune gains against the paper's bounds.

Steps: build the problem (experiment, start gains, tunable space, objective), draw the
worlds (``n_train`` for the objective, then ``n_heldout`` never shown to the tuner, as
:func:`objimp_jax.experiments.montecarlo.sample_world` draws them, every uncertainty of the
config), tell apart the worlds no controller can pass
(:mod:`objimp_jax.experiments.feasibility`), run gradient descent in forward mode (with the
held-out pass rate of its iterates, where ``heldout_every`` asks for it) and each baseline
of ``[search] methods`` on the same objective and worlds, then evaluate the start, the
tuned, each baseline's best and the paper's gains on the training worlds, the held-out
worlds and the nominal world (and, where some held-out worlds are infeasible, on those
worlds with their sensor biases removed: the oracle).

Outputs in DIR, all written into a temporary folder beside it and moved in only when
complete (a failed run leaves DIR as it was):

* ``tuned_gains.toml``: a ``[gains]`` table of :func:`objimp_jax.params.make_gains` keyword
  arguments (the experiment's gains, with the config's and the tuned ones merged in); for
  ``objimp reproduce --gains`` and configs' ``gains_file``.
* ``report.md``: what a user reads first (:mod:`objimp_jax.tuning.report`).
* ``report.json``: everything: per-iteration history, each method's trace, rollouts and
  times, per gain set and world group the pass rates overall, per bound and over the
  feasible worlds with Wilson 95 % intervals, the infeasible worlds and their oracle.
* ``objective.png`` (objective and held-out pass rate against iteration),
  ``methods.png`` (best objective against rollouts, every method) and ``trajectories.png``
  (position error and internal force on the nominal world).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import platform
import time
from typing import Any

import jax
import numpy as np

from objimp_jax import engine, outputs, programs, progress, runtime
from objimp_jax.experiments import batched, feasibility, montecarlo, paper, tables
from objimp_jax.experiments import config as exp_config
from objimp_jax.params import Gains
from objimp_jax.tuning import evaluate, report, search
from objimp_jax.tuning.config import DEFAULT_SPAN, TuneConfig
from objimp_jax.tuning.space import LOG_FLOOR, gains_kwargs, make_space

WITHIN = 0.01  # "reached" another method's best: within 1 % of it
CHECKPOINT = "checkpoint"  # objimp tune's checkpoint folder in --out, while the run is not complete


def _log(msg: str) -> None:
    progress.write(f"tune: {msg}")


def run_tune(
    cfg: TuneConfig,
    out: str | pathlib.Path,
    log: Any = _log,
    checkpoint: str | pathlib.Path | None = None,
    deadline: float | None = None,
) -> dict[str, Any]:
    """Run the tuning of ``cfg`` and write its outputs into ``out``; returns the report.
    ``out`` is checked first (:func:`objimp_jax.outputs.check_output_dir`).

    ``checkpoint``: a folder where the run keeps its state and resumes from
    (:class:`objimp_jax.tuning.search.Store`): gradient descent after every iteration, each
    search method once done, each chunk of the held-out checks and of the final evaluation;
    a run of the same config resumes from it, on this machine or another. ``deadline`` (a
    ``time.perf_counter()``): no iteration, search or evaluation starts after it; a run
    stopped so returns a partial report (``complete`` false: the iterations done, their
    history and times) and writes nothing into ``out``."""
    out = outputs.check_output_dir(out, "tune")
    ck = None if checkpoint is None else search.Store(pathlib.Path(checkpoint), exp_config.fingerprint(cfg.raw))
    with runtime.precision(cfg.mc.common.precision) as dtype:
        doc, files = _run(cfg, dtype, log, ck, deadline)
    if files:
        outputs.write_files(out, files)
    return doc


def _same_as_earlier(sets: dict[str, Gains]) -> dict[str, str]:
    """``{name: earlier}`` for each gain set whose every leaf equals that of an earlier set, a
    float to 16 units of its precision (the start's trip through log space and back)."""

    def same(a: np.ndarray, b: np.ndarray) -> bool:
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        if np.issubdtype(a.dtype, np.floating):
            return bool(np.allclose(a, b, rtol=16 * np.finfo(a.dtype).eps, atol=0.0))
        return bool(np.array_equal(a, b))

    out: dict[str, str] = {}
    flat = {n: [np.asarray(x) for x in jax.tree_util.tree_leaves(g)] for n, g in sets.items()}
    names = list(sets)
    for k, n in enumerate(names):
        for m in names[:k]:
            if m not in out and all(same(a, b) for a, b in zip(flat[n], flat[m], strict=True)):
                out[n] = m
                break
    return out


def _late(deadline: float | None) -> bool:
    return deadline is not None and time.perf_counter() > deadline


def _partial(cfg: TuneConfig, problem: Any, hist: list[dict[str, Any]], stopped: str, t_start: float,
             steps: int) -> dict[str, Any]:  # fmt: skip
    """The report of a run stopped at its deadline before ``stopped``."""
    return tables.jsonable({
        "complete": False,
        "stopped_before": stopped,
        "experiment": problem.exp.name,
        "precision": cfg.mc.common.precision,
        "solver": {"setting": cfg.solver, "iterations": int(problem.mx.opt.iterations),
                   "ls_iterations": int(problem.mx.opt.ls_iterations)},
        "iterations": cfg.iterations,
        "iterations_done": len(hist),
        "n_train": cfg.n_train,
        "physics_steps": steps,
        "tangents_per_rollout": problem.space.size,
        "history": hist,
        "programs": problem.records(),
        "timings": {"compile_s": problem.compile_s, "total_s": time.perf_counter() - t_start},
        "rollouts_total": problem.rollouts,
    })  # fmt: skip


def _box(cfg: TuneConfig, space: Any, theta0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The search box in gains: the config's ranges, else the start times DEFAULT_SPAN."""
    span = np.log(np.asarray(DEFAULT_SPAN))
    lows, highs = np.exp(theta0 + span[0]), np.exp(theta0 + span[1])
    for n, sl in space.slices().items():
        if n in cfg.ranges:
            lows[sl], highs[sl] = cfg.ranges[n]
    return lows, highs


def _pass_counts(m: dict[str, np.ndarray], infeasible: np.ndarray) -> dict[str, Any]:
    """Pass counts of one gain set on a group of worlds: overall, per bound, and over the
    feasible and the infeasible worlds apart, each with its Wilson 95 % interval."""
    n = len(m["pass"])
    ok = np.asarray(m["pass"], bool)
    out = {
        "n_worlds": n,
        "n_pass": int(ok.sum()),
        "pass_rate": float(ok.mean()),
        "pass_rate_ci": list(montecarlo.wilson(int(ok.sum()), n)),
        "per_bound": {},
        **feasibility.split_summary(ok, infeasible, montecarlo.wilson),
    }
    div = np.asarray(m["diverged"], bool)
    for k, v in m.items():
        if k.startswith("pass_"):
            kk = int(np.sum(np.asarray(v, bool) & ~div))
            out["per_bound"][k[5:]] = {
                "n_pass": kk,
                "pass_rate": kk / n,
                "pass_rate_ci": list(montecarlo.wilson(kk, n)),
            }
    return out


@dataclasses.dataclass(frozen=True)
class Setup:
    """What a tune builds from its config before anything runs: the experiment, its scene,
    the start gains and their ``theta``, the search box, the problem and the world draws
    (training first, then held-out); ``batch(idx)`` makes the worlds of draws ``idx``."""

    exp: Any
    scene: Any
    base: Any
    space: Any
    theta0: np.ndarray
    lows: np.ndarray
    highs: np.ndarray
    timing: Any
    problem: evaluate.Problem
    draws: list[Any]

    def batch(self, idx: Any, mc: Any, draws: list[Any] | None = None) -> engine.World:
        ctrl0 = self.problem.runner.controller()
        ds = self.draws if draws is None else draws
        return montecarlo.world_batch(mc, self.problem.runner, ctrl0, ds, np.asarray(list(idx)))


def draw_worlds(mc: Any, scene: Any, count: int) -> list[Any]:
    """Worlds ``0 … count−1`` of the Monte Carlo config ``mc`` for the arms of ``scene``."""
    return [montecarlo.sample_world(mc, scene.k, w, scene.n_joints) for w in range(count)]


def chunk_of(cfg: TuneConfig, su: Setup) -> int:
    """(gains, world) pairs per batched evaluation of a tune of ``cfg``: one compiled shape
    for every evaluation it runs (:func:`objimp_jax.experiments.batched.chunk_size`)."""
    n_all = cfg.n_train + cfg.n_heldout
    return batched.chunk_size(cfg.mc.common.chunk, max(n_all, 1), su.problem.runner.world_bytes)


def setup(cfg: TuneConfig, dtype: Any) -> Setup:
    """The :class:`Setup` of ``cfg`` (worlds drawn as ``objimp montecarlo`` draws them)."""
    exp = exp_config.experiment_of(cfg.mc.common)
    scene = engine.scene(exp.scene, exp.coulomb_scale)  # the problem's runner's scene
    base = paper.make_gains(exp, scene, dtype=dtype)
    space = make_space(cfg.params, scene.nominal.grasps)
    theta0 = space.theta_of(base)
    timing = exp_config.timing_of(cfg.mc.common, {})
    problem = evaluate.Problem(
        exp,
        dtype,
        space,
        cfg.objective,
        base,
        programs.FAST_COMPILER_OPTIONS if cfg.compile == "fast" else None,
        montecarlo.has_latency(cfg.mc),
        timing,
    )
    lows, highs = _box(cfg, space, theta0)
    draws = draw_worlds(cfg.mc, scene, cfg.n_train + cfg.n_heldout)
    return Setup(exp, scene, base, space, theta0, lows, highs, timing, problem, draws)


@dataclasses.dataclass
class _Tune:
    """What every phase of one tune reads: the config and its :class:`Setup`, the training,
    held-out and nominal worlds, which of them no controller can pass, the chunk size, the
    progress bar, the checkpoint and the deadline."""

    cfg: TuneConfig
    su: Setup
    log: Any
    checkpoint: Any
    deadline: float | None
    t_start: float
    train: engine.World
    held: engine.World
    nominal: engine.World
    feas: dict[str, Any]
    chunk: int
    bar: Any

    @property
    def problem(self) -> evaluate.Problem:
        return self.su.problem

    @property
    def inf_train(self) -> np.ndarray:
        return self.feas["infeasible"][: self.cfg.n_train]

    @property
    def inf_held(self) -> np.ndarray:
        return self.feas["infeasible"][self.cfg.n_train :]

    def stop(self, hist: list[dict[str, Any]], before: str) -> tuple[dict[str, Any], dict[str, bytes]]:
        """The partial report of a run stopped at its deadline ``before`` a phase."""
        self.bar.close()
        steps = self.problem.n_windows * self.su.timing.arm_every
        return _partial(self.cfg, self.problem, hist, before, self.t_start, steps), {}


def _start(cfg: TuneConfig, dtype: Any, log: Any, checkpoint: Any, deadline: float | None) -> _Tune:
    """The tune's setup, worlds and progress bar (its total: every rollout the run will do)."""
    t_start = time.perf_counter()
    su = setup(cfg, dtype)
    exp, problem, n_all = su.exp, su.problem, cfg.n_train + cfg.n_heldout
    nominal_cfg = dataclasses.replace(cfg.mc, uncertain={})
    feas = feasibility.infeasible_worlds(exp.kind, su.scene, su.draws, exp.bounds)
    inf_train, inf_held = feas["infeasible"][: cfg.n_train], feas["infeasible"][cfg.n_train :]
    log(f"{exp.name}, {problem.n_windows} arm ticks, {cfg.n_train} training and {cfg.n_heldout} held-out worlds "
        f"({int(inf_train.sum())} and {int(inf_held.sum())} of them no controller can pass), tuning "
        f"{', '.join(su.space.labels())} ({cfg.mc.common.precision})")  # fmt: skip
    if note := exp_config.solver_caveat(cfg.mc.common):
        log(note)
    n_cand = {"grid": cfg.points**su.space.size, "random": cfg.samples, "cmaes": cfg.generations * cfg.popsize}
    every = cfg.heldout_every
    n_checks = 0 if every == 0 else len({*range(0, cfg.iterations, every), cfg.iterations - 1})
    n_sets = 3 + len(cfg.search_methods)
    total = cfg.n_train * (cfg.iterations + sum(n_cand[m] for m in cfg.search_methods))
    total += n_checks * cfg.n_heldout + n_sets * (n_all + 1) + 2 * int(inf_held.sum())
    return _Tune(
        cfg=cfg, su=su, log=log, checkpoint=checkpoint, deadline=deadline, t_start=t_start,
        train=su.batch(range(cfg.n_train), cfg.mc), held=su.batch(range(cfg.n_train, n_all), cfg.mc),
        nominal=su.batch([0], nominal_cfg, draw_worlds(nominal_cfg, su.scene, 1)), feas=feas,
        chunk=chunk_of(cfg, su),
        bar=progress.Bar(total, "tune", "rollout"),
    )  # fmt: skip


def _gradient_phase(t: _Tune) -> tuple[dict[str, Any], dict[str, Any]]:
    """Gradient descent (forward mode) on the same training worlds at every iteration, with
    the held-out pass rate of every ``heldout_every``-th iterate; its result and its report
    entry (the held-out checks' time, their compile included, kept apart from its own)."""
    cfg, problem, every = t.cfg, t.problem, t.cfg.heldout_every
    check_s = [0.0, 0.0]  # wall, compile

    def held_check(it: int, theta: np.ndarray) -> dict[str, Any]:
        if every == 0 or (it % every and it != cfg.iterations - 1):
            return {}
        t1, c1 = time.perf_counter(), problem.compile_s
        g = evaluate.broadcast(problem.gains_of(theta), cfg.n_heldout)
        m = evaluate.evaluate_pairs(problem, g, t.held, t.chunk, t.bar, t.checkpoint, f"heldout{it}")["metrics"]
        c = _pass_counts(m, t.inf_held)
        check_s[0] += time.perf_counter() - t1
        check_s[1] += problem.compile_s - c1
        return {"heldout_pass_rate": c["pass_rate"], "heldout_feasible_pass_rate": c["feasible"]["pass_rate"]}

    c0 = problem.compile_s
    grad = search.gradient_descent(
        problem, t.su.theta0, t.train, cfg.optimizer, cfg.iterations, cfg.learning_rate, cfg.clip_norm, None,
        cfg.schedule, t.bar, held_check, None if t.checkpoint is None else t.checkpoint.gradient, t.deadline,
        cfg.trust_radius,
    )  # fmt: skip
    hist = grad["history"]
    if not grad["complete"]:
        return grad, {}
    grad_compile = problem.compile_s - c0 - check_s[1]
    return grad, {
        "optimizer": cfg.optimizer,
        "learning_rate": cfg.learning_rate,
        "trust_radius": cfg.trust_radius,
        "schedule": cfg.schedule,
        "clip_norm": cfg.clip_norm,
        "iterations": cfg.iterations,
        "rollouts": hist[-1]["rollouts"],
        "tangents_per_rollout": t.su.space.size,
        "wall_s": hist[-1]["wall_s"] - grad_compile,
        "compile_s": grad_compile,
        "heldout_checks_s": check_s[0],
        "history": hist,
        "trace": {"rollouts": [h["rollouts"] for h in hist],
                  "best_objective": np.minimum.accumulate([h["objective"] for h in hist]).tolist()},
    }  # fmt: skip


def _search_method(t: _Tune, name: str) -> dict[str, Any]:
    """One baseline search (grid, random or CMA-ES) on the gradient's objective and training
    worlds, or its result kept by the checkpoint; its report entry."""
    cfg, problem, su = t.cfg, t.problem, t.su
    c0 = problem.compile_s
    kept = None if t.checkpoint is None else t.checkpoint.load(f"search_{name}")
    if kept is not None:
        s = kept
        t.log(f"{name}: resumed from the checkpoint ({int(s['rollouts'])} rollouts)")
    elif name == "cmaes":
        t.log(f"cmaes: {cfg.generations} generations of {cfg.popsize} x {cfg.n_train} worlds")
        s = search.cmaes_search(problem, su.theta0, su.lows, su.highs, t.train, cfg.n_train, t.chunk,
                                cfg.generations, cfg.popsize, cfg.search_seed, t.bar)  # fmt: skip
    else:
        if name == "grid":
            thetas = search.grid_thetas(su.theta0, su.lows, su.highs, cfg.points)
        else:
            thetas = search.random_thetas(su.lows, su.highs, cfg.samples, cfg.search_seed)
        t.log(f"{name} search: {len(thetas)} candidates x {cfg.n_train} worlds")
        s = search.search(problem, thetas, t.train, cfg.n_train, t.chunk, t.bar)
    if t.checkpoint is not None and kept is None:
        t.checkpoint.save(f"search_{name}", {k: v for k, v in s.items() if k != "J"})
    compile_s = problem.compile_s - c0
    best_obj = float(s["objectives"][s["best"]])
    t.log(f"{name}: best objective {best_obj:.4f} ({s['rollouts']} rollouts)")
    return {
        "n_candidates": len(s["objectives"]),
        "best_objective": best_obj,
        "best_n_pass_train": int(s["n_pass"][s["best"]]),
        "best_gains": gains_kwargs(problem.gains_of(s["theta"]), su.space.names),
        "theta": np.asarray(s["theta"], float).tolist(),
        "rollouts": s["rollouts"],
        "wall_s": s["wall_s"] - compile_s,
        "compile_s": compile_s,
        "objectives": np.asarray(s["objectives"]).tolist(),
        "trace": search.best_so_far(s["objectives"], cfg.n_train),
        **({"popsize": s["popsize"], "sigma": s["sigma"]} if name == "cmaes" else {}),
    }


def _evaluate_sets(t: _Tune, sets: dict[str, Gains]) -> tuple[dict[str, Any], dict[str, Any], dict[str, str]]:
    """Every gain set on the training, held-out and nominal worlds (a set equal to an earlier
    one, as the paper's gains when they are the start, runs once): each set's summary per
    group, its nominal world's time series, and which sets were taken as an earlier one."""
    cfg, problem, space = t.cfg, t.problem, t.su.space
    groups = {"train": (t.train, t.inf_train), "heldout": (t.held, t.inf_held),
              "nominal": (t.nominal, np.zeros(1, bool))}  # fmt: skip
    pair_gains, pair_worlds, where = [], [], {}
    i = 0
    same = _same_as_earlier(sets)
    for name, g in sets.items():
        for grp, (ws, inf) in groups.items():
            if name in same:
                where[name, grp] = where[same[name], grp]
                continue
            pair_gains.append(evaluate.broadcast(g, len(inf)))
            pair_worlds.append(ws)
            where[name, grp] = slice(i, i + len(inf))
            i += len(inf)
    if same:
        t.bar.update(sum(len(inf) for _, inf in groups.values()) * len(same))
    n_run = len(sets) - len(same)
    t.log(f"evaluating {n_run} gain sets on {i // n_run} worlds each"
          + "".join(f" ({a} is {b})" for a, b in same.items()))  # fmt: skip
    r = evaluate.evaluate_pairs(problem, evaluate.concat(pair_gains), evaluate.concat(pair_worlds), t.chunk, t.bar,
                                t.checkpoint)  # fmt: skip
    results = {}
    for name in sets:
        res = {}
        for grp, (_, inf) in groups.items():
            sl = where[name, grp]
            m = {kk: v[sl] for kk, v in r["metrics"].items()}
            res[grp] = {
                **search.summary_of(r["J"][sl], cfg.objective),
                "peak_max": float(np.max(r["peak"][sl])),
                **_pass_counts(m, inf),
                "n_diverged": int(np.sum(m["diverged"])),
                "worst_metrics": {kk: np.max(v, axis=0) for kk, v in m.items() if not kk.startswith("pass")},
            }
        nom = where[name, "nominal"]
        res["nominal"]["metrics"] = {kk: v[nom][0] for kk, v in r["metrics"].items()}
        res["gains"] = gains_kwargs(sets[name])
        res["tuned_values"] = dict(zip(space.labels(), np.exp(space.theta_of(sets[name])).tolist(), strict=True))
        results[name] = res
    series = {name: {kk: v[where[name, "nominal"]][0] for kk, v in r["series"].items()} for name in sets}
    return results, series, same


def _oracle(t: _Tune, sets: dict[str, Gains]) -> dict[str, Any] | None:
    """The tuned and the paper's gains on the infeasible held-out worlds with their sensor
    biases removed (the oracle), or ``None`` where every held-out world is feasible."""
    held_ids = np.arange(t.cfg.n_train, t.cfg.n_train + t.cfg.n_heldout)[t.inf_held]
    if not len(held_ids):
        return None
    fixed = {int(w): feasibility.oracle_draws(t.su.draws[int(w)]) for w in held_ids}
    ows = t.su.batch(held_ids, t.cfg.mc, fixed)
    oracle = {"what": "the infeasible held-out worlds with their wrist-sensor biases and object-mass error removed",
              "worlds": held_ids.tolist()}  # fmt: skip
    for name in ("tuned", "paper"):
        m = evaluate.evaluate_pairs(t.problem, evaluate.broadcast(sets[name], len(held_ids)), ows, t.chunk, t.bar,
                                    t.checkpoint, f"oracle_{name}")  # fmt: skip
        flags = {kk: v for kk, v in m["metrics"].items() if kk == "pass" or kk.startswith("pass_")}
        oracle[name] = feasibility.oracle_summary(held_ids, flags, montecarlo.wilson)
    return oracle


def _run(
    cfg: TuneConfig, dtype: Any, log: Any, checkpoint: Any = None, deadline: float | None = None
) -> tuple[dict[str, Any], dict[str, bytes]]:
    t = _start(cfg, dtype, log, checkpoint, deadline)
    su, problem = t.su, t.problem
    exp, space, timing = su.exp, su.space, su.timing
    grad, gradient = _gradient_phase(t)
    hist = grad["history"]
    if not grad["complete"]:
        return t.stop(hist, "gradient")
    methods: dict[str, dict[str, Any]] = {}
    for name in cfg.search_methods:
        if _late(deadline):
            return t.stop(hist, f"search {name}")
        methods[name] = _search_method(t, name)
    comparison = _compare(gradient, methods)
    ranges = {n: [float(su.lows[sl][0]), float(su.highs[sl][0])] for n, sl in space.slices().items()}

    sets = {"start": problem.gains_of(su.theta0), "tuned": problem.gains_of(grad["theta"])}
    for name, mdoc in methods.items():
        sets[f"{name}_best"] = problem.gains_of(np.asarray(mdoc["theta"]))
    sets["paper"] = paper.make_gains(paper.get(exp.name), su.scene, dtype=dtype)
    if _late(deadline):
        return t.stop(hist, "evaluation")
    t_eval = time.perf_counter()
    results, series, same = _evaluate_sets(t, sets)
    oracle = _oracle(t, sets)
    t.bar.close()
    t_eval = time.perf_counter() - t_eval

    # CRN check: the start's training objective from the evaluation program against the
    # gradient program's first iteration (same worlds, same keys, another program).
    crn = {"gradient_program": hist[0]["objective"], "evaluation_program": results["start"]["train"]["objective"]}
    crn["abs_diff"] = abs(crn["gradient_program"] - crn["evaluation_program"])

    tuned_kwargs = {**{kk: _plain(v) for kk, v in exp.gains.items()}, **gains_kwargs(sets["tuned"], space.names)}
    held_t = results["tuned"]["heldout"]
    doc = {
        "experiment": exp.name,
        "scene": exp.scene,
        "duration_s": exp.duration,
        "move": exp.move,
        "precision": cfg.mc.common.precision,
        "solver": {
            "setting": cfg.solver,
            "iterations": int(problem.mx.opt.iterations),
            "ls_iterations": int(problem.mx.opt.ls_iterations),
        },
        "timing_steps": {
            "object_every": timing.object_every,
            "arm_every": timing.arm_every,
            "object_lag_windows": timing.object_lag,
        },
        "tuned_parameters": space.labels(),
        "objective_spec": dataclasses.asdict(cfg.objective),
        "uncertain": {kk: vars(v) for kk, v in cfg.mc.uncertain.items()},
        "note_start": f"PI gains below {LOG_FLOOR} start at {LOG_FLOOR} (log space)",
        "initial_objective": hist[0]["objective"],
        "final_objective": hist[-1]["objective"],
        "best_objective": hist[grad["best_iteration"]]["objective"],
        "best_iteration": grad["best_iteration"],
        "gradient": gradient,
        "methods": methods,
        "search_ranges": ranges,
        "comparison": comparison,
        "heldout_pass_rate": held_t["pass_rate"],
        "heldout_pass_rate_ci": held_t["pass_rate_ci"],
        "heldout_worlds": [cfg.n_train, cfg.n_train + cfg.n_heldout - 1],
        "feasibility": {
            "rule": t.feas["rule"],
            "infeasible_train": np.flatnonzero(t.inf_train).tolist(),
            "infeasible_heldout": [] if oracle is None else oracle["worlds"],
            "offset_N": t.feas["offset_N"].tolist(),
            "oracle": oracle,
        },
        "tuned_beats_paper": {
            grp: results["tuned"][grp]["objective"] < results["paper"][grp]["objective"] for grp in ("train", "heldout")
        },
        "results": results,
        "evaluated_as": same,  # a gain set equal to an earlier one: its results are that one's
        "tuned_gains": tuned_kwargs,
        "crn_check": crn,
        "timings": {"evaluation_s": t_eval, "compile_s": problem.compile_s, "total_s": time.perf_counter() - t.t_start},
        "rollouts_total": problem.rollouts,
        "complete": True,
        "physics_steps": problem.n_windows * timing.arm_every,
        "programs": problem.records(),
        "config": cfg.raw,
        "versions": tables.versions(),
        "host": {"cpus": os.cpu_count(), "machine": platform.machine(), "date": time.strftime("%Y-%m-%d")},
    }
    doc = tables.jsonable(doc)
    files = {
        "tuned_gains.toml": gains_toml(tuned_kwargs, exp.name, doc).encode(),
        "report.json": (json.dumps(tables.jsonable(doc), indent=2) + "\n").encode(),
        "report.md": report.markdown(doc).encode(),
        "objective.png": report.history_png(doc),
        "methods.png": report.methods_png(doc),
        "trajectories.png": report.series_png(problem.time_series_t, series, exp.kind, exp.bounds),
    }
    return doc, files


def _compare(gradient: dict[str, Any], methods: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The gradient against each method on the same objective and worlds: whether and after
    how many rollouts it came within :data:`WITHIN` of the method's best, and each one's best
    at the gradient's whole budget of rollouts."""
    g_roll = np.asarray(gradient["trace"]["rollouts"])
    g_best = np.asarray(gradient["trace"]["best_objective"])
    budget = int(g_roll[-1])
    out = {"gradient_rollouts": budget, "gradient_best": float(g_best[-1]), "within": WITHIN, "methods": {}}
    for name, m in methods.items():
        m_roll, m_best = np.asarray(m["trace"]["rollouts"]), np.asarray(m["trace"]["best_objective"])
        target = m["best_objective"]
        hit = np.flatnonzero(g_best <= target + WITHIN * abs(target))
        at_budget = m_best[m_roll <= budget]
        out["methods"][name] = {
            "best_objective": target,
            "rollouts": int(m_roll[-1]),
            "gradient_within": bool(len(hit)),
            "gradient_rollouts_to_within": int(g_roll[hit[0]]) if len(hit) else None,
            "rollout_ratio": float(m_roll[-1] / g_roll[hit[0]]) if len(hit) else None,
            "best_at_gradient_budget": float(at_budget[-1]) if len(at_budget) else None,
        }
    return out


def _plain(v: Any) -> Any:
    a = np.asarray(v, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()


def _toml_value(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def gains_toml(kwargs: dict[str, Any], experiment: str, doc: dict[str, Any] | None = None) -> str:
    """A TOML document with a ``[gains]`` table of ``make_gains`` keyword arguments."""
    lines = [f"# Gains tuned by objimp tune for {experiment}."]
    if doc is not None:
        lines.append(
            f"# objective {doc['initial_objective']:.4g} -> {doc['best_objective']:.4g}; held-out pass rate "
            f"{doc['heldout_pass_rate']:.3f} (95 % CI {doc['heldout_pass_rate_ci'][0]:.3f}-"
            f"{doc['heldout_pass_rate_ci'][1]:.3f}) over {doc['results']['tuned']['heldout']['n_worlds']} worlds; "
            f"{doc['duration_s']:g} s horizon, {doc['precision']}, {doc['versions']['device']}"
        )
    lines += [f'experiment = "{experiment}"', "", "[gains]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in kwargs.items()]
    return "\n".join(lines) + "\n"
