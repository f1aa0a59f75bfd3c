"""Levenberg–Marquardt (tuning.lstsq): the trust-region step against direct solutions, and
the driver on stand-in problems whose minimiser is known."""

import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax.tuning import lstsq, objective, search


def _model(a, r, d):
    return float(np.sum((r + a @ d) ** 2))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_step_inside_a_large_region_is_the_least_squares_solution(seed):
    rng = np.random.default_rng(seed)
    a, r = rng.normal(size=(12, 4)), rng.normal(size=12)
    d, pred, lam = lstsq.step(jnp.asarray(a), jnp.asarray(r), jnp.asarray(1e6))
    ref = np.linalg.lstsq(a, -r, rcond=None)[0]
    np.testing.assert_allclose(np.asarray(d), ref, rtol=1e-9, atol=1e-12)
    assert float(lam) == 0.0
    np.testing.assert_allclose(float(pred), _model(a, r, np.zeros(4)) - _model(a, r, ref), rtol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_step_on_the_boundary_minimises_the_model_over_the_ball(seed):
    """A radius below the unconstrained step's: ‖δ‖ = Δ, δ = −(AᵀA + λI)⁻¹ Aᵀr with the λ it
    returns, and no point of the ball (sampled) has a lower model value."""
    rng = np.random.default_rng(seed)
    a, r = rng.normal(size=(10, 3)), rng.normal(size=10) * 5
    full = np.linalg.norm(np.linalg.lstsq(a, -r, rcond=None)[0])
    radius = 0.3 * full
    d, pred, lam = (np.asarray(x) for x in lstsq.step(jnp.asarray(a), jnp.asarray(r), jnp.asarray(radius)))
    np.testing.assert_allclose(np.linalg.norm(d), radius, rtol=1e-9)
    np.testing.assert_allclose(d, -np.linalg.solve(a.T @ a + lam * np.eye(3), a.T @ r), rtol=1e-8)
    u = rng.normal(size=(20000, 3))
    pts = u / np.linalg.norm(u, axis=1, keepdims=True) * radius * rng.uniform(0, 1, (20000, 1)) ** (1 / 3)
    best_sampled = np.min(np.sum((r + pts @ a.T) ** 2, axis=1))
    assert _model(a, r, d) <= best_sampled + 1e-9
    assert float(pred) > 0


def test_step_of_a_rank_deficient_jacobian_stays_in_the_region():
    """A parameter no residual depends on (a column of zeros) is not moved, and the step is finite."""
    a = np.array([[1.0, 0.0], [2.0, 0.0], [0.5, 0.0]])
    r = np.array([1.0, -1.0, 2.0])
    d, _, _ = (np.asarray(x) for x in lstsq.step(jnp.asarray(a), jnp.asarray(r), jnp.asarray(0.1)))
    assert np.all(np.isfinite(d)) and abs(d[1]) < 1e-12 and np.linalg.norm(d) <= 0.1 + 1e-12


def test_residuals_square_to_the_weighted_objective_and_carry_its_gradient():
    rng = np.random.default_rng(3)
    c, dc = rng.uniform(0.01, 2.0, (5, 4)), rng.normal(size=(5, 4, 3))
    w = rng.uniform(0, 1, 5)
    r, a = (np.asarray(x) for x in lstsq.residuals(jnp.asarray(c), jnp.asarray(dc), jnp.asarray(w)))
    np.testing.assert_allclose(np.sum(r**2), w @ c.sum(axis=1), rtol=1e-12)
    # ∇‖r‖² = 2 Aᵀr is the weighted gradient of the objective.
    np.testing.assert_allclose(2 * a.T @ r, np.einsum("w,wkp->p", w, dc), rtol=1e-10)


class _Squares:
    """Stand-in with ``Problem``'s interface: world ``w`` has components ``(θ − c_w)²`` per
    entry (two margin shortfalls), a constant 0.5 and no effort; ``J_w = |θ − c_w|² + 0.5``."""

    def __init__(self, centres):
        self.c = np.asarray(centres, float)
        self.dtype = jnp.float64
        self.spec = objective.ObjectiveSpec(kind="contact", form="margin", robust="mean")
        self.rollouts = 0

    @staticmethod
    def n_worlds_of(worlds):
        return 4

    def value_and_jacobian(self, theta, worlds):
        th = np.asarray(theta)
        self.rollouts += len(self.c)
        x = th - self.c  # (W, 2)
        comp = np.concatenate([x**2, np.full((len(x), 1), 0.5)], axis=1)  # contact: 2 bounds + effort
        cj = np.zeros((len(x), 3, 2))
        cj[:, 0, 0], cj[:, 1, 1] = 2 * x[:, 0], 2 * x[:, 1]
        J = comp.sum(axis=1)
        return {"J": J, "jac": cj.sum(axis=1), "components": comp, "components_jac": cj, "peak": J,
                "metrics": {"pass": J < 1.0}}  # fmt: skip


def test_levenberg_marquardt_reaches_the_minimiser_in_a_few_iterations():
    """On a least-squares problem Gauss–Newton models exactly, LM walks to the minimiser (the
    corners' centre) along the trust region's boundary, the radius doubling, and lands on it;
    Adam (rate 0.3) is still well above the minimum after the same number of iterations."""
    corners = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]
    lm = search.gradient_descent(_Squares(corners), np.array([3.0, -2.0]), None, "lm", 8, 0.0, trust_radius=0.5)
    h = lm["history"]
    assert all(e["accepted"] for e in h[:5])  # an exact model: every step is kept ...
    assert [e["radius"] for e in h[:4]] == [0.5, 1.0, 2.0, 2.0]  # doubled on the boundary, capped at 4 × 0.5
    np.testing.assert_allclose(h[4]["theta"], [0.5, 0.5], atol=1e-9)  # 3.54 away: 0.5 + 1 + 2, then the rest
    assert not any(e["accepted"] for e in h[5:])  # ... until the minimiser, where a zero step gains nothing
    np.testing.assert_allclose(lm["theta"], [0.5, 0.5], atol=1e-9)
    np.testing.assert_allclose(h[lm["best_iteration"]]["objective"], 1.0, rtol=1e-12)
    adam = search.gradient_descent(_Squares(corners), np.array([3.0, -2.0]), None, "adam", 8, 0.3)
    assert min(e["objective"] for e in adam["history"]) > 1.1  # 1.49 measured


def test_levenberg_marquardt_rejects_a_step_that_raises_the_objective_and_shrinks_its_region():
    """Components whose Jacobian points the wrong way (the model predicts a fall where the
    objective rises): the trial point is rejected, the next step is taken from the accepted
    point with a radius four times smaller."""

    class _Lying(_Squares):
        def value_and_jacobian(self, theta, worlds):
            out = super().value_and_jacobian(theta, worlds)
            out["components_jac"] = -out["components_jac"]
            return out

    res = search.gradient_descent(_Lying([[0.0, 0.0]] * 4), np.array([1.0, 1.0]), None, "lm", 4, 0.0,
                                  trust_radius=0.4)  # fmt: skip
    h = res["history"]
    assert h[0]["accepted"] and not h[1]["accepted"] and not h[2]["accepted"]
    assert h[1]["radius"] == pytest.approx(0.1) and h[2]["radius"] == pytest.approx(0.025)
    assert res["best_iteration"] == 0
    # Each rejected trial is a step from the accepted start, within the radius it was taken with.
    assert np.linalg.norm(np.subtract(h[1]["theta"], h[0]["theta"])) == pytest.approx(0.4)
    assert np.linalg.norm(np.subtract(h[2]["theta"], h[0]["theta"])) == pytest.approx(0.1)
