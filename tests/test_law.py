"""The coordination law: closed-form identities, the digest §6 choices, gradients, jit/vmap."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from objimp_jax import arm, arm_dh, grasp, law, objects, params, se3

G_WORLD = jnp.array([0.0, 0.0, -9.81])
OBJ = objects.ObjectParams(mass=jnp.asarray(0.5), inertia=jnp.diag(jnp.array([0.04, 0.001, 0.04])))
DT = 0.0022


def model(g, gs, dt=DT):
    """The object module's model: gains ``g`` and grasps ``gs`` with the test object and gravity."""
    return law.LawModel(gains=g, obj=OBJ, grasps=gs, g_world=G_WORLD, dt=dt)


def _rot(rng, scale=1.0):
    return se3.so3_exp(jnp.asarray(rng.normal(size=3) * scale))


def bar_grasps():
    I3 = np.eye(3)
    return grasp.make_grasp_set(("rigid", "rigid"), np.stack([I3, I3]), np.array([[0, -0.49, 0], [0, 0.49, 0]]))


def mixed_grasps(rng):
    R = np.stack([np.asarray(_rot(rng)) for _ in range(3)])
    p = np.array([[0.3, 0.0, 0.0], [-0.15, 0.26, 0.05], [-0.15, -0.26, -0.05]])
    return grasp.make_grasp_set(("rigid", "point", "point"), R, p)


def consistent_measurement(rng, gs, wrist_offsets, free_rates=0.0):
    """Object and hands moving together as the grasps allow; random measured wrenches.

    ``wrist_offsets`` = (R_cw, p_cw), (k, 3, 3) and (k, 3). ``free_rates`` scales random
    hand motion in the free (non-transmitting) directions.
    """
    R_po, p_po = _rot(rng), jnp.asarray(rng.normal(size=3))
    V_o = jnp.asarray(rng.normal(size=6))
    R_cw, p_cw = wrist_offsets
    S = jnp.asarray(gs.S)
    Wh = grasp.hand_map(R_cw, p_cw)
    W_T_Vo = jnp.einsum("kij,j->ki", jax.vmap(se3.adjoint_inv)(gs.R_obj_grasp, gs.p_obj_grasp), V_o).reshape(-1)
    free = (jnp.eye(6 * gs.k) - S @ S.T) @ jnp.asarray(rng.normal(size=6 * gs.k)) * free_rates
    V_h = jnp.linalg.solve(Wh.T, W_T_Vo + free).reshape(gs.k, 6)
    R_pw, p_pw = jax.vmap(lambda R_oc, p_oc, R, p: se3.compose(*se3.compose(R_po, p_po, R_oc, p_oc), R, p))(
        gs.R_obj_grasp, gs.p_obj_grasp, R_cw, p_cw
    )
    F_w = (Wh @ S @ jnp.asarray(rng.normal(size=gs.d))).reshape(gs.k, 6)
    return law.Measurement(
        R_world_obj=R_po, p_world_obj=p_po, V_obj=V_o, R_world_wrist=R_pw, p_world_wrist=p_pw, V_wrist=V_h, F_wrist=F_w
    )


def random_offsets(rng, k, scale=0.1):
    return jnp.stack([_rot(rng, 0.5) for _ in range(k)]), jnp.asarray(rng.normal(size=(k, 3)) * scale)


def random_command(rng, gs, meas, r=None):
    r = jnp.zeros(3) if r is None else r
    return law.Command(
        R_d=meas.R_world_obj @ _rot(rng, 0.02),
        p_d=meas.p_world_obj + meas.R_world_obj @ r + jnp.asarray(rng.normal(size=3) * 0.01),
        V_d=jnp.asarray(rng.normal(size=6)),
        A_d=jnp.asarray(rng.normal(size=6)),
        F_d=jnp.asarray(rng.normal(size=6)),
        f_int_d=jnp.asarray(rng.normal(size=gs.d)),
        r_obj_contact=r,
    )


