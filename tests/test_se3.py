"""SE(3) conventions: Ad against finite differences, wrench duality, pose error, gradients."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import se3

RNG = np.random.default_rng(7)


def random_rotation(rng: np.random.Generator, scale: float = np.pi) -> np.ndarray:
    w = rng.normal(size=3)
    w = w / np.linalg.norm(w) * rng.uniform(0, scale)
    return np.asarray(se3.so3_exp(jnp.asarray(w)))


def random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return random_rotation(rng, 3.0), rng.normal(size=3)


def test_hat_vee_cross():
    w, x = RNG.normal(size=3), RNG.normal(size=3)
    np.testing.assert_allclose(se3.hat(jnp.asarray(w)) @ x, np.cross(w, x), atol=1e-14)
    np.testing.assert_allclose(se3.vee(se3.hat(jnp.asarray(w))), w, atol=1e-14)


def test_adjoint_is_a_homomorphism_and_inverse_is_exact():
    (R1, p1), (R2, p2) = random_pose(RNG), random_pose(RNG)
    R12, p12 = se3.compose(R1, p1, R2, p2)
    np.testing.assert_allclose(se3.adjoint(R12, p12), se3.adjoint(R1, p1) @ se3.adjoint(R2, p2), atol=1e-12)
    np.testing.assert_allclose(se3.adjoint_inv(R1, p1) @ se3.adjoint(R1, p1), np.eye(6), atol=1e-12)
    Ri, pi = se3.inverse(R1, p1)
    np.testing.assert_allclose(se3.adjoint(Ri, pi), se3.adjoint_inv(R1, p1), atol=1e-12)


def _body_twist_fd(R_of_t, p_of_t, t: float, h: float = 1e-6) -> np.ndarray:
    """Body twist of a pose trajectory by central differences: [Rᵀ ṗ; vee(Rᵀ Ṙ)]."""
    R = R_of_t(t)
    Rd = (R_of_t(t + h) - R_of_t(t - h)) / (2 * h)
    pd = (p_of_t(t + h) - p_of_t(t - h)) / (2 * h)
    return np.concatenate([R.T @ pd, np.asarray(se3.vee(jnp.asarray(R.T @ Rd)))])


def test_adjoint_maps_body_twists_between_frames_on_one_body():
    """Frame a rigidly attached to a moving frame b: V_a = Ad_{g_ab} V_b (numerically)."""
    R_ab, p_ab = random_pose(RNG)
    V_b = RNG.normal(size=6)
    R0, p0 = random_pose(RNG)

    def R_wb(t):
        return R0 @ np.asarray(se3.so3_exp(jnp.asarray(V_b[3:] * t)))

    def p_wb(t):  # body-frame constant twist, integrated to first order suffices at t=0
        return p0 + R0 @ (V_b[:3] * t)

    def R_wa(t):
        return R_wb(t) @ R_ab.T

    def p_wa(t):
        return p_wb(t) - R_wb(t) @ R_ab.T @ p_ab

    V_b_fd = _body_twist_fd(R_wb, p_wb, 0.0)
    V_a_fd = _body_twist_fd(R_wa, p_wa, 0.0)
    np.testing.assert_allclose(V_b_fd, V_b, atol=1e-8)
    np.testing.assert_allclose(se3.adjoint(R_ab, p_ab) @ V_b_fd, V_a_fd, atol=1e-7)


def test_wrench_duality_and_power_conservation():
    """A force f at the origin of a seen from b: F_b = Ad_{g_ab}ᵀ F_a is [Rᵀf; p_ba × Rᵀf]."""
    R_ab, p_ab = random_pose(RNG)
    f_a = RNG.normal(size=3)
    F_a = np.concatenate([f_a, np.zeros(3)])
    F_b = se3.adjoint(R_ab, p_ab).T @ F_a
    _, p_ba = se3.inverse(R_ab, p_ab)
    np.testing.assert_allclose(F_b[:3], R_ab.T @ f_a, atol=1e-12)
    np.testing.assert_allclose(F_b[3:], np.cross(p_ba, R_ab.T @ f_a), atol=1e-12)
    V_b = RNG.normal(size=6)
    F_a = RNG.normal(size=6)
    V_a = se3.adjoint(R_ab, p_ab) @ V_b
    F_b = se3.adjoint(R_ab, p_ab).T @ F_a
    np.testing.assert_allclose(V_a @ F_a, V_b @ F_b, rtol=1e-12)


def test_ad_is_derivative_of_adjoint():
    """d/dt Ad_{g exp(tV)} at t=0 equals Ad_g ad_V."""
    R, p = random_pose(RNG)
    V = RNG.normal(size=6)
    h = 1e-6

    def Ad_at(t):
        Rt = R @ np.asarray(se3.so3_exp(jnp.asarray(V[3:] * t)))
        pt = p + R @ V[:3] * t
        return np.asarray(se3.adjoint(Rt, pt))

    fd = (Ad_at(h) - Ad_at(-h)) / (2 * h)
    np.testing.assert_allclose(fd, se3.adjoint(R, p) @ se3.ad(jnp.asarray(V)), atol=1e-7)


def test_so3_exp_log_roundtrip_and_gradient_at_identity():
    for _ in range(5):
        w = RNG.normal(size=3)
        w = w / np.linalg.norm(w) * RNG.uniform(1e-3, 3.0)
        np.testing.assert_allclose(se3.so3_log(se3.so3_exp(jnp.asarray(w))), w, atol=1e-10)
    g = jax.grad(lambda w: jnp.sum(se3.so3_log(se3.so3_exp(w))))(jnp.zeros(3))
    np.testing.assert_allclose(g, np.ones(3), atol=1e-12)
    g = jax.jacfwd(se3.so3_log)(jnp.eye(3))
    assert np.all(np.isfinite(g))


def test_pose_error_zero_at_target():
    R, p = random_pose(RNG)
    np.testing.assert_allclose(se3.pose_error(R, p, R, p), np.zeros(6), atol=1e-14)


def test_pose_error_matches_log_map_to_second_order():
    """|ωθ − log(Rᵀ R_d)| = O(ε³) and |vθ − Rᵀ Δp| = 0: halving ε divides the gap by ~8."""
    R, p = random_pose(RNG)
    axis = RNG.normal(size=3)
    axis /= np.linalg.norm(axis)
    dp = RNG.normal(size=3)
    gaps = []
    for eps in (1e-1, 5e-2, 2.5e-2):
        R_d = R @ np.asarray(se3.so3_exp(jnp.asarray(eps * axis)))
        delta = np.asarray(se3.pose_error(R, p, R_d, p + eps * dp))
        log = np.asarray(se3.so3_log(jnp.asarray(R.T @ R_d)))
        np.testing.assert_allclose(delta[:3], R.T @ (eps * dp), atol=1e-14)
        gaps.append(np.linalg.norm(delta[3:] - log))
        assert gaps[-1] < eps**2 * 1e-1  # well inside second order
    assert 6.0 < gaps[0] / gaps[1] < 10.0 and 6.0 < gaps[1] / gaps[2] < 10.0


def test_pose_error_gradient_finite_at_zero_error():
    R, p = random_pose(RNG)

    def loss(w, dp):
        R_d = R @ se3.so3_exp(w)
        return jnp.sum(se3.pose_error(jnp.asarray(R), jnp.asarray(p), R_d, p + dp) ** 2)

    g_w, g_p = jax.grad(loss, argnums=(0, 1))(jnp.zeros(3), jnp.zeros(3))
    assert np.all(np.isfinite(g_w)) and np.all(np.isfinite(g_p))
    np.testing.assert_allclose(g_w, 0.0, atol=1e-14)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_dtypes_are_preserved(dtype):
    R = jnp.asarray(random_rotation(RNG), dtype)
    p = jnp.asarray(RNG.normal(size=3), dtype)
    assert se3.adjoint(R, p).dtype == dtype
    assert se3.pose_error(R, p, R, p).dtype == dtype
    assert se3.so3_log(R).dtype == dtype
    assert se3.so3_exp(jnp.zeros(3, dtype)).dtype == dtype


def test_quaternion_roundtrip_and_euler_oat():
    for _ in range(20):
        R = random_rotation(RNG)
        q = se3.rot_to_quat(jnp.asarray(R))
        np.testing.assert_allclose(se3.quat_to_rot(q), R, atol=1e-12)
        assert q[0] >= 0
    O, A, T = 0.3, -0.7, 1.1
    expected = np.asarray(se3.rot_z(O) @ se3.rot_y(A) @ se3.rot_z(T))
    np.testing.assert_allclose(se3.euler_oat(jnp.array([O, A, T])), expected, atol=1e-14)
    # Ry(A) moves z towards x for positive A (right-handed).
    np.testing.assert_allclose(se3.rot_y(jnp.asarray(np.pi / 2)) @ np.array([0, 0, 1.0]), [1, 0, 0], atol=1e-15)
