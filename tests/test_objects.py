"""Object dynamics (eq. 7–9): against the MuJoCo C engine, between O and C, and energy."""

from __future__ import annotations

import jax.numpy as jnp
import mujoco
import numpy as np

from objimp_jax import objects, se3

RNG = np.random.default_rng(11)
MASS, INERTIA = 0.5, np.diag([0.04, 0.001, 0.04])
OBJ = objects.ObjectParams(mass=jnp.asarray(MASS), inertia=jnp.asarray(INERTIA))
G = np.array([0.0, 0.0, -9.81])

FREE_BODY = """
<mujoco>
  <option gravity="0 0 -9.81" integrator="Euler"/>
  <worldbody>
    <body name="bar">
      <freejoint/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="0.04 0.001 0.04"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_newton_euler_at_com_matches_mujoco():
    """Body-frame acceleration from eq. 7 equals MuJoCo's free-body dynamics under a wrench."""
    m = mujoco.MjModel.from_xml_string(FREE_BODY)
    d = mujoco.MjData(m)
    for _ in range(5):
        R = np.asarray(se3.so3_exp(jnp.asarray(RNG.normal(size=3))))
        quat = np.asarray(se3.rot_to_quat(jnp.asarray(R)))
        v_body, w_body = RNG.normal(size=3), RNG.normal(size=3) * 3
        F_body = RNG.normal(size=6)
        d.qpos[:3], d.qpos[3:] = RNG.normal(size=3), quat
        # MuJoCo's free joint: linear velocity in world axes, angular velocity in body axes.
        d.qvel[:3], d.qvel[3:] = R @ v_body, w_body
        d.xfrc_applied[1, :3] = R @ F_body[:3]  # world force at the centre of mass
        d.xfrc_applied[1, 3:] = R @ F_body[3:]  # world torque
        mujoco.mj_forward(m, d)
        a_world, wdot_body = d.qacc[:3], d.qacc[3:]
        V = jnp.concatenate([jnp.asarray(v_body), jnp.asarray(w_body)])
        Vdot = np.asarray(objects.acceleration_at_com(OBJ, V, objects.gravity_body(jnp.asarray(R), G), F_body))
        # Body linear velocity v_b = Rᵀ v_w, so v̇_b = Rᵀ a_w − ω × v_b.
        np.testing.assert_allclose(Vdot[:3], R.T @ a_world - np.cross(w_body, v_body), atol=1e-9)
        np.testing.assert_allclose(Vdot[3:], wdot_body, atol=1e-9)


def test_dynamics_at_contact_point_equal_dynamics_at_com():
    """Eq. 8–9 at C are eq. 7 at O rewritten: I_O V̇_pc + Q_O = Ĩ_O V̇_po + Q̃_O."""
    for _ in range(10):
        r = jnp.asarray(RNG.normal(size=3) * 0.3)
        V_pc, Vdot_pc = jnp.asarray(RNG.normal(size=6)), jnp.asarray(RNG.normal(size=6))
        g_b = jnp.asarray(RNG.normal(size=3))
        Ad = objects.offset_adjoint(r)
        V_po, Vdot_po = Ad @ V_pc, Ad @ Vdot_pc
        lhs = objects.inertia_at_contact(OBJ, r) @ Vdot_pc + objects.bias_at_contact(OBJ, r, V_pc, g_b)
        rhs = objects.inertia_at_com(OBJ.mass, OBJ.inertia) @ Vdot_po + objects.bias_at_com(
            OBJ.mass, OBJ.inertia, V_po, g_b
        )
        np.testing.assert_allclose(lhs, rhs, atol=1e-12)
        np.testing.assert_allclose(objects.twist_at_contact(r, V_po), V_pc, atol=1e-12)
        # The point C moves with v_o + ω × r.
        np.testing.assert_allclose(V_pc[:3], V_po[:3] + np.cross(V_po[3:], r), atol=1e-12)


def test_gyroscopic_terms_do_no_work():
    """Vᵀ Q̃_O = −m vᵀ g: only gravity does work (kinetic energy balance)."""
    for _ in range(10):
        V, g_b = jnp.asarray(RNG.normal(size=6)), jnp.asarray(RNG.normal(size=3))
        Q = objects.bias_at_com(OBJ.mass, OBJ.inertia, V, g_b)
        np.testing.assert_allclose(V @ Q, -MASS * V[:3] @ g_b, rtol=1e-10)


def test_gravity_is_expressed_in_the_body_frame():
    R = np.asarray(se3.rot_x(jnp.asarray(np.pi / 2)))
    g_b = objects.gravity_body(jnp.asarray(R), jnp.asarray(G))
    np.testing.assert_allclose(g_b, [0.0, -9.81, 0.0], atol=1e-12)