def random_state(rng, gs):
    return law.ObjectState(
        int_integral=jnp.asarray(rng.normal(size=gs.d)),
        acc_prev=jnp.asarray(rng.normal(size=6)),
        fext_filtered=jnp.asarray(rng.normal(size=6)),
    )


# --- the target impedance (choice 1: restoring sign) -------------------------------------


def _integrate_target_impedance(g, x0, w0, T=1.0, dt=1e-4):
    """Integrate eq. 11 alone (no external force, static command at the origin)."""
    cmd_R, cmd_p = jnp.eye(3), jnp.zeros(3)
    zero = jnp.zeros(6)
    cmd = law.Command(
        R_d=cmd_R, p_d=cmd_p, V_d=zero, A_d=zero, F_d=zero, f_int_d=jnp.zeros(12), r_obj_contact=jnp.zeros(3)
    )

    def step(carry, _):
        R, p, V = carry
        delta = se3.pose_error(R, p, cmd_R, cmd_p)
        F_imp = law.impedance_force(g, V, delta, cmd)
        Vdot = law.ideal_acceleration(g, V, zero, F_imp)
        V = V + dt * Vdot
        R, p = R @ se3.so3_exp(dt * V[3:]), p + dt * (R @ V[:3])
        return (R, p, V), (R.T @ p, se3.so3_log(R))

    R0 = se3.so3_exp(jnp.asarray(w0))
    _, (p_hist, w_hist) = jax.lax.scan(step, (R0, R0 @ jnp.asarray(x0), zero), None, length=int(T / dt))
    t = dt * jnp.arange(1, int(T / dt) + 1)
    return np.asarray(t), np.asarray(p_hist), np.asarray(w_hist)


def _second_order(t, x0, k, c, m):
    wn = np.sqrt(k / m)
    zeta = c / (2 * np.sqrt(k * m))
    wd = wn * np.sqrt(1 - zeta**2)
    return x0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))


def test_target_impedance_second_order_response():
    """A displaced ideal object returns to the command as m ẍ + k_v ẋ + k_p x = 0 predicts,
    with ω_n = √(k_p/m) and ζ = k_v / (2√(k_p m)), per axis, translation and rotation."""
    g = params.make_gains(
        bar_grasps(), kp=(1500.0, 1600.0), kv=20.0, ideal_mass=1.0, ideal_inertia=(0.5, 1.0, 2.0), dtype=jnp.float64
    )
    t, p_hist, _ = _integrate_target_impedance(g, x0=[0.0, 0.004, 0.0], w0=[0, 0, 0])
    expected = _second_order(t, 0.004, 1500.0, 20.0, 1.0)
    assert np.abs(p_hist[:, 1] - expected).max() < 0.01 * 0.004
    for axis, inertia in zip(range(3), (0.5, 1.0, 2.0), strict=True):
        w0 = np.zeros(3)
        w0[axis] = 0.003
        t, _, w_hist = _integrate_target_impedance(g, x0=[0, 0, 0], w0=w0)
        expected = _second_order(t, 0.003, 1600.0, 20.0, inertia)
        assert np.abs(w_hist[:, axis] - expected).max() < 0.01 * 0.003, axis


def test_literal_sign_of_eq_14_would_repel():
    """The literal ``− K_p δ`` pushes away: the displaced object runs off (why choice 1)."""
    g = params.make_gains(bar_grasps(), dtype=jnp.float64)
    g_literal = g.replace(kp=-g.kp)  # bypasses validation on purpose
    _, p_hist, _ = _integrate_target_impedance(g_literal, x0=[0.001, 0, 0], w0=[0, 0, 0], T=0.2)
    assert np.abs(p_hist[-1, 0]) > 0.1


# --- eq. 12 and 15: what the hands are told ------------------------------------------------


