"""Tuning configs (``objimp tune CONFIG --out DIR``): TOML loading and validation.

Every mistake raises a one-line :class:`~objimp_jax.errors.ObjimpError` before anything
runs (an unknown key is named with the closest valid one). The experiment, trajectory,
starting gains and world distributions are those of a Monte Carlo config
(:mod:`objimp_jax.experiments.config`) and are validated by it::

    experiment = "fig4"
    duration = 0.45             # s
    precision = "float32"       # or "float64"
    chunk = 16                  # (gains, world) pairs per batched evaluation
    seed = 0                    # worlds: fold_in(PRNGKey(seed), index), as in montecarlo
    n_train_worlds = 4          # worlds 0 .. n_train-1: the tuning objective
    n_heldout_worlds = 32       # the next ones: never seen by the tuner, for the pass rate
    compile = "default"         # or "fast" (cheaper XLA compile, slower run; MJCF arms keep XLA's level)
    solver = "newton1"          # optional: MJX's constraint-solver setting, as in sweeps (objimp_jax.solvers)
    object_lag = 1              # optional: the object board's latency, as in Monte Carlo configs
    [move]                      # trajectory overrides, as in sweeps
    [gains]                     # the starting gains (merged with the experiment's)
    [uncertain]                 # world distributions, as in montecarlo configs
    [tune]
    params = ["kp_trans", "kv_trans", "int_kp", "int_ki", "q_weights"]   # see tuning.space
    optimizer = "adam"          # or "sgd"; or "lm": Levenberg-Marquardt (tuning.lstsq); in log space
    iterations = 20             # gradient evaluations (the last one only measures)
    learning_rate = 0.3         # per step, in log units (0.3: a factor e^0.3 = 1.35)
    schedule = "constant"       # or "cosine": decays to a tenth over the iterations
    clip_norm = 1.0             # optional clip of the gradient's global norm
    trust_radius = 0.5          # lm: the first trust region, in log units (at most 4 x it)
    heldout_every = 0           # > 0: the held-out pass rate of every n-th iterate (and the
                                # last), for the plot; its rollouts are not the tuner's
    [objective]
    form = "peak"               # or "margin" (tuning.objective: every bound's shortfall of
                                # target_margin, softplus of width softness)
    temperature = 0.02          # soft maximum's τ, in bounds
    target_margin = 0.3         # margin form: μ, in bounds
    softness = 0.05             # margin form: β, in bounds
    effort_weight = 0.0         # weight of mean(τ_joint²)
    robust = "cvar"             # or "mean", over the training worlds
    cvar_alpha = 0.75           # CVaR_α: mean of the worst 1 − α of worlds
    [search]                    # the baselines, on the same objective and worlds
    methods = ["grid"]          # any of "grid", "random", "cmaes"; [] for none
    points = 3                  # grid: log-spaced values per tuned entry
    samples = 20                # random: log-uniform samples (default: tune.iterations,
                                # the gradient's rollouts)
    popsize = 6                 # cmaes: candidates per generation (default 4 + 3 ln P)
    generations = 3             # cmaes: default tune.iterations / popsize, rounded up
    seed = 1
    [search.ranges]             # [low, high] per tuned name (every entry of a vector one)
    kp_trans = [100.0, 10000.0]
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import config as exp_config
from objimp_jax.tuning import cmaes, objective

TOP_KEYS = (
    "experiment", "duration", "precision", "chunk", "seed", "n_train_worlds", "n_heldout_worlds", "compile", "solver",
    "object_lag", "move", "gains", "uncertain", "tune", "objective", "search",
)  # fmt: skip
TUNE_KEYS = ("params", "optimizer", "iterations", "learning_rate", "schedule", "clip_norm", "heldout_every",
             "trust_radius")  # fmt: skip
SCHEDULES = ("constant", "cosine")
OBJECTIVE_KEYS = ("form", "temperature", "target_margin", "softness", "effort_weight", "robust", "cvar_alpha")
SEARCH_KEYS = ("methods", "points", "samples", "popsize", "generations", "seed", "ranges")
OPTIMIZERS = ("adam", "sgd", "lm")
SEARCH_METHODS = ("grid", "random", "cmaes")
COMPILE = ("default", "fast")
MAX_GRID = 4096
DEFAULT_SPAN = (0.1, 10.0)  # search range when none is given: the start times these


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    mc: exp_config.MonteCarloConfig  # experiment, trajectory, start gains, worlds (all of them)
    n_train: int
    n_heldout: int
    compile: str
    solver: str
    params: tuple[str, ...]
    optimizer: str
    iterations: int
    learning_rate: float
    schedule: str
    clip_norm: float | None
    heldout_every: int
    trust_radius: float
    objective: objective.ObjectiveSpec
    search_methods: tuple[str, ...]
    points: int
    samples: int
    popsize: int
    generations: int
    search_seed: int
    ranges: dict[str, tuple[float, float]]
    raw: dict[str, Any]


def _table(raw: dict[str, Any], name: str, valid: tuple[str, ...], where: str) -> dict[str, Any]:
    t = raw.get(name, {})
    if not isinstance(t, dict):
        raise ObjimpError(f"{where}: {name}: expected a table, got {type(t).__name__}")
    exp_config.check_keys(t, valid, f"{where}: [{name}]")
    return t


def _choice(v: Any, valid: tuple[str, ...], where: str) -> str:
    if v not in valid:
        raise ObjimpError(f"{where}: expected one of {', '.join(valid)}, got {v!r}")
    return v


def parse_tune(raw: dict[str, Any], where: str = "tune config") -> TuneConfig:
    """Validate a parsed TOML document; see the module docstring for the keys."""
    from objimp_jax.plant import load_scene
    from objimp_jax.tuning.space import make_space

    exp_config.check_keys(raw, TOP_KEYS, where)
    num, integer = exp_config.number, exp_config.integer
    n_train = integer(raw.get("n_train_worlds", 4), f"{where}: n_train_worlds")
    n_held = integer(raw.get("n_heldout_worlds", 32), f"{where}: n_heldout_worlds")
    shared = ("experiment", "duration", "precision", "solver", "object_lag", "chunk", "seed", "move", "gains",
              "uncertain")  # fmt: skip
    mc_raw = {k: raw[k] for k in shared if k in raw}
    mc_raw["n_worlds"] = n_train + n_held
    mc = exp_config.parse_montecarlo(mc_raw, where)
    comp = _choice(raw.get("compile", "default"), COMPILE, f"{where}: compile")

    tune = _table(raw, "tune", TUNE_KEYS, where)
    if "params" not in tune:
        raise ObjimpError(f"{where}: [tune] needs 'params', the list of gains to tune")
    params = tune["params"]
    if not isinstance(params, list):
        raise ObjimpError(f"{where}: tune.params: expected a list of names, got {params!r}")
    exp = exp_config.experiment_of(mc.common)
    solver = exp.solver  # the config's, or the experiment's own
    scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    make_space(params, scene.nominal.grasps, f"{where}: tune.params")
    optimizer = _choice(tune.get("optimizer", "adam"), OPTIMIZERS, f"{where}: tune.optimizer")
    iterations = integer(tune.get("iterations", 20), f"{where}: tune.iterations")
    lr = num(tune.get("learning_rate", 0.3), f"{where}: tune.learning_rate", positive=True)
    schedule = _choice(tune.get("schedule", "constant"), SCHEDULES, f"{where}: tune.schedule")
    clip = tune.get("clip_norm")
    clip = None if clip is None else num(clip, f"{where}: tune.clip_norm", positive=True)
    heldout_every = integer(tune.get("heldout_every", 0), f"{where}: tune.heldout_every", minimum=0)
    radius = num(tune.get("trust_radius", 0.5), f"{where}: tune.trust_radius", positive=True)

    ob = _table(raw, "objective", OBJECTIVE_KEYS, where)
    form = _choice(ob.get("form", "peak"), objective.FORMS, f"{where}: objective.form")
    temp = num(ob.get("temperature", 0.02), f"{where}: objective.temperature", positive=True)
    margin = num(ob.get("target_margin", 0.3), f"{where}: objective.target_margin", positive=True)
    if not margin < 1:
        raise ObjimpError(f"{where}: objective.target_margin: must be below 1 (a bound's whole range), got {margin}")
    soft = num(ob.get("softness", 0.05), f"{where}: objective.softness", positive=True)
    effort = num(ob.get("effort_weight", 0.0), f"{where}: objective.effort_weight", nonneg=True)
    rob = _choice(ob.get("robust", "cvar"), objective.ROBUST, f"{where}: objective.robust")
    alpha = num(ob.get("cvar_alpha", 0.75), f"{where}: objective.cvar_alpha", nonneg=True)
    if not alpha < 1:
        raise ObjimpError(f"{where}: objective.cvar_alpha: must be below 1, got {alpha}")
    spec = objective.ObjectiveSpec(exp.kind, temp, effort, rob, alpha, form, margin, soft, exp.bounds)

    se = _table(raw, "search", SEARCH_KEYS, where)
    methods = se.get("methods", ["grid"])
    if not isinstance(methods, list):
        raise ObjimpError(f"{where}: search.methods: expected a list of {', '.join(SEARCH_METHODS)}, got {methods!r}")
    for i, m in enumerate(methods):
        _choice(m, SEARCH_METHODS, f"{where}: search.methods[{i}]")
    if len(set(methods)) != len(methods):
        raise ObjimpError(f"{where}: search.methods lists a method twice: {methods}")
    points = integer(se.get("points", 3), f"{where}: search.points")
    samples = integer(se.get("samples", iterations), f"{where}: search.samples")
    n_entries = sum(make_space(params, scene.nominal.grasps).sizes)
    popsize = se.get("popsize", cmaes.make(n_entries).popsize)
    popsize = integer(popsize, f"{where}: search.popsize", minimum=2)
    generations = integer(se.get("generations", -(-iterations // popsize)), f"{where}: search.generations")
    sseed = integer(se.get("seed", 1), f"{where}: search.seed", minimum=0)
    rr = se.get("ranges", {})
    if not isinstance(rr, dict):
        raise ObjimpError(f"{where}: search.ranges: expected a table, got {type(rr).__name__}")
    exp_config.check_keys(rr, tuple(params), f"{where}: [search.ranges]")
    ranges = {}
    for k, v in rr.items():
        w = f"{where}: search.ranges.{k}"
        if not isinstance(v, list) or len(v) != 2:
            raise ObjimpError(f"{w}: expected [low, high], got {v!r}")
        lo, hi = num(v[0], f"{w}[0]", positive=True), num(v[1], f"{w}[1]", positive=True)
        if not lo < hi:
            raise ObjimpError(f"{w}: low ({lo}) must be below high ({hi})")
        ranges[k] = (lo, hi)
    if "grid" in methods and points**n_entries > MAX_GRID:
        raise ObjimpError(
            f"{where}: search: a grid of {points}^{n_entries} = {points**n_entries} configurations is over "
            f"{MAX_GRID}; lower search.points or search with 'random' or 'cmaes'"
        )
    return TuneConfig(mc, n_train, n_held, comp, solver, tuple(params), optimizer, iterations, lr, schedule, clip,
                      heldout_every, radius, spec, tuple(methods), points, samples, popsize, generations, sseed, ranges,
                      raw)  # fmt: skip


def load_tune(path: str | pathlib.Path) -> TuneConfig:
    return parse_tune(exp_config.load_toml(path), where=str(path))
