"""Tests of the PUMA 560's DH model (``objimp_jax.arm_dh``) and of ``objimp_jax.arm`` against
Corke's toolbox and against their own identities; both arm models implement ``arm.ArmModel``.

Everything runs in float64 (x64 is switched on for this module only and restored after),
except the float32 checks, which build float32 parameters explicitly.
"""

from __future__ import annotations

import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import arm, arm_dh
from objimp_jax.arm_dh import ArmParams
from objimp_jax.arm_mjcf import MjcfArm
from objimp_jax.errors import ObjimpError

TOL_TOOLBOX = 1e-9  # agreement with the toolbox in float64
TOL_FD = 1e-6  # agreement with central finite differences (step 1e-6)
N_CONFIGS = 12

_RNG = np.random.default_rng(20240601)
_QLIM = np.array([[-160.0, -45.0, -225.0, -110.0, -100.0, -266.0], [160.0, 225.0, 45.0, 170.0, 100.0, 266.0]]) * (
    np.pi / 180.0
)
Q_SAMPLES = _RNG.uniform(_QLIM[0], _QLIM[1], size=(N_CONFIGS, 6))
QD_SAMPLES = _RNG.normal(size=(N_CONFIGS, 6))
QDD_SAMPLES = _RNG.normal(size=(N_CONFIGS, 6))
CASES = list(range(N_CONFIGS))


pytestmark = pytest.mark.usefixtures("_x64")  # conftest.py


def _puma560():
    """Corke's Robotics Toolbox PUMA 560 (imported here, not at collection: 3 s)."""
    import roboticstoolbox as rtb

    return rtb.models.DH.Puma560()


@pytest.fixture(scope="module")
def robot():
    return _puma560()


@pytest.fixture(scope="module")
def robot_nf(robot):
    return robot.nofriction(True, True)


@pytest.fixture(scope="module")
def params(_x64):
    return arm_dh.puma560(dtype=jnp.float64)


def _pose(rpy, xyz) -> np.ndarray:
    from spatialmath import SE3

    return SE3.Trans(*xyz) @ SE3.RPY(*rpy)


@pytest.fixture(scope="module")
def T_world_base() -> np.ndarray:
    return _pose([0.3, -0.2, 1.1], [0.5, -0.7, 0.2]).A


@pytest.fixture(scope="module")
def T_link6_tool() -> np.ndarray:
    return _pose([-0.4, 0.25, 0.6], [0.01, -0.02, 0.11]).A


@pytest.fixture(scope="module")
def params_bt(_x64, T_world_base, T_link6_tool):
    return arm_dh.puma560(T_world_base, T_link6_tool, dtype=jnp.float64)


@pytest.fixture(scope="module")
def jitted():
    """Jitted entry points, shared so each compiles once per dtype."""
    return dict(
        fk=jax.jit(ArmParams.fk),
        J=jax.jit(ArmParams.body_jacobian),
        JJd=jax.jit(ArmParams.jacobian_and_jdot_qdot),
        M=jax.jit(ArmParams.mass_matrix),
        h=jax.jit(ArmParams.bias),
        g=jax.jit(ArmParams.gravity),
        rnea=jax.jit(ArmParams.rnea, static_argnames="g"),
        friction=jax.jit(arm.friction),
        link_poses=jax.jit(ArmParams.link_poses),
        jdot=jax.jit(ArmParams.jdot_qdot),
        min_sv=jax.jit(arm.min_singular_value),
        manip=jax.jit(arm.manipulability),
        out=jax.jit(_model_outputs),
    )


def _homogeneous(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R)
    T[:3, 3] = np.asarray(p)
    return T


def _vee(W) -> np.ndarray:
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


# ----------------------------------------------------------------------------------------
# Against the toolbox


@pytest.mark.parametrize("i", CASES)
def test_fk_matches_toolbox(robot, params, jitted, i):
    q = Q_SAMPLES[i]
    T = _homogeneous(*jitted["fk"](params, q))
    np.testing.assert_allclose(T, robot.fkine(q).A, rtol=0, atol=TOL_TOOLBOX)


