"""Sweep and Monte Carlo configs: TOML loading and validation at the boundary.

Every mistake in a config (malformed TOML, an unknown key, a wrong type, a non-positive
gain, an empty grid or range) raises a one-line :class:`~objimp_jax.errors.ObjimpError`
before anything runs; an unknown key is named with the closest valid key.

Sweep config::

    experiment = "fig4"          # one of experiments.paper.EXPERIMENTS
    duration = 0.5               # s, optional override of the experiment's duration
    precision = "float32"        # or "float64"
    chunk = 4                    # worlds per batched rollout (the last chunk is padded)
    combine = "grid"             # "grid" (cartesian product) or "zip"
    [move]                       # optional overrides of the experiment's trajectory
    dp = [0.0, 0.0, -0.03]
    [gains]                      # optional overrides of the experiment's gains
    int_kp = 0.2
    [axes]                       # what is swept: a list of values or {start, stop, num}
    kv = [10.0, 20.0]
    kp = [[1000.0, 1600.0], [1500.0, 1600.0]]
    object_mass_scale = {start = 0.8, stop = 1.2, num = 3}

Monte Carlo config: the same top-level keys (without ``combine`` and ``axes``), plus
``n_worlds``, ``seed`` and an ``[uncertain]`` table of distributions, each
``{dist = "uniform", low, high}`` or ``{dist = "normal", mean, std, low, high}`` (the
normal one clipped to its explicit bounds).
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import pathlib
import tomllib
from typing import Any

import numpy as np

from objimp_jax.errors import ObjimpError

# Gains that can be swept or set (keyword arguments of objimp_jax.params.make_gains).
GAIN_KEYS = (
    "kp", "kv", "ideal_mass", "ideal_inertia", "q_weights", "int_kp", "int_ki", "int_limit",
    "null_damping", "dls_lambda", "sigma_threshold", "fext_filter_tau",
)  # fmt: skip
# Plant parameters that can be swept: the true object's mass and inertia, as a factor on
# the scene's (the controller keeps its nominal model).
PLANT_KEYS = ("object_mass_scale",)
AXIS_KEYS = GAIN_KEYS + PLANT_KEYS
MOVE_KEYS = ("dp", "angle", "t0", "T", "force", "detect_force", "ramp")
COMMON_KEYS = ("experiment", "duration", "precision", "chunk", "move", "gains")
SWEEP_KEYS = (*COMMON_KEYS, "combine", "axes")
MC_KEYS = (*COMMON_KEYS, "n_worlds", "seed", "uncertain")
# Uncertain quantities of a Monte Carlo world:
#   object_mass_scale  factor on the true object's mass and inertia (plant differs from model)
#   model_mass_scale   factor on the controller's nominal object mass and inertia
#   wrench_std         N, white noise on every wrist force reading (torques: a tenth of it)
#   wrench_bias        N, bound of a constant per-sensor force bias (torques: a tenth of it)
#   q_std              rad, white noise on the joint encoders
UNCERTAIN_KEYS = ("object_mass_scale", "model_mass_scale", "wrench_std", "wrench_bias", "q_std")
DIST_KEYS = ("dist", "low", "high", "mean", "std")
RANGE_KEYS = ("start", "stop", "num")
PRECISIONS = ("float32", "float64")
COMBINE = ("grid", "zip")


def _unknown(key: str, valid: tuple[str, ...], where: str) -> ObjimpError:
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(valid)}"
    return ObjimpError(f"{where}: unknown key {key!r}{hint}")


def _check_keys(table: dict[str, Any], valid: tuple[str, ...], where: str) -> None:
    for k in table:
        if k not in valid:
            raise _unknown(k, valid, where)


def _number(v: Any, where: str, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ObjimpError(f"{where}: expected a number, got {type(v).__name__} {v!r}")
    if not np.isfinite(v):
        raise ObjimpError(f"{where}: must be finite, got {v!r}")
    if positive and not v > 0:
        raise ObjimpError(f"{where}: must be positive, got {v!r}")
    if nonneg and not v >= 0:
        raise ObjimpError(f"{where}: must not be negative, got {v!r}")
    return float(v)


def _int(v: Any, where: str, minimum: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ObjimpError(f"{where}: expected an integer, got {type(v).__name__} {v!r}")
    if v < minimum:
        raise ObjimpError(f"{where}: must be at least {minimum}, got {v}")
    return v


def _numeric_value(v: Any, where: str) -> Any:
    """A number or a (nested) list of numbers, as given (tuples for lists)."""
    if isinstance(v, list):
        if not v:
            raise ObjimpError(f"{where}: empty list")
        return tuple(_numeric_value(x, f"{where}[{i}]") for i, x in enumerate(v))
    return _number(v, where)


def load_toml(path: str | pathlib.Path) -> dict[str, Any]:
    """Parse a TOML file; a syntax error is one line that names the file and the line."""
    p = pathlib.Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise ObjimpError(f"{p}: cannot read config ({e.strerror})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ObjimpError(f"{p}: malformed TOML: {str(e).splitlines()[0]}") from None


@dataclasses.dataclass(frozen=True)
class Common:
    experiment: str
    duration: float | None
    precision: str
    chunk: int
    move: dict[str, Any]
    gains: dict[str, Any]


def _common(raw: dict[str, Any], where: str) -> Common:
    from experiments import paper

    if "experiment" not in raw:
        raise ObjimpError(f"{where}: missing key 'experiment' (one of {', '.join(paper.EXPERIMENTS)})")
    name = raw["experiment"]
    if not isinstance(name, str):
        raise ObjimpError(f"{where}: experiment: expected a string, got {type(name).__name__}")
    paper.get(name)
    duration = raw.get("duration")
    if duration is not None:
        duration = _number(duration, f"{where}: duration", positive=True)
    precision = raw.get("precision", "float32")
    if precision not in PRECISIONS:
        raise ObjimpError(f"{where}: precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    chunk = _int(raw.get("chunk", 8), f"{where}: chunk")
    move = raw.get("move", {})
    if not isinstance(move, dict):
        raise ObjimpError(f"{where}: move: expected a table, got {type(move).__name__}")
    _check_keys(move, MOVE_KEYS, f"{where}: [move]")
    move = {k: _numeric_value(v, f"{where}: move.{k}") for k, v in move.items()}
    gains = raw.get("gains", {})
    if not isinstance(gains, dict):
        raise ObjimpError(f"{where}: gains: expected a table, got {type(gains).__name__}")
    _check_keys(gains, GAIN_KEYS, f"{where}: [gains]")
    gains = {k: _numeric_value(v, f"{where}: gains.{k}") for k, v in gains.items()}
    return Common(name, duration, precision, chunk, move, gains)


def experiment_of(c: Common):
    """The paper's experiment with the config's duration and trajectory overrides."""
    from experiments import paper

    exp = paper.get(c.experiment)
    changes: dict[str, Any] = {"move": {**exp.move, **c.move}, "gains": {**exp.gains, **c.gains}}
    if c.duration is not None:
        changes["duration"] = c.duration
    return dataclasses.replace(exp, **changes)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    common: Common
    combine: str
    axes: dict[str, tuple[Any, ...]]  # name -> values, in the config's order
    raw: dict[str, Any]

    def configurations(self) -> list[dict[str, Any]]:
        names = list(self.axes)
        if self.combine == "zip":
            rows = zip(*(self.axes[n] for n in names), strict=True)
        else:
            rows = itertools.product(*(self.axes[n] for n in names))
        return [dict(zip(names, r, strict=True)) for r in rows]


def _axis_values(v: Any, where: str) -> tuple[Any, ...]:
    if isinstance(v, dict):
        _check_keys(v, RANGE_KEYS, where)
        for k in RANGE_KEYS:
            if k not in v:
                raise ObjimpError(f"{where}: a range needs start, stop and num (missing {k!r})")
        num = _int(v["num"], f"{where}.num")
        start, stop = _number(v["start"], f"{where}.start"), _number(v["stop"], f"{where}.stop")
        return tuple(float(x) for x in np.linspace(start, stop, num))
    if not isinstance(v, list):
        raise ObjimpError(f"{where}: expected a list of values or a {{start, stop, num}} range, got {v!r}")
    if not v:
        raise ObjimpError(f"{where}: empty list: nothing to sweep")
    return tuple(_numeric_value(x, f"{where}[{i}]") for i, x in enumerate(v))


def parse_sweep(raw: dict[str, Any], where: str = "sweep config") -> SweepConfig:
    _check_keys(raw, SWEEP_KEYS, where)
    common = _common(raw, where)
    combine = raw.get("combine", "grid")
    if combine not in COMBINE:
        raise ObjimpError(f"{where}: combine: expected one of {', '.join(COMBINE)}, got {combine!r}")
    axes_raw = raw.get("axes")
    if not isinstance(axes_raw, dict) or not axes_raw:
        raise ObjimpError(f"{where}: [axes] is missing or empty: nothing to sweep")
    _check_keys(axes_raw, AXIS_KEYS, f"{where}: [axes]")
    axes = {k: _axis_values(v, f"{where}: axes.{k}") for k, v in axes_raw.items()}
    if combine == "zip" and len({len(v) for v in axes.values()}) > 1:
        lens = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise ObjimpError(f"{where}: combine = 'zip' needs axes of one length, got {lens}")
    for k in PLANT_KEYS:
        for i, x in enumerate(axes.get(k, ())):
            _number(x, f"{where}: axes.{k}[{i}]", positive=True)
    cfg = SweepConfig(common, combine, axes, raw)
    _validate_gains(cfg.common, [{k: v for k, v in c.items() if k in GAIN_KEYS} for c in cfg.configurations()], where)
    return cfg


def _validate_gains(common: Common, overrides: list[dict[str, Any]], where: str) -> None:
    """Build every configuration's gains once (on the CPU, in numpy-sized arrays), so that a
    non-positive or misshapen gain is refused before anything runs."""
    from experiments import paper
    from objimp_jax.plant import load_scene

    exp = experiment_of(common)
    scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    seen = set()
    for o in overrides:
        key = json.dumps(o, sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        try:
            paper.make_gains(exp, scene, **o)
        except ObjimpError as e:
            raise ObjimpError(f"{where}: {e}" + (f" (configuration {o})" if o else "")) from None


@dataclasses.dataclass(frozen=True)
class Dist:
    dist: str
    low: float
    high: float
    mean: float | None = None
    std: float | None = None


@dataclasses.dataclass(frozen=True)
class MonteCarloConfig:
    common: Common
    n_worlds: int
    seed: int
    uncertain: dict[str, Dist]
    raw: dict[str, Any]


def _dist(v: Any, where: str) -> Dist:
    if not isinstance(v, dict):
        raise ObjimpError(f"{where}: expected a table {{dist, low, high}}, got {v!r}")
    _check_keys(v, DIST_KEYS, where)
    kind = v.get("dist", "uniform")
    if kind not in ("uniform", "normal"):
        raise ObjimpError(f"{where}: dist: expected 'uniform' or 'normal', got {kind!r}")
    for k in ("low", "high"):
        if k not in v:
            raise ObjimpError(f"{where}: missing explicit bound {k!r}")
    low, high = _number(v["low"], f"{where}.low"), _number(v["high"], f"{where}.high")
    if high < low:
        raise ObjimpError(f"{where}: high ({high}) is below low ({low})")
    if kind == "normal":
        for k in ("mean", "std"):
            if k not in v:
                raise ObjimpError(f"{where}: a normal distribution needs {k!r}")
        mean = _number(v["mean"], f"{where}.mean")
        return Dist(kind, low, high, mean, _number(v["std"], f"{where}.std", nonneg=True))
    for k in ("mean", "std"):
        if k in v:
            raise ObjimpError(f"{where}: {k!r} is for dist = 'normal'")
    return Dist(kind, low, high)


def parse_montecarlo(raw: dict[str, Any], where: str = "montecarlo config") -> MonteCarloConfig:
    _check_keys(raw, MC_KEYS, where)
    common = _common(raw, where)
    if "n_worlds" not in raw:
        raise ObjimpError(f"{where}: missing key 'n_worlds'")
    n = _int(raw["n_worlds"], f"{where}: n_worlds")
    seed = _int(raw.get("seed", 0), f"{where}: seed", minimum=0)
    unc = raw.get("uncertain", {})
    if not isinstance(unc, dict):
        raise ObjimpError(f"{where}: uncertain: expected a table, got {type(unc).__name__}")
    _check_keys(unc, UNCERTAIN_KEYS, f"{where}: [uncertain]")
    dists = {k: _dist(v, f"{where}: uncertain.{k}") for k, v in unc.items()}
    for k in ("object_mass_scale", "model_mass_scale"):
        if k in dists and dists[k].low <= 0:
            raise ObjimpError(f"{where}: uncertain.{k}: low must be positive, got {dists[k].low}")
    for k in ("wrench_std", "q_std"):
        if k in dists and dists[k].low < 0:
            raise ObjimpError(f"{where}: uncertain.{k}: low must not be negative, got {dists[k].low}")
    _validate_gains(common, [{}], where)
    return MonteCarloConfig(common, n, seed, dists, raw)


def load_sweep(path: str | pathlib.Path) -> SweepConfig:
    return parse_sweep(load_toml(path), where=str(path))


def load_montecarlo(path: str | pathlib.Path) -> MonteCarloConfig:
    return parse_montecarlo(load_toml(path), where=str(path))


def fingerprint(raw: dict[str, Any]) -> str:
    """A stable hash of a parsed config (what a resumed run must match)."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]