@pytest.mark.parametrize("mode", [params.FEXT_IDEAL, params.FEXT_COMMANDED])
def test_hands_apply_exactly_the_net_wrench_whatever_q_and_internal_force(mode):
    rng = np.random.default_rng(1)
    for gs in (bar_grasps(), mixed_grasps(rng)):
        offs = random_offsets(rng, gs.k)
        g = params.make_gains(gs, q_weights=np.exp(rng.uniform(-2, 2, gs.d)), fext_mode=mode, dtype=jnp.float64)
        meas = consistent_measurement(rng, gs, offs, free_rates=1.0)
        cmd = random_command(rng, gs, meas, r=jnp.asarray(rng.normal(size=3) * 0.1))
        out, _ = law.object_module(model(g, gs), random_state(rng, gs), meas, cmd)
        W_SSH = grasp.wrist_to_net_map(gs, *offs)
        np.testing.assert_allclose(W_SSH @ out.F_wrist_d.reshape(-1), out.F_net_d, atol=1e-9)
        # Every commanded wrist wrench is transmittable: F_w = W_h S f.
        Wh = grasp.hand_map(*offs)
        S = jnp.asarray(gs.S)
        f = jnp.linalg.lstsq(Wh @ S, out.F_wrist_d.reshape(-1))[0]
        np.testing.assert_allclose(Wh @ S @ f, out.F_wrist_d.reshape(-1), atol=1e-9)


def test_weights_share_the_load_by_the_weighted_inverse():
    """Eq. 15's distribution with ``Q = diag(q_weights)`` (internal PI off, no internal
    command): the transmitted components are ``Q⁻¹ W_Sᵀ (W_S Q⁻¹ W_Sᵀ)⁻¹ F_net``, the least
    ``fᵀ Q f`` (here in numpy): the hand with four times the weight takes the smaller share."""
    rng = np.random.default_rng(11)
    gs = bar_grasps()
    offs = random_offsets(rng, 2)
    q = np.concatenate([np.ones(6), np.full(6, 4.0)])
    g = params.make_gains(gs, q_weights=q, int_kp=0.0, int_ki=0.0, dtype=jnp.float64)
    meas = consistent_measurement(rng, gs, offs)
    cmd = random_command(rng, gs, meas).replace(f_int_d=jnp.zeros(gs.d))
    out, _ = law.object_module(model(g, gs), law.init_object_state(gs, jnp.float64), meas, cmd)
    W = np.asarray(grasp.grasp_matrix(gs))
    F = np.asarray(out.F_net_d)
    want = np.diag(1 / q) @ W.T @ np.linalg.solve(W @ np.diag(1 / q) @ W.T, F)
    Wh, S = np.asarray(grasp.hand_map(*offs)), np.asarray(gs.S)
    got = np.linalg.lstsq(Wh @ S, np.asarray(out.F_wrist_d).reshape(-1), rcond=None)[0]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert np.linalg.norm(got[6:9]) < 0.5 * np.linalg.norm(got[:3])  # the heavier weight carries less
    assert np.linalg.norm(F[:3]) > 1.0  # a real load to share


def test_internal_command_changes_no_net_wrench():
    rng = np.random.default_rng(2)
    gs = bar_grasps()
    offs = random_offsets(rng, 2)
    g = params.make_gains(gs, q_weights=(1.0, 3.0), dtype=jnp.float64)
    meas = consistent_measurement(rng, gs, offs)
    cmd = random_command(rng, gs, meas)
    state = random_state(rng, gs)
    a, _ = law.object_module(model(g, gs), state, meas, cmd)
    b, _ = law.object_module(model(g, gs), state, meas, cmd.replace(f_int_d=cmd.f_int_d * 7 + 3))
    np.testing.assert_allclose(a.F_net_d, b.F_net_d, atol=1e-10)
    assert np.abs(np.asarray(a.F_wrist_d - b.F_wrist_d)).max() > 1e-2


