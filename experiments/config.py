"""Sweep and Monte Carlo configs: TOML loading and validation at the boundary.

Every mistake in a config (malformed TOML, an unknown key, a wrong type, a non-positive
gain, an empty grid or range, a missing or bad ``gains_file``) raises a one-line
:class:`~objimp_jax.errors.ObjimpError` before anything runs; an unknown key is named
with the closest valid key.

Sweep config::

    experiment = "fig4"          # one of experiments.paper.EXPERIMENTS
    duration = 0.5               # s, optional override of the experiment's duration
    precision = "float64"        # the default; or "float32" (faster on a GPU, noisier: see below)
    solver = "newton1"           # optional: MJX's constraint-solver setting (objimp_jax.solvers;
                                 # default: the experiment's own, chosen by the solver check)
    chunk = 4                    # optional: at most this many worlds per batched rollout (the
                                 # last chunk is padded); default: what fills the device
                                 # (objimp_jax.experiments.batched.chunk_size)
    combine = "grid"             # "grid" (cartesian product) or "zip"
    object_every = 22            # optional: object-module period, physics steps
    arm_every = 17               # optional: arm-module period, physics steps
    object_lag = 1               # optional: 1 delays the object module's output to the arms
                                 # by one more arm window (its board's 2.2 ms of computation;
                                 # MJX only, objimp_jax.mjx_loop), 0 the default
    gains_file = "tuned.toml"    # optional: its [gains] table is the base gains (path
                                 # relative to this file), this file's [gains] override it
    [move]                       # optional overrides of the experiment's trajectory
    dp = [0.0, 0.0, -0.03]
    [gains]                      # optional overrides of the experiment's gains
    int_kp = 0.2
    variant = "..."              # a string gain key of objimp_jax.params.make_gains
    [axes]                       # what is swept: a list of values or {start, stop, num}
    kv = [10.0, 20.0]
    kp = [[1000.0, 1600.0], [1500.0, 1600.0]]
    object_mass_scale = {start = 0.8, stop = 1.2, num = 3}
    T = [0.2, 0.3]               # s, the move's duration
    arm_every = [17, 11]         # physics steps

Axes: every gain (``variant`` takes strings), ``object_mass_scale`` (the true object's
mass and inertia as a factor on the scene's), and the static ones — ``object_every``,
``arm_every`` (physics steps), ``duration`` (s, simulated) and ``T`` (s, the move). The
static ones (and ``variant``) change the compiled rollout or the task it shares: the
configurations are grouped by them, one batched rollout per group (groups with the same
periods and horizon share one compilation).

Monte Carlo config: the same top-level keys (without ``combine`` and ``axes``), plus
``n_worlds``, ``seed`` and an ``[uncertain]`` table of distributions, each
``{dist = "uniform", low, high}`` or ``{dist = "normal", mean, std, low, high}`` (the
normal one clipped to its explicit bounds). A quantity with several components draws each
independently; each bound and moment is one number for all of them, or a list with one
value per entry of the quantity's last axis (``link_mass_scale``: one per link, the same
for every arm; ``object_com``: one per axis). World ``w`` draws from
``fold_in(PRNGKey(seed), w)``, each quantity from its own stream, so a world's draws do not
depend on ``n_worlds``, the chunk size or which other quantities are uncertain.

Uncertain quantities (:data:`UNCERTAIN_KEYS`); "plant" ones make the simulated plant
differ from the controller's nominal models, which stay the scene's:

    object_mass_scale   plant: factor on the object's mass and inertia (> 0)
    model_mass_scale    controller: factor on its nominal object mass and inertia (> 0)
    wrench_std          N, white noise on every wrist force reading (torques: a tenth of it)
    wrench_bias         N, bound of a constant per-sensor force bias (torques: a tenth), (k, 3)
    q_std               rad, white noise on the joint encoders
    object_com          plant: m, the object's centre of mass moved, object frame, (3,)
    grasp_pos           plant: m, each grasp point moved on the object, object frame, (k, 3)
    grasp_rot           plant: rad, each rigid grasp turned (rotation vector, object frame), (k, 3)
    link_mass_scale     plant: factor on each arm link's mass and inertia (> 0), (k, n)
    damping_scale       plant: factor on each arm joint's viscous damping (>= 0), (k, n)
    frictionloss_scale  plant: factor on each arm joint's Coulomb friction (>= 0), (k, n);
                        no effect where the scene's is zero (fig4, fig5 run without it)
    control_delay       physics steps (rounded, >= 0): each arm tick's torques reach the
                        motors this many steps late (the previous ones held meanwhile)
    period_jitter       physics steps (rounded, >= 0): amplitude J of a per-window jitter of
                        that instant, uniform over the integers -J..J; delay + jitter is
                        clipped to 0..arm_every-1
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import itertools
import json
import math
import pathlib
import tomllib
from typing import Any

import numpy as np

from objimp_jax.errors import ObjimpError
from objimp_jax.solvers import check_solver

# Gains that can be swept or set (keyword arguments of objimp_jax.params.make_gains);
# STRING_GAIN_KEYS take strings, the others numbers or lists of numbers.
STRING_GAIN_KEYS = ("variant",)
GAIN_KEYS = (
    "kp", "kv", "ideal_mass", "ideal_inertia", "q_weights", "int_kp", "int_ki", "int_limit",
    "null_damping", "dls_lambda", "sigma_threshold", "fext_filter_tau", "posture_kp", "posture_kv",
    *STRING_GAIN_KEYS,
)  # fmt: skip
# Plant parameters that can be swept: the true object's mass and inertia, as a factor on
# the scene's (the controller keeps its nominal model).
PLANT_KEYS = ("object_mass_scale",)
# Axes that change the compiled rollout's shape or the task every world of it shares:
# control periods (physics steps), the simulated duration and the move's duration (s).
PERIOD_KEYS = ("object_every", "arm_every")
STATIC_KEYS = (*PERIOD_KEYS, "duration", "T")
AXIS_KEYS = GAIN_KEYS + PLANT_KEYS + STATIC_KEYS
MOVE_KEYS = ("dp", "angle", "t0", "T", "force", "detect_force", "ramp", "push", "push_ramp",
             "slide_dir", "slide_distance", "slide_delay", "slide_T")  # fmt: skip
# gains_file_table: the gains_file's [gains] as loaded; written into the stored config so
# that a stored config (worst_*.json) replays without the file.
GAINS_FILE_TABLE = "gains_file_table"
COMMON_KEYS = ("experiment", "duration", "precision", "solver", "chunk", "move", "gains", *PERIOD_KEYS, "object_lag",
               "gains_file", GAINS_FILE_TABLE)  # fmt: skip
SWEEP_KEYS = (*COMMON_KEYS, "combine", "axes")
MC_KEYS = (*COMMON_KEYS, "n_worlds", "seed", "uncertain")
# Uncertain quantities of a Monte Carlo world (module docstring). New ones go at the end:
# a quantity's position is its random stream.
UNCERTAIN_KEYS = (
    "object_mass_scale", "model_mass_scale", "wrench_std", "wrench_bias", "q_std",
    "object_com", "grasp_pos", "grasp_rot", "link_mass_scale", "damping_scale", "frictionloss_scale",
    "control_delay", "period_jitter",
)  # fmt: skip
# Shapes of the per-world draws ("k": one row per arm; "n": one column per joint of an arm).
UNCERTAIN_SHAPES: dict[str, tuple[Any, ...]] = {
    "wrench_bias": ("k", 3), "object_com": (3,), "grasp_pos": ("k", 3), "grasp_rot": ("k", 3),
    "link_mass_scale": ("k", "n"), "damping_scale": ("k", "n"), "frictionloss_scale": ("k", "n"),
}  # fmt: skip
POSITIVE_UNCERTAIN = ("object_mass_scale", "model_mass_scale", "link_mass_scale")
NONNEG_UNCERTAIN = ("wrench_std", "q_std", "damping_scale", "frictionloss_scale", "control_delay", "period_jitter")
LATENCY_KEYS = ("control_delay", "period_jitter")
DIST_KEYS = ("dist", "low", "high", "mean", "std")
RANGE_KEYS = ("start", "stop", "num")
PRECISIONS = ("float32", "float64")
# float64 unless a config asks for float32: in float32 the grasps' stiff welds turn the
# rounding of positions into noise on every wrist reading that moves the internal-force
# peaks, and with them pass flags (BENCHMARKS.md, "Precision").
DEFAULT_PRECISION = "float64"
COMBINE = ("grid", "zip")


def _unknown(key: str, valid: tuple[str, ...], where: str) -> ObjimpError:
    close = difflib.get_close_matches(key, valid, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else f"; valid keys: {', '.join(valid)}"
    return ObjimpError(f"{where}: unknown key {key!r}{hint}")


def check_keys(table: dict[str, Any], valid: tuple[str, ...], where: str) -> None:
    for k in table:
        if k not in valid:
            raise _unknown(k, valid, where)


def number(v: Any, where: str, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ObjimpError(f"{where}: expected a number, got {type(v).__name__} {v!r}")
    if not np.isfinite(v):
        raise ObjimpError(f"{where}: must be finite, got {v!r}")
    if positive and not v > 0:
        raise ObjimpError(f"{where}: must be positive, got {v!r}")
    if nonneg and not v >= 0:
        raise ObjimpError(f"{where}: must not be negative, got {v!r}")
    return float(v)


def integer(v: Any, where: str, minimum: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ObjimpError(f"{where}: expected an integer, got {type(v).__name__} {v!r}")
    if v < minimum:
        raise ObjimpError(f"{where}: must be at least {minimum}, got {v}")
    return v


def numeric_value(v: Any, where: str) -> Any:
    """A number or a (nested) list of numbers, as given (tuples for lists)."""
    if isinstance(v, list):
        if not v:
            raise ObjimpError(f"{where}: empty list")
        return tuple(numeric_value(x, f"{where}[{i}]") for i, x in enumerate(v))
    return number(v, where)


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
    chunk: int | None  # upper bound on worlds per batched rollout (None: the device's default)
    move: dict[str, Any]
    gains: dict[str, Any]  # the gains_file's [gains], then the config's own on top
    object_every: int | None = None
    object_lag: int = 0
    arm_every: int | None = None
    gains_file: str | None = None
    solver: str | None = None  # None: the experiment's own


def _gain_value(k: str, v: Any, where: str) -> Any:
    if k in STRING_GAIN_KEYS:
        if not isinstance(v, str):
            raise ObjimpError(f"{where}: expected a string, got {type(v).__name__} {v!r}")
        return v
    return numeric_value(v, where)


def gains_table(table: Any, where: str) -> dict[str, Any]:
    """A ``[gains]`` table checked for keys and types: keyword arguments of
    :func:`objimp_jax.params.make_gains` (numbers, tuples of numbers, ``variant`` a string)."""
    if not isinstance(table, dict):
        raise ObjimpError(f"{where}: expected a table, got {type(table).__name__}")
    check_keys(table, GAIN_KEYS, where)
    return {k: _gain_value(k, v, f"{where}.{k}") for k, v in table.items()}


# Top-level keys of a gains file (``tuned_gains.toml`` of ``objimp tune``).
GAINS_FILE_KEYS = ("experiment", "gains")


def load_gains_file(path: str | pathlib.Path) -> dict[str, Any]:
    """The ``[gains]`` table of a gains file (as ``objimp tune`` writes ``tuned_gains.toml``):
    keyword arguments of :func:`objimp_jax.params.make_gains`.

    The values are checked for type here; their ranges when the gains are built. A missing
    table, an unknown key or a value of the wrong type is a one-line error naming the file.
    """
    where = str(path)
    raw = load_toml(path)
    g = raw.get("gains")
    try:
        check_keys(raw, GAINS_FILE_KEYS, where)
    except ObjimpError as e:
        if g is None:
            raise ObjimpError(f"{where}: has no [gains] table ({str(e).removeprefix(where + ': ')})") from None
        raise
    if not isinstance(g, dict) or not g:
        raise ObjimpError(f"{where}: has no [gains] table of make_gains keyword arguments")
    return gains_table(g, f"{where}: [gains]")


def _gains_file(raw: dict[str, Any], where: str, base: pathlib.Path) -> tuple[str | None, dict[str, Any]]:
    """The base gains of ``gains_file`` (:func:`load_gains_file`), or the copy a stored
    config carries in ``gains_file_table``."""
    name = raw.get("gains_file")
    if name is None:
        if GAINS_FILE_TABLE in raw:
            raise ObjimpError(f"{where}: {GAINS_FILE_TABLE!r} is written with 'gains_file'; set gains_file instead")
        return None, {}
    if not isinstance(name, str):
        raise ObjimpError(f"{where}: gains_file: expected a path string, got {type(name).__name__}")
    if GAINS_FILE_TABLE in raw:
        return name, gains_table(raw[GAINS_FILE_TABLE], f"{where}: {GAINS_FILE_TABLE}")
    path = pathlib.Path(name)
    path = path if path.is_absolute() else base / path
    if not path.is_file():
        raise ObjimpError(f"{where}: gains_file {name!r}: no such file ({path})")
    return name, load_gains_file(path)


def _common(raw: dict[str, Any], where: str, base: pathlib.Path | None = None) -> Common:
    from objimp_jax.experiments import paper

    if "experiment" not in raw:
        raise ObjimpError(f"{where}: missing key 'experiment' (one of {', '.join(paper.EXPERIMENTS)})")
    name = raw["experiment"]
    if not isinstance(name, str):
        raise ObjimpError(f"{where}: experiment: expected a string, got {type(name).__name__}")
    paper.get(name)
    duration = raw.get("duration")
    if duration is not None:
        duration = number(duration, f"{where}: duration", positive=True)
    precision = raw.get("precision", DEFAULT_PRECISION)
    if precision not in PRECISIONS:
        raise ObjimpError(f"{where}: precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
    chunk = integer(raw["chunk"], f"{where}: chunk") if "chunk" in raw else None
    move = raw.get("move", {})
    if not isinstance(move, dict):
        raise ObjimpError(f"{where}: move: expected a table, got {type(move).__name__}")
    check_keys(move, MOVE_KEYS, f"{where}: [move]")
    move = {k: numeric_value(v, f"{where}: move.{k}") for k, v in move.items()}
    gains_file, base_gains = _gains_file(raw, where, pathlib.Path(".") if base is None else base)
    own = raw.get("gains", {})
    if not isinstance(own, dict):
        raise ObjimpError(f"{where}: gains: expected a table, got {type(own).__name__}")
    check_keys(own, GAIN_KEYS, f"{where}: [gains]")
    gains = {**base_gains, **{k: _gain_value(k, v, f"{where}: gains.{k}") for k, v in own.items()}}
    periods = {k: integer(raw[k], f"{where}: {k}") if k in raw else None for k in PERIOD_KEYS}
    lag = integer(raw.get("object_lag", 0), f"{where}: object_lag", minimum=0)
    if lag > 1:
        raise ObjimpError(f"{where}: object_lag: 0 or 1 arm windows, got {lag}")
    periods["object_lag"] = lag
    solver = check_solver(raw["solver"], f"{where}: solver") if "solver" in raw else None
    c = Common(name, duration, precision, chunk, move, gains, gains_file=gains_file, solver=solver, **periods)
    timing_of(c, {}, where)
    return c


def timing_of(c: Common, overrides: dict[str, Any], where: str = "config"):
    """The module periods of ``c`` (the experiment's unless set), with a configuration's
    ``object_every`` / ``arm_every`` on top."""
    from objimp_jax.experiments import paper

    t = paper.timing_for(paper.get(c.experiment))
    obj = overrides.get("object_every", c.object_every or t.object_every)
    arm = overrides.get("arm_every", c.arm_every or t.arm_every)
    if obj < arm:
        raise ObjimpError(f"{where}: object_every ({obj}) must not be shorter than arm_every ({arm})")
    return dataclasses.replace(t, object_every=int(obj), arm_every=int(arm), object_lag=c.object_lag)


def experiment_of(c: Common, overrides: dict[str, Any] | None = None):
    """The paper's experiment with the config's duration and trajectory overrides, and a
    configuration's ``duration`` / ``T`` on top. A contact experiment's commanded force,
    if overridden, is the force its bounds judge (``bounds.force_cmd``)."""
    from objimp_jax.experiments import paper

    o = overrides or {}
    exp = paper.get(c.experiment)
    move = {**exp.move, **c.move, **({"T": o["T"]} if "T" in o else {})}
    changes: dict[str, Any] = {"move": move, "gains": {**exp.gains, **c.gains}}
    if c.solver is not None:
        changes["solver"] = c.solver
    if c.duration is not None:
        changes["duration"] = c.duration
    if "duration" in o:
        changes["duration"] = o["duration"]
    return paper.force_judged(dataclasses.replace(exp, **changes))


def solver_caveat(c: Common) -> str | None:
    """One line for a config whose solver setting is not its experiment's own (the solver
    check's choice, :data:`objimp_jax.experiments.paper.SOLVER_SETTINGS`), else ``None``:
    the results then hold for the config's plant, which the check did not find to agree
    with MJX's default solver on that experiment."""
    from objimp_jax.experiments import paper

    own = paper.get(c.experiment).solver
    if c.solver is None or c.solver == own:
        return None
    return (f"note: solver {c.solver!r} is not {c.experiment}'s own ({own!r}, the solver check's choice); "
            f"the results hold for {c.solver!r}")  # fmt: skip


def static_signature(config: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    """What of one configuration its batched rollout cannot vary per world: the static
    axes and ``variant`` (which may change the gains' structure)."""
    return tuple((k, config[k]) for k in (*STATIC_KEYS, *STRING_GAIN_KEYS) if k in config)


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


def _axis_values(v: Any, where: str, name: str = "") -> tuple[Any, ...]:
    if name in STRING_GAIN_KEYS:
        if not isinstance(v, list) or not v:
            raise ObjimpError(f"{where}: expected a non-empty list of strings, got {v!r}")
        return tuple(_gain_value(name, x, f"{where}[{i}]") for i, x in enumerate(v))
    if name in PERIOD_KEYS:
        if not isinstance(v, list) or not v:
            raise ObjimpError(f"{where}: expected a non-empty list of integers (physics steps), got {v!r}")
        return tuple(integer(x, f"{where}[{i}]") for i, x in enumerate(v))
    if isinstance(v, dict):
        check_keys(v, RANGE_KEYS, where)
        for k in RANGE_KEYS:
            if k not in v:
                raise ObjimpError(f"{where}: a range needs start, stop and num (missing {k!r})")
        num = integer(v["num"], f"{where}.num")
        start, stop = number(v["start"], f"{where}.start"), number(v["stop"], f"{where}.stop")
        return tuple(float(x) for x in np.linspace(start, stop, num))
    if not isinstance(v, list):
        raise ObjimpError(f"{where}: expected a list of values or a {{start, stop, num}} range, got {v!r}")
    if not v:
        raise ObjimpError(f"{where}: empty list: nothing to sweep")
    return tuple(numeric_value(x, f"{where}[{i}]") for i, x in enumerate(v))


def parse_sweep(raw: dict[str, Any], where: str = "sweep config", base: pathlib.Path | None = None) -> SweepConfig:
    """Validate a parsed sweep config; ``base`` is the folder ``gains_file`` is relative to."""
    check_keys(raw, SWEEP_KEYS, where)
    common = _common(raw, where, base)
    combine = raw.get("combine", "grid")
    if combine not in COMBINE:
        raise ObjimpError(f"{where}: combine: expected one of {', '.join(COMBINE)}, got {combine!r}")
    axes_raw = raw.get("axes")
    if not isinstance(axes_raw, dict) or not axes_raw:
        raise ObjimpError(f"{where}: [axes] is missing or empty: nothing to sweep")
    check_keys(axes_raw, AXIS_KEYS, f"{where}: [axes]")
    axes = {k: _axis_values(v, f"{where}: axes.{k}", k) for k, v in axes_raw.items()}
    if combine == "zip" and len({len(v) for v in axes.values()}) > 1:
        lens = ", ".join(f"{k}: {len(v)}" for k, v in axes.items())
        raise ObjimpError(f"{where}: combine = 'zip' needs axes of one length, got {lens}")
    for k in (*PLANT_KEYS, "duration", "T"):
        for i, x in enumerate(axes.get(k, ())):
            number(x, f"{where}: axes.{k}[{i}]", positive=True)
    if common.gains_file is not None and GAINS_FILE_TABLE not in raw:
        raw = {**raw, GAINS_FILE_TABLE: {k: list(v) if isinstance(v, tuple) else v for k, v in common.gains.items()
                                         if k not in raw.get("gains", {})}}  # fmt: skip
    cfg = SweepConfig(common, combine, axes, raw)
    from objimp_jax.experiments.batched import check_worlds

    n_rows = len(next(iter(axes.values()))) if combine == "zip" else math.prod(len(v) for v in axes.values())
    check_worlds(n_rows, f"configurations of {where}")  # before the grid is built
    configs = cfg.configurations()
    for c in {static_signature(c) for c in configs}:
        sig = dict(c)
        timing = timing_of(common, sig, where)
        exp = experiment_of(common, sig)
        if exp.duration < timing.arm_every * _scene_dt(exp):
            raise ObjimpError(f"{where}: duration {exp.duration} s is shorter than one arm period")
    _validate_gains(cfg.common, [{k: v for k, v in c.items() if k in GAIN_KEYS} for c in configs], where)
    return cfg


def _scene_dt(exp) -> float:
    from objimp_jax.plant import load_scene

    return load_scene(exp.scene, coulomb_scale=exp.coulomb_scale).dt


def _validate_gains(common: Common, overrides: list[dict[str, Any]], where: str) -> Any:
    """Build every configuration's gains once (on the CPU, in numpy-sized arrays), so that a
    non-positive or misshapen gain is refused before anything runs; returns the scene."""
    from objimp_jax.experiments import paper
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
        except (ObjimpError, TypeError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ObjimpError(f"{where}: gains: {msg}" + (f" (configuration {o})" if o else "")) from None
    return scene


def _check_joint_counts(dists: dict[str, Dist], scene: Any, where: str) -> None:
    """Per-joint bounds (shape ``("k", "n")``) with one value per joint of the scene's arms."""
    n = scene.n_joints
    for name, d in dists.items():
        if "n" not in UNCERTAIN_SHAPES.get(name, ()):
            continue
        for b in ("low", "high", "mean", "std"):
            v = getattr(d, b)
            if isinstance(v, tuple) and len(v) != n:
                per = f"one per joint of {scene.name}'s arms"
                raise ObjimpError(f"{where}: uncertain.{name}.{b}: expected {n} values ({per}), got {len(v)}")


@dataclasses.dataclass(frozen=True)
class Dist:
    """One uncertain quantity's distribution. Each bound and moment is a number, or (for a
    quantity with components) a tuple with one value per entry of its last axis (e.g. one
    per arm link), broadcast over the other axes."""

    dist: str
    low: float | tuple[float, ...]
    high: float | tuple[float, ...]
    mean: float | tuple[float, ...] | None = None
    std: float | tuple[float, ...] | None = None

    def array(self, name: str) -> np.ndarray:
        """A bound or moment as an array that broadcasts against the draws' shape."""
        return np.asarray(getattr(self, name), float)


@dataclasses.dataclass(frozen=True)
class MonteCarloConfig:
    common: Common
    n_worlds: int
    seed: int
    uncertain: dict[str, Dist]
    raw: dict[str, Any]


def _bound(v: Any, where: str, size: int | str | None, nonneg: bool = False) -> float | tuple[float, ...]:
    """A number, or a list of ``size`` numbers (one per entry of the quantity's last axis;
    ``"n"``: one per joint, any length here, held to the scene's joint count by
    :func:`_check_joint_counts` once the scene is known)."""
    if not isinstance(v, list):
        return number(v, where, nonneg=nonneg)
    if size is None:
        raise ObjimpError(f"{where}: a list of values is for a quantity with components; this one is a number")
    if size != "n" and len(v) != size:
        raise ObjimpError(f"{where}: expected {size} values (one per entry of its last axis), got {len(v)}")
    return tuple(number(x, f"{where}[{i}]", nonneg=nonneg) for i, x in enumerate(v))


def _dist(v: Any, where: str, size: int | str | None = None) -> Dist:
    if not isinstance(v, dict):
        raise ObjimpError(f"{where}: expected a table {{dist, low, high}}, got {v!r}")
    check_keys(v, DIST_KEYS, where)
    kind = v.get("dist", "uniform")
    if kind not in ("uniform", "normal"):
        raise ObjimpError(f"{where}: dist: expected 'uniform' or 'normal', got {kind!r}")
    for k in ("low", "high"):
        if k not in v:
            raise ObjimpError(f"{where}: missing explicit bound {k!r}")
    low, high = _bound(v["low"], f"{where}.low", size), _bound(v["high"], f"{where}.high", size)
    if np.any(np.asarray(high) < np.asarray(low)):
        raise ObjimpError(f"{where}: high ({high}) is below low ({low})")
    if kind == "normal":
        for k in ("mean", "std"):
            if k not in v:
                raise ObjimpError(f"{where}: a normal distribution needs {k!r}")
        mean = _bound(v["mean"], f"{where}.mean", size)
        return Dist(kind, low, high, mean, _bound(v["std"], f"{where}.std", size, nonneg=True))
    for k in ("mean", "std"):
        if k in v:
            raise ObjimpError(f"{where}: {k!r} is for dist = 'normal'")
    return Dist(kind, low, high)


def _last_axis(name: str) -> int | str | None:
    """The length of an uncertain quantity's last axis (``"n"``: one per joint; None: a
    number, or one per arm)."""
    shape = UNCERTAIN_SHAPES.get(name, ())
    return shape[-1] if shape and shape[-1] != "k" else None


def parse_montecarlo(
    raw: dict[str, Any], where: str = "montecarlo config", base: pathlib.Path | None = None
) -> MonteCarloConfig:
    """Validate a parsed Monte Carlo config; ``base`` is the folder ``gains_file`` is relative to."""
    check_keys(raw, MC_KEYS, where)
    common = _common(raw, where, base)
    if "n_worlds" not in raw:
        raise ObjimpError(f"{where}: missing key 'n_worlds'")
    n = integer(raw["n_worlds"], f"{where}: n_worlds")
    from objimp_jax.experiments.batched import check_worlds

    check_worlds(n, f"worlds of {where}")
    seed = integer(raw.get("seed", 0), f"{where}: seed", minimum=0)
    unc = raw.get("uncertain", {})
    if not isinstance(unc, dict):
        raise ObjimpError(f"{where}: uncertain: expected a table, got {type(unc).__name__}")
    check_keys(unc, UNCERTAIN_KEYS, f"{where}: [uncertain]")
    dists = {k: _dist(v, f"{where}: uncertain.{k}", _last_axis(k)) for k, v in unc.items()}
    for k in POSITIVE_UNCERTAIN:
        if k in dists and np.any(dists[k].array("low") <= 0):
            raise ObjimpError(f"{where}: uncertain.{k}: low must be positive, got {dists[k].low}")
    for k in NONNEG_UNCERTAIN:
        if k in dists and np.any(dists[k].array("low") < 0):
            raise ObjimpError(f"{where}: uncertain.{k}: low must not be negative, got {dists[k].low}")
    _check_joint_counts(dists, _validate_gains(common, [{}], where), where)
    if common.gains_file is not None and GAINS_FILE_TABLE not in raw:
        table = {k: list(v) if isinstance(v, tuple) else v for k, v in common.gains.items()
                 if k not in raw.get("gains", {})}  # fmt: skip
        raw = {**raw, GAINS_FILE_TABLE: table}
    return MonteCarloConfig(common, n, seed, dists, raw)


def load_sweep(path: str | pathlib.Path) -> SweepConfig:
    return parse_sweep(load_toml(path), where=str(path), base=pathlib.Path(path).parent)


def load_montecarlo(path: str | pathlib.Path) -> MonteCarloConfig:
    return parse_montecarlo(load_toml(path), where=str(path), base=pathlib.Path(path).parent)


def fingerprint(raw: dict[str, Any]) -> str:
    """A stable hash of a parsed config (what a resumed run must match)."""
    return hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]
