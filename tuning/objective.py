"""A smooth surrogate of the paper's bounds, from one world's rollout records, and its
robust aggregate over worlds.

Per world, every bounded quantity is normalised by its bound and stacked over time
(arm ticks), axes and arms, one group per bound (:func:`bound_terms`):

* free motion (figure 4): ``pos_err`` ``|p − p_cmd| / 1 mm`` (3 axes), ``int_force``
  ``/ 1 N`` and ``int_moment`` ``/ 1 N·m`` (3 axes, every arm), over the whole run;
* contact (figure 5): ``contact_force`` ``| |F_z| − 10 N | / 0.5 N`` from 1 s after the first
  contact on (the window's start is held constant for the gradient), and ``int_force``
  ``/ 1 N`` over the whole run, the impact on the scale included (as
  :func:`objimp_jax.metrics.contact_metrics` reads it);
* either kind, where the bounds judge a redundant arm's self-motion
  (``Bounds.self_motion_speed``, ``posture_err``): ``self_motion``, the recorded speed and
  posture error (``Record.self_motion``, every arm) over their bounds.

(The paper's bounds; an experiment with bounds of its own, ``ObjectiveSpec.bounds``, is
normalised by those.)

The bounds hold when the largest of these is below 1 (``metrics.overall_pass``). A
bound's *peak* is the log-sum-exp soft maximum of its terms at temperature ``τ``::

    smax_τ(x) = τ · log Σ_i exp(x_i / τ),   max(x) ≤ smax_τ(x) ≤ max(x) + τ · log N,

a smooth upper bound that tends to the true peak as ``τ → 0``; its *margin* is
``1 − peak``. Magnitudes use ``√(x² + ε²)`` (ε = 1e-6 of a bound), smooth at zero.

Two forms of the per-world objective ``J_w`` (:data:`FORMS`):

* ``"peak"``: the soft maximum over *all* terms of every bound (the first tuner's form).
  Once the worst bound is met it is set by a single instant of a single bound (in figure 4
  a noise-driven internal-force spike), whose gradient with respect to the gains is small
  and changes sign from one iteration to the next: the descent stalls.
* ``"margin"``: margin-seeking. Every bound ``b`` that keeps less than the target margin
  ``μ`` pays its shortfall, softened by a softplus of width ``β``::

      J_w = Σ_b β · softplus((peak_b − (1 − μ)) / β),

  about ``Σ_b max(0, μ − margin_b)``. Every bound short of its margin keeps a gradient (the
  position bound is not dropped once the internal force is the worst), a world well inside
  every bound costs nearly nothing, and the objective is 0 only where every bound of every
  world keeps ``μ`` of it. ``J_w ≤ len(bounds) · μ`` (plus softplus terms of ``β log 2``
  each) is a world whose bounds all hold.

An optional effort term ``w · mean(τ_joint²)`` (N²·m²) is added to either form.

A world that diverged (``Rollout.diverged``) or whose value is not finite gets
:data:`PENALTY` and no gradient. Over worlds, :func:`robust` takes the mean or
``CVaR_α``, the mean of the worst ``⌈(1 − α) W⌉`` worlds (with weights, so that its
gradient is the same weighted sum of per-world gradients).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax import metrics
from objimp_jax.records import Record, Rollout

PENALTY = 1.0e3  # the objective of a diverged world (normalised units: 1000 × a bound)
_EPS = 1.0e-6
ROBUST = ("mean", "cvar")
FORMS = ("peak", "margin")
# The bounds of each kind of experiment, in the order of bound_terms (then ``self_motion``
# where the bounds judge it: bound_names).
BOUNDS = {"free": ("pos_err", "int_force", "int_moment"), "contact": ("contact_force", "int_force")}


def bound_names(kind: str, bounds: metrics.Bounds = metrics.PAPER_BOUNDS) -> tuple[str, ...]:
    """The bounds :func:`bound_terms` returns for an experiment of ``kind`` under ``bounds``, in order."""
    return BOUNDS[kind] + (("self_motion",) if bounds.judges_self_motion else ())


@dataclasses.dataclass(frozen=True)
class ObjectiveSpec:
    """Static settings of the objective.

    Attributes:
      kind: ``"free"`` or ``"contact"``.
      temperature: ``τ`` of the soft maximum, in units of a bound (> 0).
      effort_weight: weight of ``mean(τ_joint²)`` (≥ 0; 0: no effort term).
      robust: ``"mean"`` or ``"cvar"``, the aggregate over worlds.
      cvar_alpha: ``α`` of ``CVaR_α`` in [0, 1): the mean of the worst ``1 − α`` of worlds.
      form: ``"peak"`` or ``"margin"`` (module docstring).
      target_margin: ``μ`` of the margin form, in bounds (0 < μ < 1).
      softness: ``β`` of the margin form's softplus, in bounds (> 0).
      bounds: the experiment's bounds (:class:`objimp_jax.metrics.Bounds`), the units.
    """

    kind: str = "free"
    temperature: float = 0.02
    effort_weight: float = 0.0
    robust: str = "cvar"
    cvar_alpha: float = 0.75
    form: str = "peak"
    target_margin: float = 0.3
    softness: float = 0.05
    bounds: metrics.Bounds = metrics.PAPER_BOUNDS


def soft_max(x: Array, temperature: float | Array) -> Array:
    """``τ · logsumexp(x / τ)`` over all entries of ``x``: a smooth upper bound on ``max(x)``."""
    x = x.reshape(-1)
    return temperature * jax.nn.logsumexp(x / temperature)


def _smooth_abs(x: Array) -> Array:
    return jnp.sqrt(x * x + _EPS * _EPS)


def margin_shortfalls(peaks: Array, target_margin: float, softness: float) -> Array:
    """(B,) each bound's ``β · softplus((peak_b − (1 − μ)) / β)`` for bound peaks ``peaks``
    (B,) (in bounds): about the shortfall of its margin ``1 − peak_b`` from ``μ``, smooth,
    with a gradient of about 1 while the bound is short."""
    beta = jnp.asarray(softness, peaks.dtype)
    return beta * jax.nn.softplus((peaks - (1.0 - target_margin)) / beta)


def margin_shortfall(peaks: Array, target_margin: float, softness: float) -> Array:
    """The margin form's ``Σ_b`` of :func:`margin_shortfalls`: about the total shortfall of the
    margins from ``μ``."""
    return jnp.sum(margin_shortfalls(peaks, target_margin, softness))


def bound_terms(kind: str, rec: Record, bounds: metrics.Bounds = metrics.PAPER_BOUNDS) -> dict[str, Array]:
    """Every bounded quantity of one world over its bound (``bounds``), flattened (≥ 0), one
    entry per bound of :func:`bound_names` (module docstring)."""
    b = bounds
    f_int = metrics.internal_series(rec)
    force = (_smooth_abs(f_int[..., :3]) / b.int_force).reshape(-1)
    own = {"self_motion": _self_motion_terms(rec, b)} if b.judges_self_motion else {}
    if kind == "free":
        pos = _smooth_abs(rec.obj_pos - rec.obj_pos_cmd) / b.pos_err
        moment = _smooth_abs(f_int[..., 3:]) / b.int_moment
        return {"pos_err": pos.reshape(-1), "int_force": force, "int_moment": moment.reshape(-1), **own}
    touching = rec.scale > b.contact_threshold
    t_first = jax.lax.stop_gradient(jnp.min(jnp.where(touching, rec.t, jnp.inf)))
    window = rec.t >= t_first + b.settle_after_contact
    f_err = _smooth_abs(_smooth_abs(rec.env_wrench_w[:, 2]) - b.force_cmd) / b.force_tol
    f_err = jnp.where(window, f_err, 0.0)
    # No contact at all: the force error is the whole command, a large but finite value.
    none = ~jnp.isfinite(t_first)
    f_err = jnp.where(none, b.force_cmd / b.force_tol, f_err)
    return {"contact_force": f_err, "int_force": force, **own}


def _self_motion_terms(rec: Record, b: metrics.Bounds) -> Array:
    """The recorded self-motion speed and posture error (T, k) over their bounds, those
    ``b`` sets, flattened (already ≥ 0: norms)."""
    parts = [
        rec.self_motion[..., i].reshape(-1) / bound for i, bound in enumerate(b.self_motion_limits) if bound is not None
    ]
    return jnp.concatenate(parts)


def world_components(spec: ObjectiveSpec, out: Rollout) -> tuple[Array, dict[str, Array]]:
    """The surrogate of one world as a sum of non-negative components, and its parts.

    Returns:
      ``c`` (K,) with ``J = Σ c``: for the margin form each bound's shortfall (in the order
      of :func:`bound_names`), for the peak form the soft maximum, then the effort term (K = B + 1
      or 2); a diverged or non-finite world is ``(PENALTY, 0, …)``. The least-squares tuner
      takes ``√c`` as its residuals (:mod:`objimp_jax.tuning.lstsq`). ``parts``: ``peak``
      (the true normalised peak, ``max`` of all terms), ``soft_peak`` (their soft maximum),
      ``bound_peaks`` (B,) (each bound's soft peak) and ``effort`` (``mean(τ_joint²)``).
    """
    groups = bound_terms(spec.kind, out.records, spec.bounds)
    terms = jnp.concatenate(list(groups.values()))
    tau = jnp.asarray(spec.temperature, terms.dtype)
    soft = soft_max(terms, tau)
    peaks = jnp.stack([soft_max(v, tau) for v in groups.values()])
    if spec.form == "margin":
        head = margin_shortfalls(peaks, spec.target_margin, spec.softness)
    else:
        head = soft[None]
    effort = jnp.mean(out.records.tau**2)
    c = jnp.concatenate([head, (spec.effort_weight * effort)[None]])
    bad = out.diverged | ~jnp.all(jnp.isfinite(c))
    c = jnp.where(bad, jnp.zeros_like(c).at[0].set(PENALTY), c)
    return c, {"peak": jnp.max(terms), "soft_peak": soft, "bound_peaks": peaks, "effort": effort}


def n_components(spec: ObjectiveSpec) -> int:
    """K, the number of components :func:`world_components` returns for ``spec``."""
    return (len(bound_names(spec.kind, spec.bounds)) if spec.form == "margin" else 1) + 1


def total(c: Array) -> Array:
    """``J`` from its components ``c`` (K, ...) (:func:`world_components`), summed over the
    first axis in one fixed order."""
    return jnp.sum(c[:-1], axis=0) + c[-1]


def robust_weights(values: Array, robust: str, alpha: float) -> Array:
    """(W,) weights ``w`` with ``robust(values) = w · values`` (summing to 1).

    ``"mean"``: ``1 / W`` each. ``"cvar"``: ``1 / n`` on the ``n = ⌈(1 − α) W⌉`` largest
    values (ties broken by index), 0 elsewhere.
    """
    W = values.shape[0]
    if robust == "mean":
        return jnp.full((W,), 1.0 / W, values.dtype)
    n = max(1, math.ceil((1.0 - alpha) * W - 1e-9))
    order = jnp.argsort(-values, stable=True)
    rank = jnp.empty((W,), jnp.int32).at[order].set(jnp.arange(W, dtype=jnp.int32))
    return jnp.where(rank < n, 1.0 / n, 0.0).astype(values.dtype)


def robust(values: Array, robust: str, alpha: float) -> Array:
    """The mean or ``CVaR_α`` of per-world objectives ``values`` (W,)."""
    return robust_weights(values, robust, alpha) @ values