def test_rigid_hand_accelerations_are_rigid_body_kinematics():
    """With rigid grasps V̇_wi = Ad_{g_wi o} Ad_{g_oc} V̇_pc: the hands move with the object."""
    rng = np.random.default_rng(3)
    gs = bar_grasps()
    offs = random_offsets(rng, 2)
    g = params.make_gains(gs, dtype=jnp.float64)
    meas = consistent_measurement(rng, gs, offs)
    r = jnp.asarray([0.0, 0.1, -0.05])
    cmd = random_command(rng, gs, meas, r=r)
    out, _ = law.object_module(model(g, gs), random_state(rng, gs), meas, cmd)
    Vdot_po = objects.offset_adjoint(r) @ out.Vdot_c_d
    for i in range(2):
        R_ow, p_ow = se3.compose(gs.R_obj_grasp[i], gs.p_obj_grasp[i], offs[0][i], offs[1][i])
        np.testing.assert_allclose(out.Vdot_wrist_d[i], se3.adjoint_inv(R_ow, p_ow) @ Vdot_po, atol=1e-9)


def test_point_contact_accelerations_satisfy_the_differentiated_constraint():
    """Sᵀ (W_hᵀ V̇_h + Ẇ_hᵀ V_h) = Sᵀ Wᵀ V̇_po (eq. 4 differentiated), free motion damped."""
    rng = np.random.default_rng(4)
    gs = mixed_grasps(rng)
    offs = random_offsets(rng, gs.k)
    g = params.make_gains(gs, dtype=jnp.float64)
    meas = consistent_measurement(rng, gs, offs, free_rates=1.0)
    cmd = random_command(rng, gs, meas)
    out, _ = law.object_module(model(g, gs), random_state(rng, gs), meas, cmd)
    S = jnp.asarray(gs.S)
    Wh = grasp.hand_map(*offs)
    lhs = S.T @ (Wh.T @ out.Vdot_wrist_d.reshape(-1) + law._hand_map_rate_times_twist(gs, *offs, meas))
    rhs = S.T @ law._object_twist_at_grasps(gs, objects.offset_adjoint(cmd.r_obj_contact) @ out.Vdot_c_d)
    np.testing.assert_allclose(lhs, rhs, atol=1e-9)


def test_hand_map_rate_matches_finite_differences():
    """Ẇ_hᵀ V_h from the relative twist equals d/dt(W_hᵀ(t)) V_h along the real motion."""
    rng = np.random.default_rng(5)
    gs = mixed_grasps(rng)
    offs = random_offsets(rng, gs.k)
    meas = consistent_measurement(rng, gs, offs, free_rates=1.0)
    h = 1e-6

    def wrist_in_grasp(t):
        def one(R_oc, p_oc, R_pw, p_pw, V_w):
            # The object and each wrist move with constant body twists from t = 0.
            R_po = meas.R_world_obj @ se3.so3_exp(meas.V_obj[3:] * t)
            p_po = meas.p_world_obj + meas.R_world_obj @ meas.V_obj[:3] * t
            R_pw = R_pw @ se3.so3_exp(V_w[3:] * t)
            p_pw = p_pw + R_pw @ V_w[:3] * t
            R_pc, p_pc = se3.compose(R_po, p_po, R_oc, p_oc)
            return se3.compose(*se3.inverse(R_pc, p_pc), R_pw, p_pw)

        return jax.vmap(one)(gs.R_obj_grasp, gs.p_obj_grasp, meas.R_world_wrist, meas.p_world_wrist, meas.V_wrist)

    V_h = meas.V_wrist.reshape(-1)
    fd = (grasp.hand_map(*wrist_in_grasp(h)).T @ V_h - grasp.hand_map(*wrist_in_grasp(-h)).T @ V_h) / (2 * h)
    np.testing.assert_allclose(law._hand_map_rate_times_twist(gs, *offs, meas), fd, atol=1e-6)


# --- eq. 9: the external-force estimate (choice 7) ----------------------------------------