def test_link_poses_end_with_fk(params_bt, jitted):
    q = Q_SAMPLES[0]
    R_links, p_links = jitted["link_poses"](params_bt, q)
    assert R_links.shape == (6, 3, 3) and p_links.shape == (6, 3)
    T_w6 = _homogeneous(R_links[-1], p_links[-1])
    T_wt = T_w6 @ np.asarray(params_bt.T_link6_tool)
    np.testing.assert_allclose(T_wt, _homogeneous(*jitted["fk"](params_bt, q)), atol=1e-14)


def test_toolbox_jacobe_rows_are_v_then_omega(robot):
    # At qr, joint 1 spins the end frame about the world (and end) z axis: a pure
    # angular-z column in rows 3..5 and a linear velocity in rows 0..2.
    J = robot.jacobe(robot.qr)
    np.testing.assert_allclose(J[3:, 0], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(J[:3, 0], [0.15005, 0.0203, 0.0], atol=1e-12)


@pytest.mark.parametrize("i", CASES)
def test_body_jacobian_matches_toolbox_jacobe(robot, params, jitted, i):
    q = Q_SAMPLES[i]
    np.testing.assert_allclose(jitted["J"](params, q), robot.jacobe(q), atol=TOL_TOOLBOX)


@pytest.mark.parametrize("i", CASES)
def test_mass_matrix_matches_toolbox_inertia(robot, params, jitted, i):
    q = Q_SAMPLES[i]
    np.testing.assert_allclose(jitted["M"](params, q), robot.inertia(q), atol=TOL_TOOLBOX)


@pytest.mark.parametrize("i", CASES)
def test_gravity_matches_toolbox_gravload(robot, params, jitted, i):
    q = Q_SAMPLES[i]
    np.testing.assert_allclose(jitted["g"](params, q), robot.gravload(q), atol=TOL_TOOLBOX)


@pytest.mark.parametrize("i", CASES)
def test_rnea_matches_toolbox_rne_without_friction(robot_nf, params, jitted, i):
    q, qd, qdd = Q_SAMPLES[i], QD_SAMPLES[i], QDD_SAMPLES[i]
    tau = jitted["rnea"](params, q, qd, qdd)
    np.testing.assert_allclose(tau, robot_nf.rne(q, qd, qdd), atol=TOL_TOOLBOX)
    # bias = rne(q, q̇, 0) and gravity = rne(q, 0, 0)
    h_ref = robot_nf.rne(q, qd, np.zeros(6))
    np.testing.assert_allclose(jitted["h"](params, q, qd), h_ref, atol=TOL_TOOLBOX)


def test_friction_matches_toolbox_far_from_zero_velocity(robot, params, jitted):
    eps = 1e-3
    # |q̇| ≥ 0.05 = 50 eps: tanh is 1 to float64 precision there.
    mag = 0.05 + np.abs(QD_SAMPLES)
    for qd in np.concatenate([mag, -mag, np.sign(QD_SAMPLES) * mag]):
        ours = jitted["friction"](params, qd, eps)
        # Toolbox: the torque friction exerts (negative for q̇ > 0); ours: what to add.
        np.testing.assert_allclose(-ours, robot.friction(qd), atol=TOL_TOOLBOX)
        assert np.all(ours * qd > 0.0)


def test_friction_smooth_through_zero(params, jitted):
    eps = 1e-2
    fr = jitted["friction"]
    assert np.all(fr(params, jnp.zeros(6), eps) == 0.0)
    slope = jax.jacfwd(lambda v: arm.friction(params, v, eps))(jnp.zeros(6))
    c_pos, c_neg = np.asarray(params.coulomb_pos), np.asarray(params.coulomb_neg)
    expected = np.asarray(params.viscous) + 0.5 * (c_pos - c_neg) / eps
    np.testing.assert_allclose(np.diag(slope), expected, rtol=1e-12)
    # Dissipative at every velocity, including |q̇| ~ eps.
    for s in np.linspace(-5.0, 5.0, 41):
        qd = jnp.full(6, s * eps)
        assert np.all(np.asarray(fr(params, qd, eps)) * np.asarray(qd) >= 0.0)


# ----------------------------------------------------------------------------------------
# Base and tool transforms


def test_fk_composes_base_and_tool(robot, params_bt, jitted, T_world_base, T_link6_tool):
    for q in Q_SAMPLES[:4]:
        T = _homogeneous(*jitted["fk"](params_bt, q))
        np.testing.assert_allclose(T, T_world_base @ robot.fkine(q).A @ T_link6_tool, atol=1e-12)


def test_toolbox_with_base_and_tool_agrees(params_bt, jitted, T_world_base, T_link6_tool):
    from spatialmath import SE3

    r = _puma560()
    r.base = SE3(T_world_base)
    r.tool = SE3(T_link6_tool)
    for q in Q_SAMPLES[:4]:
        np.testing.assert_allclose(_homogeneous(*jitted["fk"](params_bt, q)), r.fkine(q).A, atol=TOL_TOOLBOX)
        np.testing.assert_allclose(jitted["J"](params_bt, q), r.jacobe(q), atol=1e-12)


def _body_twist_columns(fk, params, q, dq_dir_columns, h=1e-6):
    """Body twists of the tool from central differences of fk along each column."""
    cols = []
    R0, _ = fk(params, q)
    R0 = np.asarray(R0)
    for k in range(dq_dir_columns.shape[1]):
        dq = dq_dir_columns[:, k]
        Rp, pp = fk(params, q + h * dq)
        Rm, pm = fk(params, q - h * dq)
        dR = (np.asarray(Rp) - np.asarray(Rm)) / (2 * h)
        dp = (np.asarray(pp) - np.asarray(pm)) / (2 * h)
        cols.append(np.concatenate([R0.T @ dp, _vee(R0.T @ dR)]))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("i", [0, 1, 2, 3])
def test_body_jacobian_matches_finite_differences_of_fk(params_bt, jitted, i):
    q = Q_SAMPLES[i]
    J_fd = _body_twist_columns(jitted["fk"], params_bt, q, np.eye(6))
    np.testing.assert_allclose(jitted["J"](params_bt, q), J_fd, atol=TOL_FD)


_fk_jacfwd = jax.jit(jax.jacfwd(ArmParams.fk, argnums=1))


@pytest.mark.parametrize("i", [0, 1, 2, 3])
def test_body_jacobian_matches_autodiff_of_fk(params_bt, jitted, i):
    q = jnp.asarray(Q_SAMPLES[i])
    R = np.asarray(jitted["fk"](params_bt, q)[0])
    dR, dp = _fk_jacfwd(params_bt, q)
    J_ad = np.concatenate([R.T @ np.asarray(dp), np.stack([_vee(R.T @ dR[:, :, k]) for k in range(6)], axis=1)])
    np.testing.assert_allclose(jitted["J"](params_bt, q), J_ad, atol=1e-13)


@pytest.mark.parametrize("i", [0, 1, 2, 3, 4])
def test_jdot_qdot_matches_finite_differences(params_bt, jitted, i):
    q, qd = Q_SAMPLES[i], QD_SAMPLES[i]
    h = 1e-6
    J = jitted["J"]
    fd = (J(params_bt, q + h * qd) @ qd - J(params_bt, q - h * qd) @ qd) / (2 * h)
    J0, jd = jitted["JJd"](params_bt, q, qd)
    np.testing.assert_allclose(jd, fd, atol=TOL_FD)
    np.testing.assert_allclose(jd, jitted["jdot"](params_bt, q, qd), atol=1e-14)
    np.testing.assert_allclose(J0, J(params_bt, q), atol=1e-14)


@pytest.mark.parametrize("i", [0, 1, 2])
def test_body_acceleration_along_a_trajectory(params_bt, jitted, i):
    # V(t) = J(q(t)) q̇(t) with q(t) = q + q̇ t + ½ q̈ t²; dV/dt(0) = J q̈ + J̇ q̇.
    q, qd, qdd = Q_SAMPLES[i], QD_SAMPLES[i], QDD_SAMPLES[i]
    h = 1e-6

    def V(t):
        return jitted["J"](params_bt, q + qd * t + 0.5 * qdd * t**2) @ (qd + qdd * t)

    fd = (V(h) - V(-h)) / (2 * h)
    J, jd = jitted["JJd"](params_bt, q, qd)
    np.testing.assert_allclose(J @ qdd + jd, fd, atol=TOL_FD)


def test_gravity_invariant_under_base_rotation_with_gravity(params, jitted, T_world_base):
    # Rotating the base and gravity together leaves the joint torques unchanged.
    R = T_world_base[:3, :3]
    moved = params.replace(T_world_base=jnp.asarray(T_world_base), g_world=jnp.asarray(R) @ params.g_world)
    for q in Q_SAMPLES[:4]:
        g = jitted["g"]
        np.testing.assert_allclose(g(moved, q), g(params, q), atol=1e-12)


def test_gravity_is_gradient_of_potential_energy(params_bt, jitted):
    @jax.jit
    @jax.grad
    def potential_gradient(q):
        R, p = params_bt.link_poses(q)
        p_com = p + jnp.einsum("jab,jb->ja", R, params_bt.r)
        return -jnp.sum(params_bt.m * (p_com @ params_bt.g_world))

    for q in Q_SAMPLES[:4]:
        q = jnp.asarray(q)
        np.testing.assert_allclose(jitted["g"](params_bt, q), potential_gradient(q), atol=1e-12)


# ----------------------------------------------------------------------------------------
# Structure of the dynamics


@pytest.mark.parametrize("i", [0, 1, 2, 3])
def test_mass_matrix_symmetric_positive_definite(params, jitted, i):
    M = np.asarray(jitted["M"](params, Q_SAMPLES[i]))
    np.testing.assert_allclose(M, M.T, atol=1e-15)
    assert np.linalg.eigvalsh(M).min() > 0.0


@jax.jit
def _mass_matrix_rate(params, q, qd):
    return jax.jvp(lambda q_: params.mass_matrix(q_), (q,), (qd,))[1]


@pytest.mark.parametrize("i", [0, 1, 2, 3])
def test_skew_symmetry_and_kinetic_energy_rate(params_bt, jitted, i):
    q, qd, qdd = (jnp.asarray(x[i]) for x in (Q_SAMPLES, QD_SAMPLES, QDD_SAMPLES))
    M = jitted["M"](params_bt, q)
    C_qd = jitted["rnea"](params_bt, q, qd, jnp.zeros(6), g=False)
    M_dot = _mass_matrix_rate(params_bt, q, qd)
    # q̇ᵀ (Ṁ - 2C) q̇ = 0
    skew = qd @ M_dot @ qd - 2.0 * qd @ C_qd
    assert abs(float(skew)) < 1e-12 * (1.0 + abs(float(qd @ M_dot @ qd)))

    # dE/dt of E = ½ q̇ᵀ M q̇ along q(t) equals q̇ᵀ (M q̈ + C q̇).
    def energy(t):
        q_t = q + qd * t + 0.5 * qdd * t**2
        qd_t = qd + qdd * t
        return 0.5 * qd_t @ jitted["M"](params_bt, q_t) @ qd_t

    h = 1e-6
    dE_fd = (energy(h) - energy(-h)) / (2 * h)
    power = qd @ (M @ qdd + C_qd)
    np.testing.assert_allclose(power, dE_fd, atol=TOL_FD)


def test_bias_splits_into_coriolis_and_gravity(params_bt, jitted):
    q, qd, qdd = Q_SAMPLES[5], QD_SAMPLES[5], QDD_SAMPLES[5]
    rnea = jitted["rnea"]
    h = jitted["h"](params_bt, q, qd)
    parts = rnea(params_bt, q, qd, np.zeros(6), g=False) + jitted["g"](params_bt, q)
    np.testing.assert_allclose(h, parts, atol=1e-12)
    full = rnea(params_bt, q, qd, qdd)
    np.testing.assert_allclose(full, jitted["M"](params_bt, q) @ qdd + h, atol=1e-12)


# ----------------------------------------------------------------------------------------
# Manipulability


def test_min_singular_value_matches_numpy(params, jitted):
    for q in Q_SAMPLES[:4]:
        J = np.asarray(jitted["J"](params, q))
        s = np.linalg.svd(J, compute_uv=False)
        assert abs(float(jitted["min_sv"](J)) - s[-1]) < 1e-12
        assert abs(float(jitted["manip"](J)) - np.prod(s)) < 1e-12 * (1.0 + np.prod(s))
        L = 0.5
        Js = J * np.array([1 / L] * 3 + [1.0] * 3)[:, None]
        s_L = np.linalg.svd(Js, compute_uv=False)[-1]
        assert abs(float(jitted["min_sv"](J, L)) - s_L) < 1e-12


def test_min_singular_value_gradient_finite_at_singularity(params):
    # q5 = 0 aligns joints 4 and 6: a wrist singularity (σ_min = 0).
    q_sing = jnp.asarray([0.1, 0.5, -1.0, 0.3, 0.0, 0.2])

    def sigma(q):
        return arm.min_singular_value(params.body_jacobian(q))

    def manip(q):
        return arm.manipulability(params.body_jacobian(q))

    sigma_and_grad = jax.jit(jax.value_and_grad(sigma))
    value, g = sigma_and_grad(q_sing)
    assert float(value) < 1e-12
    assert np.all(np.isfinite(g))
    # Away from the singularity the gradient is the exact one (finite differences).
    q_reg = jnp.asarray(Q_SAMPLES[0])
    _, g_reg = sigma_and_grad(q_reg)
    h = 1e-6
    e = np.eye(6)
    fd = [(sigma_and_grad(q_reg + h * e[k])[0] - sigma_and_grad(q_reg - h * e[k])[0]) / (2 * h) for k in range(6)]
    np.testing.assert_allclose(g_reg, fd, atol=1e-6)
    g_manip = jax.jit(jax.grad(manip))(q_sing)
    assert np.all(np.isfinite(g_manip))


def test_gradients_finite_at_zero_configuration(params):
    # qz = 0 is singular (wrist) and has zero velocity: nothing may produce a NaN gradient.
    z = jnp.zeros(6)

    # (M and fk hold no square roots or divisions; the singular-value path has its own test.)
    def scalar(q, qd):
        J, jd = params.jacobian_and_jdot_qdot(q, qd)
        return jnp.sum(params.bias(q, qd)) + jnp.sum(J) + jnp.sum(jd) + jnp.sum(arm.friction(params, qd, 1e-2))

    gq, gqd = jax.jit(jax.grad(scalar, argnums=(0, 1)))(z, z)
    assert np.all(np.isfinite(gq)) and np.all(np.isfinite(gqd))

    # Gradients with respect to the nominal parameters (identification, tuning).
    def wrt_params(p):
        return jnp.sum(p.rnea(Q_SAMPLES[0], QD_SAMPLES[0], QDD_SAMPLES[0]))

    g_params = jax.jit(jax.grad(wrt_params))(params)
    assert all(np.all(np.isfinite(x)) for x in jax.tree_util.tree_leaves(g_params))


# ----------------------------------------------------------------------------------------
# dtype, batching, compilation


def _model_outputs(params, q, qd):
    J, jd = params.jacobian_and_jdot_qdot(q, qd)
    R, p = params.fk(q)
    return dict(
        R=R,
        p=p,
        J=J,
        jd=jd,
        M=params.mass_matrix(q),
        h=params.bias(q, qd),
        g=params.gravity(q),
        f=arm.friction(params, qd, 1e-2),
    )


def test_float32_path_agrees_with_float64(params_bt, jitted, T_world_base, T_link6_tool):
    p32 = arm_dh.puma560(T_world_base, T_link6_tool, dtype=jnp.float32)
    assert all(x.dtype == jnp.float32 for x in jax.tree_util.tree_leaves(p32))
    f = jitted["out"]
    for i in range(4):
        q, qd = Q_SAMPLES[i], QD_SAMPLES[i]
        # float64 inputs: the outputs follow the parameters' dtype, not the inputs'.
        out32 = f(p32, q, qd)
        out64 = f(params_bt, q, qd)
        for k in out64:
            assert out32[k].dtype == jnp.float32, k
            assert out64[k].dtype == jnp.float64, k
            ref = np.asarray(out64[k])
            err = np.abs(np.asarray(out32[k], dtype=np.float64) - ref).max()
            assert err <= 1e-4 * np.abs(ref).max() + 1e-6, (k, err)


def test_strict_promotion_and_rank_rules(params_bt):
    def everything(params, q, qd, qdd):
        out = _model_outputs(params, q, qd)
        out["tau"] = params.rnea(q, qd, qdd)
        out["links"] = params.link_poses(q)
        out["sigma"] = arm.min_singular_value(out["J"], length_scale=0.4)
        out["manip"] = arm.manipulability(out["J"])
        return out

    with jax.numpy_dtype_promotion("strict"), jax.numpy_rank_promotion("raise"):
        args = (jnp.asarray(x[1]) for x in (Q_SAMPLES, QD_SAMPLES, QDD_SAMPLES))
        out = jax.jit(everything)(params_bt, *args)
    assert np.all(np.isfinite(out["M"]))


def test_jit_vmap_equals_python_loop(params_bt, jitted):
    batched = jax.jit(jax.vmap(_model_outputs, in_axes=(None, 0, 0)))
    out_b = batched(params_bt, Q_SAMPLES, QD_SAMPLES)
    for i in range(N_CONFIGS):
        out_i = jitted["out"](params_bt, Q_SAMPLES[i], QD_SAMPLES[i])
        for k in out_i:
            np.testing.assert_allclose(out_b[k][i], out_i[k], atol=1e-12, err_msg=k)


def test_vmap_over_params(params_bt, jitted):
    # Different nominal arms (e.g. per-arm bases, perturbed masses) batch over params too.
    stacked = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), params_bt, params_bt)
    stacked = stacked.replace(m=stacked.m.at[1].multiply(1.1))
    M = jax.jit(jax.vmap(ArmParams.mass_matrix, in_axes=(0, None)))(stacked, Q_SAMPLES[2])
    np.testing.assert_allclose(M[0], jitted["M"](params_bt, Q_SAMPLES[2]), atol=1e-14)
    p2 = params_bt.replace(m=params_bt.m * 1.1)
    np.testing.assert_allclose(M[1], jitted["M"](p2, Q_SAMPLES[2]), atol=1e-14)


