"""CMA-ES (the covariance matrix adaptation evolution strategy) as pure JAX functions.

The method of Hansen, "The CMA Evolution Strategy: A Tutorial" (arXiv:1604.00772), with
its default settings: rank-one and rank-μ updates of the covariance, cumulative step-size
adaptation, positive recombination weights ``w_i ∝ ln((λ+1)/2) − ln i`` over the best
``μ = ⌊λ/2⌋`` of ``λ = 4 + ⌊3 ln n⌋`` samples, and the stall of the rank-one path while the
step-size path is long (``h_σ``). Minimises.

Three pure functions around a static :class:`CMAES` of hyperparameters (:func:`make`) and
a :class:`CMAState` of arrays, so that every step jits, and the caller evaluates the
candidates however it likes (here: batched rollouts)::

    es = make(dim)
    state = init(es, mean, sigma)
    for g in range(generations):
        x = ask(es, state, jax.random.fold_in(key, g))   # (λ, n)
        state = tell(es, state, x, f(x))                  # fitness (λ,), lower is better

``tell`` takes the candidates as they were evaluated: a caller that moves them (e.g.
clips them into a box) passes the moved ones, and the update follows what was measured.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax.errors import ObjimpError


class CMAES(NamedTuple):
    """Static hyperparameters (Hansen's defaults for dimension ``dim``; hashable).

    Attributes:
      dim: n, the search space's dimension.
      popsize: λ, candidates per generation.
      mu: μ, the candidates recombined.
      weights: (μ,) positive recombination weights, summing to 1.
      mu_eff: ``1 / Σ w_i²``.
      c_sigma, d_sigma: step-size path's learning rate and damping.
      c_c: rank-one path's learning rate.
      c_1, c_mu: rank-one and rank-μ learning rates of the covariance.
      chi_n: ``E‖N(0, I_n)‖``.
    """

    dim: int
    popsize: int
    mu: int
    weights: tuple[float, ...]
    mu_eff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float


class CMAState(NamedTuple):
    """One generation's state.

    Attributes:
      mean: (n,) the distribution's mean.
      sigma: () the step size.
      C: (n, n) the covariance (symmetric positive definite).
      B: (n, n) its eigenvectors (columns).
      D: (n,) the square roots of its eigenvalues.
      p_sigma: (n,) the step-size evolution path.
      p_c: (n,) the covariance's rank-one evolution path.
      generation: () int32, generations told so far.
    """

    mean: Array
    sigma: Array
    C: Array
    B: Array
    D: Array
    p_sigma: Array
    p_c: Array
    generation: Array


def make(dim: int, popsize: int | None = None) -> CMAES:
    """Hansen's default hyperparameters for ``dim`` dimensions (``popsize``: λ, default
    ``4 + ⌊3 ln n⌋``, at least 2)."""
    if not isinstance(dim, int) or dim < 1:
        raise ObjimpError(f"CMA-ES: dimension must be a positive integer, got {dim!r}")
    n = dim
    lam = 4 + int(3 * math.log(n)) if popsize is None else popsize
    if not isinstance(lam, int) or lam < 2:
        raise ObjimpError(f"CMA-ES: popsize must be an integer of at least 2, got {popsize!r}")
    mu = lam // 2
    raw = [math.log((lam + 1) / 2) - math.log(i + 1) for i in range(mu)]
    w = [x / sum(raw) for x in raw]
    mu_eff = 1.0 / sum(x * x for x in w)
    c_sigma = (mu_eff + 2) / (n + mu_eff + 5)
    d_sigma = 1 + 2 * max(0.0, math.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma
    c_c = (4 + mu_eff / n) / (n + 4 + 2 * mu_eff / n)
    c_1 = 2 / ((n + 1.3) ** 2 + mu_eff)
    c_mu = min(1 - c_1, 2 * (mu_eff - 2 + 1 / mu_eff) / ((n + 2) ** 2 + mu_eff))
    chi_n = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    return CMAES(n, lam, mu, tuple(w), mu_eff, c_sigma, d_sigma, c_c, c_1, c_mu, chi_n)


def init(es: CMAES, mean: Array, sigma: float | Array) -> CMAState:
    """The first generation: ``N(mean, sigma² I)``.

    Args:
      es: hyperparameters (:func:`make`).
      mean: (n,) the start.
      sigma: () the initial step size (> 0), in the units of ``mean``.
    """
    mean = jnp.asarray(mean)
    if mean.shape != (es.dim,):
        raise ObjimpError(f"CMA-ES: mean must have shape ({es.dim},), got {mean.shape}")
    dtype = mean.dtype
    eye = jnp.eye(es.dim, dtype=dtype)
    zero = jnp.zeros(es.dim, dtype)
    return CMAState(
        mean, jnp.asarray(sigma, dtype), eye, eye, jnp.ones(es.dim, dtype), zero, zero, jnp.zeros((), jnp.int32)
    )


def ask(es: CMAES, state: CMAState, key: Array) -> Array:
    """(λ, n) candidates ``mean + σ B D z``, ``z ~ N(0, I)``."""
    z = jax.random.normal(key, (es.popsize, es.dim), state.mean.dtype)
    return state.mean + state.sigma * (z * state.D) @ state.B.T


def tell(es: CMAES, state: CMAState, x: Array, fitness: Array) -> CMAState:
    """The next generation from the candidates ``x`` (λ, n) as evaluated and their
    ``fitness`` (λ,) (lower is better; a non-finite value ranks last)."""
    dtype = state.mean.dtype
    n, w = es.dim, jnp.asarray(es.weights, dtype)
    f = jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)
    best = jnp.argsort(f, stable=True)[: es.mu]
    y = (x[best] - state.mean) / state.sigma  # (μ, n), in units of σ
    y_w = w @ y
    mean = state.mean + state.sigma * y_w
    inv_sqrt_C = (state.B / state.D) @ state.B.T
    p_sigma = (1 - es.c_sigma) * state.p_sigma + math.sqrt(es.c_sigma * (2 - es.c_sigma) * es.mu_eff) * (
        inv_sqrt_C @ y_w
    )
    g = (state.generation + 1).astype(dtype)
    norm_ps = jnp.linalg.norm(p_sigma)
    h_sigma = norm_ps / jnp.sqrt(1 - (1 - es.c_sigma) ** (2 * g)) < (1.4 + 2 / (n + 1)) * es.chi_n
    h = h_sigma.astype(dtype)
    p_c = (1 - es.c_c) * state.p_c + h * math.sqrt(es.c_c * (2 - es.c_c) * es.mu_eff) * y_w
    rank_mu = (y * w[:, None]).T @ y
    C = (
        (1 - es.c_1 - es.c_mu) * state.C
        + es.c_1 * (jnp.outer(p_c, p_c) + (1 - h) * es.c_c * (2 - es.c_c) * state.C)
        + es.c_mu * rank_mu
    )
    C = 0.5 * (C + C.T)
    sigma = state.sigma * jnp.exp((es.c_sigma / es.d_sigma) * (norm_ps / es.chi_n - 1))
    evals, B = jnp.linalg.eigh(C)
    D = jnp.sqrt(jnp.maximum(evals, jnp.finfo(dtype).tiny))
    return CMAState(mean, sigma, C, B, D, p_sigma, p_c, state.generation + 1)