@pytest.mark.parametrize("mode", [params.FEXT_IDEAL, params.FEXT_COMMANDED])
def test_external_force_estimate_recovers_the_true_wrench(mode):
    """If the object really accelerates as the estimate assumes, F_ext is recovered."""
    rng = np.random.default_rng(6)
    gs = bar_grasps()
    offs = random_offsets(rng, 2)
    g = params.make_gains(gs, fext_mode=mode, dtype=jnp.float64)
    meas = consistent_measurement(rng, gs, offs)
    r = jnp.asarray([0.0, 0.2, -0.1])
    cmd = random_command(rng, gs, meas, r=r)
    state = random_state(rng, gs)
    a = cmd.A_d if mode == params.FEXT_COMMANDED else state.acc_prev
    F_ext = jnp.asarray(rng.normal(size=6) * 5)
    V_pc = objects.twist_at_contact(r, meas.V_obj)
    g_b = objects.gravity_body(meas.R_world_obj, G_WORLD)
    F_hands = objects.inertia_at_contact(OBJ, r) @ a + objects.bias_at_contact(OBJ, r, V_pc, g_b) - F_ext
    W_S = grasp.grasp_matrix(gs)
    f = grasp.weighted_pinv(W_S, jnp.ones(gs.d)) @ F_hands
    F_w = (grasp.hand_map(*offs) @ jnp.asarray(gs.S) @ f).reshape(2, 6)
    out, _ = law.object_module(model(g, gs), state, meas.replace(F_wrist=F_w), cmd)
    np.testing.assert_allclose(out.F_ext_hat, F_ext, atol=1e-9)


# --- the internal-force PI (choice 6) -----------------------------------------------------


@pytest.mark.slow
def test_internal_force_measurement_and_clamped_integral():
    rng = np.random.default_rng(7)
    gs = bar_grasps()
    offs = (jnp.stack([jnp.eye(3)] * 2), jnp.zeros((2, 3)))
    g = params.make_gains(gs, int_limit=0.05, dtype=jnp.float64)
    meas = consistent_measurement(rng, gs, offs)
    # Measured wrenches: the load share plus a squeeze of 3 N along the bar (Y).
    squeeze = jnp.zeros(12).at[1].set(3.0).at[7].set(-3.0)
    F_w = grasp.weighted_pinv(grasp.grasp_matrix(gs), jnp.ones(12)) @ jnp.asarray(rng.normal(size=6)) + squeeze
    meas = meas.replace(F_wrist=F_w.reshape(2, 6))
    cmd = random_command(rng, gs, meas).replace(f_int_d=jnp.zeros(12))
    state = law.init_object_state(gs, jnp.float64)
    out, state = law.object_module(model(g, gs), state, meas, cmd)
    np.testing.assert_allclose(out.f_int_meas, squeeze, atol=1e-9)
    np.testing.assert_allclose(state.int_integral, -squeeze * DT, atol=1e-12)
    step = jax.jit(law.object_module)  # 200 cycles: eagerly, each would dispatch op by op
    for _ in range(200):
        out, state = step(model(g, gs), state, meas, cmd)
    np.testing.assert_allclose(np.abs(np.asarray(state.int_integral)[[1, 7]]), 0.05, atol=1e-12)  # clamped
    # The PI pushes against the squeeze: arm 1 pulls less along +Y than the load split asks.
    np.testing.assert_allclose(out.F_wrist_d[0, 1] - out.F_wrist_d[1, 1], 2 * (-0.2 * 3.0 - 0.6 * 0.05), atol=1e-9)


# --- the object loop with ideal arms --------------------------------------------------------


