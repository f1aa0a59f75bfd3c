"""Levenberg–Marquardt on the tuning objective: least squares on its components, a trust
region in log-gain space, steps accepted on the true objective.

The robust objective is a weighted sum of non-negative components,
``F(θ) = Σ_w ω_w Σ_k c_wk(θ)`` (:func:`objimp_jax.tuning.objective.world_components`: each
bound's margin shortfall and the effort term, per world; ``ω`` the mean's or CVaR's
weights, held at the current point). With the residuals ``r_wk = √(ω_w c_wk)``,
``F = ‖r‖²`` exactly, and forward mode gives their Jacobian
``A = ∂r/∂θ = ω ∂c/∂θ / (2 r)`` from the same tangents as the gradient. The Gauss–Newton
model of ``F`` near ``θ`` is ``m(δ) = ‖r + A δ‖²``; a step solves

    min_δ m(δ)   subject to   ‖δ‖ ≤ Δ,

whose solution is ``δ(λ) = −(AᵀA + λ I)⁻¹ Aᵀ r`` with the smallest ``λ ≥ 0`` that keeps
``‖δ‖ ≤ Δ`` (Moré, "The Levenberg–Marquardt algorithm", 1978; λ found by bisection on
``log λ``, ``‖δ(λ)‖`` falls with ``λ``). In log-gain coordinates ``Δ`` is a relative bound:
no gain moves by more than a factor ``e^Δ``. The step is taken only if the true objective
falls by at least :data:`ACCEPT` of what the model predicted, ``ρ = (F(θ) − F(θ + δ)) /
(m(0) − m(δ))``; ``Δ`` shrinks by 4 when ``ρ < 1/4`` and doubles (to at most ``max_radius``)
when ``ρ > 3/4`` and the step reached the boundary (Nocedal and Wright, *Numerical
Optimization*, Alg. 4.1).

Everything here is pure JAX and jit-able; the driver is
:func:`objimp_jax.tuning.search.gradient_descent` with ``optimizer = "lm"``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

ACCEPT = 0.01  # ρ above which a step is taken
_BISECTIONS = 80


class LMState(NamedTuple):
    """The last accepted point and what the next step is computed from.

    Attributes:
      theta: (P,) the accepted iterate.
      value: () its objective ``F`` (``inf`` before the first evaluation).
      residuals: (M,) its residuals ``r``.
      jacobian: (M, P) their Jacobian ``A``.
      radius: () the trust radius ``Δ`` (log units).
      predicted: () the model's predicted decrease ``m(0) − m(δ)`` of the step on trial.
      step_norm: () ``‖δ‖`` of that step.
    """

    theta: Array
    value: Array
    residuals: Array
    jacobian: Array
    radius: Array
    predicted: Array
    step_norm: Array


def residuals(components: Array, components_jac: Array, weights: Array) -> tuple[Array, Array]:
    """``r`` (W·K,) and ``A`` (W·K, P) from per-world components ``c`` (W, K), their Jacobians
    (W, K, P) and the world weights ``ω`` (W,): ``r = √(ω c)``, ``A = ω ∂c / (2 r)`` (0 where
    ``r = 0``)."""
    wc = weights[:, None] * jnp.maximum(components, 0.0)
    r = jnp.sqrt(wc)
    safe = jnp.where(r > 0, r, 1.0)
    a = jnp.where((r > 0)[..., None], weights[:, None, None] * components_jac / (2.0 * safe[..., None]), 0.0)
    return r.reshape(-1), a.reshape(-1, components_jac.shape[-1])


def step(a: Array, r: Array, radius: Array) -> tuple[Array, Array, Array]:
    """The trust-region Gauss–Newton step for ``m(δ) = ‖r + A δ‖²``, ``‖δ‖ ≤ radius``.

    Returns ``δ`` (P,), the predicted decrease ``m(0) − m(δ)`` () and ``λ`` ()."""
    h = a.T @ a
    g = a.T @ r
    e, v = jnp.linalg.eigh(h)
    e = jnp.maximum(e, 0.0)
    gv = v.T @ g
    tiny = jnp.finfo(h.dtype).eps * jnp.maximum(jnp.max(e), jnp.finfo(h.dtype).tiny)

    def norm(lam):
        return jnp.linalg.norm(gv / jnp.maximum(e + lam, tiny))

    hi = jnp.linalg.norm(g) / radius + tiny  # ‖δ(λ)‖ ≤ ‖g‖ / λ
    inside = (jnp.min(e) > tiny) & (norm(0.0) <= radius)

    def bisect(_, lohi):
        lo, hi = lohi
        mid = jnp.sqrt(lo * hi)
        short = norm(mid) <= radius
        return jnp.where(short, lo, mid), jnp.where(short, mid, hi)

    _, lam_b = jax.lax.fori_loop(0, _BISECTIONS, bisect, (hi * 1e-16, hi))
    lam = jnp.where(inside, 0.0, lam_b)
    delta = -v @ (gv / jnp.maximum(e + lam, tiny))
    delta = jnp.where(jnp.linalg.norm(g) > 0, delta, jnp.zeros_like(delta))
    predicted = jnp.sum(r * r) - jnp.sum((r + a @ delta) ** 2)
    return delta, predicted, lam


def init(theta: Array, n_residuals: int, radius: float) -> LMState:
    """The state before the first evaluation (every evaluation of it is accepted)."""
    p = theta.shape[0]
    z = jnp.zeros((), theta.dtype)
    return LMState(theta, jnp.full((), jnp.inf, theta.dtype), jnp.zeros((n_residuals,), theta.dtype),
                   jnp.zeros((n_residuals, p), theta.dtype), jnp.asarray(radius, theta.dtype), z, z)  # fmt: skip


def update(
    state: LMState, theta: Array, value: Array, r: Array, a: Array, max_radius: float
) -> tuple[Array, LMState, dict[str, Array]]:
    """Judge the evaluated point ``theta`` (objective ``value``, residuals ``r``, Jacobian ``a``)
    against the state's accepted one; returns the next point to evaluate, the new state and
    ``accepted``, ``rho``, ``radius`` (the one the next step keeps within) and ``lam``."""
    first = ~jnp.isfinite(state.value)
    rho = jnp.where(first, 1.0, (state.value - value) / jnp.maximum(state.predicted, jnp.finfo(value.dtype).tiny))
    accepted = first | ((rho > ACCEPT) & (value < state.value))
    boundary = state.step_norm >= 0.99 * state.radius
    radius = jnp.where(
        first,
        state.radius,
        jnp.where(rho < 0.25, 0.25 * state.radius,
                  jnp.where((rho > 0.75) & boundary, jnp.minimum(2.0 * state.radius, max_radius), state.radius)),
    )  # fmt: skip
    keep = lambda new, old: jnp.where(accepted, new, old)  # noqa: E731
    th, val = keep(theta, state.theta), keep(value, state.value)
    rr, aa = keep(r, state.residuals), keep(a, state.jacobian)
    delta, predicted, lam = step(aa, rr, radius)
    new = LMState(th, val, rr, aa, radius, predicted, jnp.linalg.norm(delta))
    return th + delta, new, {"accepted": accepted, "rho": rho, "radius": radius, "lam": lam}