def test_second_call_does_not_recompile(params_bt):
    traces = []

    def counted(params, q, qd):
        traces.append(None)  # runs only while tracing
        return params.bias(q, qd)

    f = jax.jit(counted)
    f(params_bt, Q_SAMPLES[0], QD_SAMPLES[0])
    f(params_bt.replace(m=params_bt.m * 2.0), Q_SAMPLES[1], QD_SAMPLES[1])
    f(params_bt, jnp.asarray(Q_SAMPLES[2]), jnp.asarray(QD_SAMPLES[2]))
    assert len(traces) == 1


# ----------------------------------------------------------------------------------------
# Constructor


def test_puma560_torque_limits_and_values(params):
    np.testing.assert_allclose(params.tau_max, [97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
    np.testing.assert_allclose(params.armature[0], 200e-6 * 62.6111**2)
    assert np.all(np.asarray(params.coulomb_pos) >= 0.0)
    assert np.all(np.asarray(params.coulomb_neg) <= 0.0)
    assert np.all(np.asarray(params.q_min) < np.asarray(params.q_max))


@pytest.mark.parametrize(
    "bad",
    [np.eye(3), np.diag([1.0, 1.0, -1.0, 1.0]), np.full((4, 4), np.nan), 2.0 * np.eye(4)],
)
def test_puma560_rejects_bad_transforms(bad):
    with pytest.raises(ObjimpError):
        arm_dh.puma560(T_world_base=bad)
    with pytest.raises(ObjimpError):
        arm_dh.puma560(T_link6_tool=bad)


# ----------------------------------------------------------------------------------------
# The interface


def _parameters(fn) -> list[tuple[str, object, object]]:
    return [(p.name, p.kind, p.default) for p in inspect.signature(fn).parameters.values()]


@pytest.mark.parametrize("model", [ArmParams, MjcfArm])
def test_both_models_implement_every_method_of_the_interface(params, model):
    """Every method of ``arm.ArmModel`` exists on both models with its parameters and defaults."""
    methods = [k for k, v in vars(arm.ArmModel).items() if inspect.isfunction(v) and not k.startswith("_")]
    assert "dynamics_terms" in methods and "rnea" in methods
    for name in methods:
        assert _parameters(getattr(model, name)) == _parameters(getattr(arm.ArmModel, name)), name
    assert isinstance(params, arm.ArmModel)