def test_object_returns_to_target_held_by_feedback_linearised_hands():
    """Rigid bar, gravity on, true object = nominal, two hands with task-space inertia H
    driven by eq. 16 in task space (F_a = H V̇_wd + F_wd). The measured wrist wrenches come
    from the coupled dynamics, so a wrong first external-force estimate (all sensors read
    zero at t = 0) decays by m/(m + H) per cycle. From a 5 mm, 0.02 rad offset the bar
    settles on the command."""
    gs = bar_grasps()
    g = params.make_gains(gs, dtype=jnp.float64)
    dt = 1e-3
    zero = jnp.zeros(6)
    cmd = law.Command(
        R_d=jnp.eye(3),
        p_d=jnp.array([0, 0, 1.0]),
        V_d=zero,
        A_d=zero,
        F_d=zero,
        f_int_d=jnp.zeros(12),
        r_obj_contact=jnp.zeros(3),
    )
    H = jnp.diag(jnp.array([2.0, 2.0, 2.0, 0.05, 0.05, 0.05]))  # each hand's task inertia
    A = jax.vmap(se3.adjoint_inv)(gs.R_obj_grasp, gs.p_obj_grasp)  # V_wi = A_i V_o (wrist = grasp)
    I_tot = objects.inertia_at_com(OBJ.mass, OBJ.inertia) + jnp.einsum("kji,jl,klm->im", A, H, A)

    def step(carry, _):
        R, p, V, F_w, st = carry
        R_pw, p_pw = jax.vmap(lambda R_oc, p_oc: se3.compose(R, p, R_oc, p_oc))(gs.R_obj_grasp, gs.p_obj_grasp)
        meas = law.Measurement(
            R_world_obj=R, p_world_obj=p, V_obj=V, R_world_wrist=R_pw, p_world_wrist=p_pw, V_wrist=A @ V, F_wrist=F_w
        )
        out, st = law.object_module(model(g, gs, dt), st, meas, cmd)
        F_a = out.Vdot_wrist_d @ H + out.F_wrist_d  # H symmetric
        rhs = jnp.einsum("kji,kj->i", A, F_a) - objects.bias_at_com(
            OBJ.mass, OBJ.inertia, V, objects.gravity_body(R, G_WORLD)
        )
        Vdot = jnp.linalg.solve(I_tot, rhs)
        F_w = F_a - (A @ Vdot) @ H  # what the wrist sensors read next cycle
        V = V + dt * Vdot
        R, p = R @ se3.so3_exp(dt * V[3:]), p + dt * (R @ V[:3])
        return (R, p, V, F_w, st), (p, se3.so3_log(R))

    R0 = se3.rot_x(jnp.asarray(0.02))
    init = (R0, jnp.array([0.005, 0.0, 1.0]), zero, jnp.zeros((2, 6)), law.init_object_state(gs, jnp.float64))
    _, (p_hist, w_hist) = jax.lax.scan(step, init, None, length=1500)
    assert np.all(np.isfinite(np.asarray(p_hist)))
    np.testing.assert_allclose(p_hist[-1], [0, 0, 1.0], atol=1e-5)
    np.testing.assert_allclose(w_hist[-1], 0.0, atol=1e-5)


# --- gradients, dtypes, jit and vmap ---------------------------------------------------------


def _module_fn(gs, meas, cmd, state):
    def f(kp, kv, q_weights, int_kp, V_obj, p_obj):
        g = params.make_gains(gs, dtype=jnp.float64).replace(kp=kp, kv=kv, q_weights=q_weights, int_kp=int_kp)
        out, st = law.object_module(model(g, gs), state, meas.replace(V_obj=V_obj, p_world_obj=p_obj), cmd)
        return jnp.concatenate([out.F_wrist_d.reshape(-1), out.Vdot_wrist_d.reshape(-1), st.int_integral])

    return f


@pytest.mark.slow
def test_object_module_gradients_match_finite_differences():
    rng = np.random.default_rng(8)
    gs = bar_grasps()
    offs = random_offsets(rng, 2)
    meas = consistent_measurement(rng, gs, offs)
    cmd = random_command(rng, gs, meas)
    f = _module_fn(gs, meas, cmd, random_state(rng, gs))
    args = (
        jnp.asarray([1500.0, 1400, 1300, 1600, 1700, 1650]),
        jnp.full(6, 20.0),
        jnp.asarray(np.exp(rng.uniform(-1, 1, 12))),
        jnp.full(12, 0.2),
        meas.V_obj,
        meas.p_world_obj,
    )
    w = jnp.asarray(rng.normal(size=f(*args).shape))
    check_grads(lambda *a: w @ f(*a), args, order=1, modes=("fwd", "rev"), atol=1e-6, rtol=1e-6, eps=1e-6)


