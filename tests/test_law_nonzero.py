"""Parts of the law that every shipped experiment leaves at zero or identity, each on a
case where it acts and its effect is known independently (tests/README.md lists them).

Unit-level and float64: no MJX program is compiled here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_law import DT, G_WORLD, OBJ, bar_grasps, model

from objimp_jax import arm, arm_dh, grasp, law, objects, params, se3

pytestmark = pytest.mark.usefixtures("_x64")


def _still_command(R_d, p_d, d, f_int_d=None, F_d=None, r=None):
    zero = jnp.zeros(6)
    return law.Command(
        R_d=R_d,
        p_d=p_d,
        V_d=zero,
        A_d=zero,
        F_d=zero if F_d is None else F_d,
        f_int_d=jnp.zeros(d) if f_int_d is None else f_int_d,
        r_obj_contact=jnp.zeros(3) if r is None else r,
    )


# --- Q ≠ I with the internal-force PI on: the steady load split in closed form ---------------


def _hold_with_ideal_hands(g, cmd, steps=1500, dt=1e-3):
    """The bar of experiment 1 held by two hands of task inertia H driven by eq. 16 in task
    space (as in test_law's return-to-target test; wrist = grasp frame), gravity on.
    Returns the last cycle's output and measured grasp components."""
    gs = bar_grasps()
    H = jnp.diag(jnp.array([2.0, 2.0, 2.0, 0.05, 0.05, 0.05]))
    A = jax.vmap(se3.adjoint_inv)(gs.R_obj_grasp, gs.p_obj_grasp)
    I_tot = objects.inertia_at_com(OBJ.mass, OBJ.inertia) + jnp.einsum("kji,jl,klm->im", A, H, A)

    def step(carry, _):
        R, p, V, F_w, st, _ = carry
        R_pw, p_pw = jax.vmap(lambda R_oc, p_oc: se3.compose(R, p, R_oc, p_oc))(gs.R_obj_grasp, gs.p_obj_grasp)
        meas = law.Measurement(
            R_world_obj=R, p_world_obj=p, V_obj=V, R_world_wrist=R_pw, p_world_wrist=p_pw, V_wrist=A @ V, F_wrist=F_w
        )
        out, st = law.object_module(model(g, gs, dt), st, meas, cmd)
        F_a = out.Vdot_wrist_d @ H + out.F_wrist_d
        rhs = jnp.einsum("kji,kj->i", A, F_a) - objects.bias_at_com(
            OBJ.mass, OBJ.inertia, V, objects.gravity_body(R, G_WORLD)
        )
        Vdot = jnp.linalg.solve(I_tot, rhs)
        F_w = F_a - (A @ Vdot) @ H
        V = V + dt * Vdot
        R, p = R @ se3.so3_exp(dt * V[3:]), p + dt * (R @ V[:3])
        return (R, p, V, F_w, st, out.f_meas), None

    init = (
        se3.rot_x(jnp.asarray(0.01)),
        jnp.array([0.003, 0.0, 1.0]),
        jnp.zeros(6),
        jnp.zeros((2, 6)),
        law.init_object_state(gs, jnp.float64),
        jnp.zeros(gs.d),
    )
    (R, p, V, _, st, f_meas), _ = jax.lax.scan(step, init, None, length=steps)
    return R, p, V, st, f_meas


def test_weighted_split_holds_with_the_internal_pi_on():
    """Q = diag(1·I_6, 4·I_6), PI on (0.5, 30 1/s: settled in 1.5 s), a commanded squeeze of 3 N along the bar:
    the bar settles on its command and the hands' measured grasp components settle on the
    least-fᵀQf split of its weight, solved by hand (arm 1 at y = −a carries
    f₁z = mg (q₂ + 2ca²)/(q₁ + q₂ + 4ca²), c = q₁q₂/(q₁+q₂); the two wrist moments about x
    share a(f₁z − f₂z) as q₂ : q₁), plus the squeeze. An internal-force projector that
    ignored Q would read the uneven split as internal force and the PI would undo it."""
    gs = bar_grasps()
    q1, q2 = 1.0, 4.0
    g = params.make_gains(gs, q_weights=(q1, q2), int_kp=0.5, int_ki=30.0, dtype=jnp.float64)
    squeeze = jnp.zeros(12).at[1].set(3.0).at[7].set(-3.0)
    cmd = _still_command(jnp.eye(3), jnp.array([0.0, 0.0, 1.0]), gs.d, f_int_d=squeeze)
    _, p, V, _, f_meas = _hold_with_ideal_hands(g, cmd)
    mg, a = float(OBJ.mass) * 9.81, 0.49
    c = q1 * q2 / (q1 + q2)
    f1z = mg * (q2 + 2 * c * a**2) / (q1 + q2 + 4 * c * a**2)
    T = a * (2 * f1z - mg)  # the wrist moments' sum about x that levels the bar
    want = np.zeros(12)
    want[[1, 2, 3]] = [3.0, f1z, T * q2 / (q1 + q2)]
    want[[7, 8, 9]] = [-3.0, mg - f1z, T * q1 / (q1 + q2)]
    assert f1z > 0.7 * mg  # far from the equal split (measured 0.76 mg)
    # measured after 1.5 s: 4.8e-7 N from the closed form, the bar 7.5e-10 m from its command
    # and 1.1e-7 (m/s, rad/s) in its twist
    np.testing.assert_allclose(np.asarray(f_meas), want, atol=2e-6)
    np.testing.assert_allclose(np.asarray(p), [0.0, 0.0, 1.0], atol=4e-9)
    np.testing.assert_allclose(np.asarray(V), 0.0, atol=4e-7)


# --- the ideal inertia I_d off its principal axes and the ideal mass m_d ≠ 1 ----------------


def test_ideal_object_obeys_eulers_equations_off_its_principal_axes():
    """I_d = R diag(0.3, 0.7, 1.9) Rᵀ (a full matrix), m_d = 2.5 kg, ω off every axis, an
    applied wrench: eq. 11 solved gives v̇ = f/m_d − ω × v and, in I_d's principal axes,
    Euler's equations I₁ω̇₁ = τ₁ + (I₂ − I₃)ω₂ω₃ (and cyclic), evaluated here directly."""
    rng = np.random.default_rng(21)
    R = np.asarray(se3.so3_exp(jnp.asarray([0.4, -0.7, 0.9])))
    moments = np.array([0.3, 0.7, 1.9])
    g = params.make_gains(bar_grasps(), ideal_mass=2.5, ideal_inertia=R @ np.diag(moments) @ R.T, dtype=jnp.float64)
    V = rng.normal(size=6) * 2.0
    E, F_imp = rng.normal(size=6), rng.normal(size=6)
    got = np.asarray(law.ideal_acceleration(g, jnp.asarray(V), jnp.asarray(E), jnp.asarray(F_imp)))
    v, w = V[:3], V[3:]
    F = E + F_imp
    I1, I2, I3 = moments
    wp, tp = R.T @ w, R.T @ F[3:]  # principal axes
    wdot_p = np.array(
        [
            (tp[0] + (I2 - I3) * wp[1] * wp[2]) / I1,
            (tp[1] + (I3 - I1) * wp[2] * wp[0]) / I2,
            (tp[2] + (I1 - I2) * wp[0] * wp[1]) / I3,
        ]
    )
    np.testing.assert_allclose(got[3:], R @ wdot_p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got[:3], F[:3] / 2.5 - np.cross(w, v), rtol=1e-12, atol=1e-12)
    # The gyroscopic term is not small here: without it ω̇ would be off by more than 10 %.
    gyro = np.linalg.solve(R @ np.diag(moments) @ R.T, np.cross(w, R @ np.diag(moments) @ R.T @ w))
    assert np.linalg.norm(gyro) > 0.1 * np.linalg.norm(got[3:])


# --- the commanded environment wrench F_d on a tilted bar ------------------------------------


def test_commanded_contact_wrench_is_read_in_world_axes_about_c_on_a_tilted_bar():
    """The bar tilted by 0.3 rad about x and 0.2 rad about z, C off the centre of mass, at
    rest on its command, with sensors that read hands balancing weight and an environment
    that pushes exactly with the commanded F_d (world axes, about C): the external-force
    error E_ext vanishes, so the ideal object does not accelerate, and the hands are asked
    for the wrench that balances weight and F_d, both taken to O by hand
    (f_O = Rᵀf, τ_O = Rᵀτ_C + r × Rᵀf)."""
    gs = bar_grasps()
    g = params.make_gains(gs, fext_mode=params.FEXT_COMMANDED, dtype=jnp.float64)
    R = np.asarray(se3.rot_x(jnp.asarray(0.3)) @ se3.rot_z(jnp.asarray(0.2)))
    p_o, r = np.array([0.1, -0.2, 0.8]), np.array([0.02, 0.1, -0.03])
    F_d = np.array([1.0, -2.0, 10.0, 0.3, -0.2, 0.1])
    f_b = R.T @ F_d[:3]
    F_ext_o = np.concatenate([f_b, R.T @ F_d[3:] + np.cross(r, f_b)])
    weight = np.concatenate([-float(OBJ.mass) * (R.T @ np.asarray(G_WORLD)), np.zeros(3)])
    F_hands_o = weight - F_ext_o  # at rest: hands + environment + gravity = 0
    f = grasp.weighted_pinv(grasp.grasp_matrix(gs), jnp.ones(gs.d)) @ jnp.asarray(F_hands_o)
    R_pw, p_pw = jax.vmap(lambda R_oc, p_oc: se3.compose(jnp.asarray(R), jnp.asarray(p_o), R_oc, p_oc))(
        gs.R_obj_grasp, gs.p_obj_grasp
    )
    meas = law.Measurement(
        R_world_obj=jnp.asarray(R),
        p_world_obj=jnp.asarray(p_o),
        V_obj=jnp.zeros(6),
        R_world_wrist=R_pw,
        p_world_wrist=p_pw,
        V_wrist=jnp.zeros((2, 6)),
        F_wrist=f.reshape(2, 6),  # wrist = grasp frame
    )
    cmd = _still_command(jnp.asarray(R), jnp.asarray(p_o + R @ r), gs.d, F_d=jnp.asarray(F_d), r=jnp.asarray(r))
    out, _ = law.object_module(model(g, gs), law.init_object_state(gs, jnp.float64), meas, cmd)
    np.testing.assert_allclose(np.asarray(out.delta), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(out.F_ext_hat), F_ext_o, atol=1e-10)
    np.testing.assert_allclose(np.asarray(out.Vdot_c_d), 0.0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(out.F_net_d), F_hands_o, atol=1e-10)
    # The tilt is what is tested: read in the bar's axes, F_d would differ by several N.
    assert np.abs(f_b - F_d[:3]).max() > 2.0


# --- the external-force estimate's low-pass (fext_filter_tau > 0) ---------------------------


def test_external_force_filter_is_a_first_order_lag_of_its_time_constant():
    """A constant raw estimate F (the bar at rest, fext_mode="commanded") through the filter
    with τ = 50 ms from zero: after n object cycles F̂ = F (1 − (τ/(τ+dt))ⁿ), and after one
    time constant within 2 % of F of the continuous lag's F (1 − e⁻¹); the hands' net
    wrench follows the filtered estimate. τ = 0 passes the raw estimate."""
    gs = bar_grasps()
    rng = np.random.default_rng(22)
    tau = 0.05
    g = params.make_gains(gs, fext_mode=params.FEXT_COMMANDED, fext_filter_tau=tau, dtype=jnp.float64)
    I3 = jnp.eye(3)
    R_pw, p_pw = jax.vmap(lambda R_oc, p_oc: se3.compose(I3, jnp.zeros(3), R_oc, p_oc))(gs.R_obj_grasp, gs.p_obj_grasp)
    F_w = jnp.asarray(rng.normal(size=(2, 6)) * 3)
    meas = law.Measurement(
        R_world_obj=I3, p_world_obj=jnp.zeros(3), V_obj=jnp.zeros(6), R_world_wrist=R_pw,
        p_world_wrist=p_pw, V_wrist=jnp.zeros((2, 6)), F_wrist=F_w,
    )  # fmt: skip
    cmd = _still_command(I3, jnp.zeros(3), gs.d)
    raw, _ = law.object_module(
        model(g.replace(fext_filter_tau=jnp.asarray(0.0)), gs), law.init_object_state(gs, jnp.float64), meas, cmd
    )
    weight = np.concatenate([-float(OBJ.mass) * np.asarray(G_WORLD), np.zeros(3)])
    F_raw = weight - np.asarray(grasp.wrist_to_net_map(gs, jnp.stack([I3, I3]), jnp.zeros((2, 3))) @ F_w.reshape(-1))
    np.testing.assert_allclose(np.asarray(raw.F_ext_hat), F_raw, atol=1e-12)

    def cycle(st, _):
        out, st = law.object_module(model(g, gs), st, meas, cmd)
        return st, (out.F_ext_hat, out.F_net_d)

    n = 60
    _, (hist, net) = jax.lax.scan(cycle, law.init_object_state(gs, jnp.float64), None, length=n)
    beta = tau / (tau + DT)
    want = F_raw[None, :] * (1 - beta ** np.arange(1, n + 1))[:, None]
    np.testing.assert_allclose(np.asarray(hist), want, rtol=1e-12, atol=1e-12)
    # F_net_d = Q_O − F̂ + I_O I_od⁻¹ F̂ (eq. 15's braces at rest, r = 0): the real object's
    # inertia over the ideal one's, diag(0.5, 0.5, 0.5, 0.04, 0.001, 0.04) here.
    ratio = np.array([0.5, 0.5, 0.5, 0.04, 0.001, 0.04])
    np.testing.assert_allclose(np.asarray(net), weight[None, :] - (1 - ratio) * np.asarray(hist), atol=1e-12)
    one_tau = round(tau / DT)  # 23 cycles = 50.6 ms
    cont = F_raw * (1 - np.exp(-one_tau * DT / tau))
    # discrete against continuous lag: measured 0.6 % of F (dt/τ = 4.4 %)
    np.testing.assert_allclose(np.asarray(hist[one_tau - 1]), cont, atol=0.02 * np.abs(F_raw).max())


# --- the damped least-squares inverse below its threshold (dls_lambda, sigma_threshold) -----


def test_damped_inverse_near_the_wrist_singularity_matches_its_svd_form():
    """Near the PUMA's wrist singularity (q₅ = 4 mrad, σ_min below σ₀ = 0.02) the arm
    module's inverse is V diag(σᵢ/(σᵢ² + λ²)) Uᵀ with λ² = λ_max² (1 − (σ_min/σ₀)²), from
    numpy's SVD of J; above σ₀ it is J⁻¹."""
    g = params.make_gains(bar_grasps(), dls_lambda=0.05, sigma_threshold=0.02, dtype=jnp.float64)
    a = arm_dh.puma560(dtype=jnp.float64)
    for q5, damped in ((0.004, True), (0.8, False)):
        q = jnp.array([0.3, 0.8, -2.0, 0.4, q5, -0.2])
        J = a.body_jacobian(q)
        U, s, Vt = np.linalg.svd(np.asarray(J))
        s_min = float(arm.min_singular_value(J))
        np.testing.assert_allclose(s_min, s[-1], rtol=1e-9)
        assert (s_min < 0.02) == damped
        lam2 = 0.05**2 * (1 - (s_min / 0.02) ** 2) if damped else 0.0
        want = Vt.T @ np.diag(s / (s**2 + lam2)) @ U.T
        got = np.asarray(law.damped_pinv(J, jnp.asarray(s_min), g))
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
        if damped:  # the damping acts: the exact inverse is over 10 times larger along σ_min
            assert np.abs(np.linalg.inv(np.asarray(J))).max() > 10 * np.abs(got).max()


# --- the free motion of non-rigid grasps (null_damping, A_Id of eq. 12) ----------------------


def test_free_hand_motion_is_damped_at_null_damping():
    """Point contacts with the hands turning freely about them: in the directions the grasp
    leaves free, the wrists' desired accelerations seen at the grasp frames are
    −null_damping × (hand twist − object twist) there (choice 8), whatever the object's
    command; the rigid grasp has none."""
    from test_law import consistent_measurement, mixed_grasps, random_command, random_offsets, random_state

    rng = np.random.default_rng(23)
    gs = mixed_grasps(rng)
    offs = random_offsets(rng, gs.k)
    meas = consistent_measurement(rng, gs, offs, free_rates=1.0)
    cmd = random_command(rng, gs, meas)
    S = np.asarray(gs.S)
    N_S = np.eye(6 * gs.k) - S @ S.T
    Wh = np.asarray(grasp.hand_map(*offs))
    rel = Wh.T @ np.asarray(meas.V_wrist).reshape(-1) - np.asarray(law._object_twist_at_grasps(gs, meas.V_obj))
    assert np.abs(N_S @ rel).max() > 0.1  # the hands do move freely
    for c in (20.0, 55.0):
        g = params.make_gains(gs, null_damping=c, dtype=jnp.float64)
        out, _ = law.object_module(model(g, gs), random_state(rng, gs), meas, cmd)
        free = N_S @ (
            Wh.T @ np.asarray(out.Vdot_wrist_d).reshape(-1)
            + np.asarray(law._hand_map_rate_times_twist(gs, *offs, meas))
        )
        np.testing.assert_allclose(free, -c * (N_S @ rel), atol=1e-9)


# --- the torque limits (tau_max): the clip and its flag --------------------------------------


def test_arm_module_clips_each_torque_at_its_limit_and_flags_it():
    """A desired wrist wrench beyond what the PUMA's joints can give: each joint's torque is
    the unclipped M q̈_d + h + Jᵀ F_wd + friction (evaluated here) clipped to ±tau_max, the
    joints within their limit untouched, and ``saturated`` is raised."""
    g = params.make_gains(bar_grasps(), dtype=jnp.float64)
    a = arm_dh.puma560(dtype=jnp.float64)
    q = jnp.array([0.3, 0.8, -2.0, 0.4, 0.9, -0.2])
    qd = jnp.array([0.1, -0.2, 0.3, 0.0, 0.2, -0.1])
    Vdot_d = jnp.array([0.2, -0.1, 0.3, 0.5, 0.1, -0.4])
    F_d = jnp.array([0.0, 0.0, 400.0, 0.0, 0.0, 0.0])
    out = law.arm_module(g, a, q, qd, Vdot_d, F_d)
    J = a.body_jacobian(q)
    tau = np.asarray(a.mass_matrix(q) @ out.qdd_d + a.bias(q, qd) + J.T @ F_d + arm.friction(a, qd, 1e-2))
    lim = np.asarray(a.tau_max)
    over = np.abs(tau) > lim
    assert over.any() and not over.all()
    np.testing.assert_allclose(np.asarray(out.tau), np.clip(tau, -lim, lim), rtol=1e-12, atol=1e-9)
    assert bool(out.saturated)
    within = law.arm_module(g, a, q, qd, Vdot_d, F_d / 400.0)
    assert not bool(within.saturated)