def test_float32_and_float64_agree():
    rng = np.random.default_rng(9)
    gs = bar_grasps()
    offs = random_offsets(rng, 2)
    meas = consistent_measurement(rng, gs, offs)
    cmd = random_command(rng, gs, meas)
    state = random_state(rng, gs)
    to32 = lambda t: jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), t)  # noqa: E731
    g64 = params.make_gains(gs, dtype=jnp.float64)
    g32 = params.make_gains(gs, dtype=jnp.float32)
    gs32 = to32(gs)
    out64, _ = law.object_module(model(g64, gs), state, meas, cmd)
    model32 = law.LawModel(g32, to32(OBJ), gs32, to32(G_WORLD), DT)
    out32, _ = jax.jit(law.object_module)(model32, to32(state), to32(meas), to32(cmd))
    assert out32.F_wrist_d.dtype == jnp.float32
    scale = np.abs(np.asarray(out64.F_wrist_d)).max()
    np.testing.assert_allclose(out32.F_wrist_d, out64.F_wrist_d, atol=2e-5 * scale)


@pytest.mark.slow
def test_jit_does_not_recompile_and_vmap_equals_loop():
    rng = np.random.default_rng(10)
    gs = bar_grasps()
    offs = random_offsets(rng, 2)
    g = params.make_gains(gs, dtype=jnp.float64)
    traces = []

    def module(state, meas, cmd):
        traces.append(1)
        return law.object_module(model(g, gs), state, meas, cmd)

    jmod = jax.jit(module)
    worlds = []
    for _ in range(4):
        meas = consistent_measurement(rng, gs, offs)
        worlds.append((random_state(rng, gs), meas, random_command(rng, gs, meas)))
    loop = [jmod(*w)[0] for w in worlds]
    assert len(traces) == 1
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *worlds)
    batched, _ = jax.vmap(module)(*stacked)
    for i, one in enumerate(loop):
        np.testing.assert_allclose(batched.F_wrist_d[i], one.F_wrist_d, atol=1e-10)
        np.testing.assert_allclose(batched.Vdot_wrist_d[i], one.Vdot_wrist_d, atol=1e-10)


# --- the arm module (eq. 16) ------------------------------------------------------------------


def test_arm_module_realises_the_desired_wrist_acceleration_and_wrench():
    """Forward dynamics of the nominal arm under τ reproduce V̇_wd when the object pushes
    back with −F_wd: J q̈ + J̇ q̇ = V̇_wd."""
    rng = np.random.default_rng(12)
    gs = bar_grasps()
    g = params.make_gains(gs, dtype=jnp.float64)
    T_tool = np.eye(4)
    T_tool[2, 3] = 0.056
    a = arm_dh.puma560(T_link6_tool=T_tool, dtype=jnp.float64)
    q = jnp.array([0.3, 0.8, -2.0, 0.4, 0.9, -0.2])
    qd = jnp.asarray(rng.normal(size=6) * 0.3)
    Vdot_d = jnp.asarray(rng.normal(size=6) * 0.5)
    F_d = jnp.asarray(rng.normal(size=6) * 3)
    out = law.arm_module(g, a, q, qd, Vdot_d, F_d)
    assert not bool(out.saturated) and not bool(out.near_singular)
    J = a.body_jacobian(q)
    qdd = jnp.linalg.solve(a.mass_matrix(q), out.tau - a.bias(q, qd) - J.T @ F_d - arm.friction(a, qd, 1e-2))
    np.testing.assert_allclose(J @ qdd + a.jdot_qdot(q, qd), Vdot_d, atol=1e-8)


def test_arm_module_flags_the_wrist_singularity_and_stays_finite():
    gs = bar_grasps()
    g = params.make_gains(gs, dtype=jnp.float64)
    a = arm_dh.puma560(dtype=jnp.float64)
    q = jnp.array([0.3, 0.8, -2.0, 0.4, 0.0, -0.2])  # q5 = 0: wrist axes 4 and 6 align
    out = law.arm_module(g, a, q, jnp.zeros(6), jnp.ones(6), jnp.zeros(6))
    assert bool(out.near_singular)
    assert np.all(np.isfinite(np.asarray(out.tau))) and np.all(np.isfinite(np.asarray(out.qdd_d)))
