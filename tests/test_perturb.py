"""Plant perturbations on the MJX model, checked against MuJoCo's C engine given the same
model change: centre of mass, grasp offsets (the weld's error), link masses (M(q)),
friction; the identity perturbation; the controller keeps its nominal models."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from objimp_jax import controller, perturb, plant, se3
from objimp_jax.experiments import paper


@functools.cache
def _scene():
    return plant.load_scene("dual_bar", coulomb_scale=1.0)  # with its Coulomb friction


@pytest.fixture(scope="module")
def scene():
    return _scene()


@pytest.fixture(scope="module")
def mx(scene):
    return mjx.put_model(scene.model)


@functools.cache
def _mass_matrix():
    """Jitted M(q) and body positions of an MJX model (no constraints: cheap to compile)."""

    def f(m, qpos):
        d = mjx.make_data(m).replace(qpos=qpos)
        d = mjx.crb(m, mjx.com_pos(m, mjx.kinematics(m, d)))
        return mjx.full_m(m, d), d.xipos, d.xpos, d.xmat

    return jax.jit(f)


def _c_copy(scene, mx_p):
    """A C model carrying the perturbed MJX model's masses, frames and equalities."""
    m = mujoco.MjModel.from_xml_path(str(__import__("scenes").scene_path(scene.name)))
    for name in ("body_mass", "body_inertia", "body_ipos", "eq_data", "dof_damping", "dof_frictionloss"):
        getattr(m, name)[:] = np.asarray(getattr(mx_p, name))
    # The compiler marks bodies whose inertial frame is their body frame (the object's, in
    # the scene) and the C engine then skips it; after a centre-of-mass shift it is not.
    m.body_sameframe[:] = 0
    return m


def test_identity_perturbation_leaves_the_model_unchanged(scene, mx):
    out = perturb.apply(mx, scene, perturb.nominal(scene, jnp.float64))
    for a, b in zip(jax.tree_util.tree_leaves(mx), jax.tree_util.tree_leaves(out), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_quat_exp_is_the_rotation_of_its_vector():
    w = jnp.array([0.1, -0.2, 0.05])
    np.testing.assert_allclose(se3.quat_to_rot(perturb.quat_exp(w)), se3.so3_exp(w), atol=1e-14)
    np.testing.assert_array_equal(perturb.quat_exp(jnp.zeros(3)), [1.0, 0.0, 0.0, 0.0])


@pytest.mark.slow
def test_com_shift_moves_the_plants_centre_of_mass_not_the_controllers(scene, mx):
    offset = jnp.array([0.01, -0.02, 0.005])
    mx_p = perturb.shift_com(mx, scene, offset)
    b = scene.obj_body
    np.testing.assert_allclose(mx_p.body_ipos[b], mx.body_ipos[b] + offset, atol=1e-15)
    others = np.delete(np.arange(scene.model.nbody), b)
    np.testing.assert_array_equal(mx_p.body_ipos[others], mx.body_ipos[others])
    # The plant's centre of mass is where the C engine puts it for the same model change:
    # the body frame plus the offset, in the body's axes.
    _, xipos, xpos, xmat = _mass_matrix()(mx_p, jnp.asarray(scene.home_qpos))
    m_c = _c_copy(scene, mx_p)
    d_c = mujoco.MjData(m_c)
    d_c.qpos[:] = scene.home_qpos
    mujoco.mj_forward(m_c, d_c)
    np.testing.assert_allclose(xipos[b], d_c.xipos[b], atol=1e-12)
    np.testing.assert_allclose(xipos[b], xpos[b] + xmat[b] @ offset, atol=1e-12)
    # The controller is built from the scene: its object model is the nominal one.
    exp = paper.get("fig4")
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene), controller.Timing(), jnp.float64)
    np.testing.assert_array_equal(ctrl.obj.mass, scene.nominal.obj.mass)
    np.testing.assert_array_equal(ctrl.obj.inertia, scene.nominal.obj.inertia)


def _weld_error(m: mujoco.MjModel, qpos: np.ndarray, eq: int) -> np.ndarray:
    """(6,) the C engine's constraint violation of equality ``eq`` (position, rotation)."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    rows = [i for i in range(d.nefc) if d.efc_type[i] == mujoco.mjtConstraint.mjCNSTR_EQUALITY and d.efc_id[i] == eq]
    return d.efc_pos[rows]


def test_grasp_offset_moves_the_weld_target_by_the_offset(scene, mx):
    dpos = jnp.array([[0.002, -0.001, 0.003], [0.0, 0.0, 0.0]])
    drot = jnp.array([[0.0, 0.02, -0.01], [0.0, 0.0, 0.0]])
    mx_p = perturb.offset_grasps(mx, scene, dpos, drot)
    eqs = perturb._grasp_eqs(scene)
    e0, e1 = eqs[0].eq, eqs[1].eq
    np.testing.assert_allclose(mx_p.eq_data[e0, 3:6], mx.eq_data[e0, 3:6] + dpos[0], atol=1e-15)
    R_old = se3.quat_to_rot(jnp.asarray(mx.eq_data[e0, 6:10]))
    R_new = se3.quat_to_rot(mx_p.eq_data[e0, 6:10])
    np.testing.assert_allclose(R_new, se3.so3_exp(drot[0]) @ R_old, atol=1e-12)
    np.testing.assert_array_equal(mx_p.eq_data[e1], mx.eq_data[e1])  # zero offset: untouched
    # At the home pose the nominal weld holds; the offset one is violated by the offset.
    nominal = _weld_error(scene.model, scene.home_qpos, e0)
    moved = _weld_error(_c_copy(scene, mx_p), scene.home_qpos, e0)
    assert np.abs(nominal).max() < 1e-6
    np.testing.assert_allclose(np.linalg.norm(moved[:3]), np.linalg.norm(dpos[0]), rtol=1e-3)
    # MuJoCo's rotation residual is the error quaternion's vector part: sin(angle / 2).
    np.testing.assert_allclose(np.linalg.norm(moved[3:]), np.sin(np.linalg.norm(drot[0]) / 2), rtol=1e-3)


def test_moved_grasps_start_held(scene, mx):
    """The plant starts with its hands where the moved grasps put them: every weld holds at
    t = 0 (the C engine's residual), the object has not moved; no offset, no change."""
    p = perturb.nominal(scene, jnp.float64).replace(
        grasp_pos=jnp.array([[0.0004, -0.0003, 0.0002], [-0.0002, 0.0001, 0.0005]]),
        grasp_rot=jnp.array([[0.004, -0.002, 0.003], [0.0, 0.003, -0.004]]),
    )
    q0 = jnp.asarray(scene.home_qpos)
    q = np.asarray(jax.jit(lambda p: perturb.held_home(scene, q0, p))(p))
    m_c = _c_copy(scene, perturb.apply(mx, scene, p))
    for g in perturb._grasp_eqs(scene):
        before, after = _weld_error(m_c, scene.home_qpos, g.eq), _weld_error(m_c, q, g.eq)
        assert np.abs(before).max() > 1e-4 and np.abs(after).max() < 1e-9, (before, after)
    obj = np.arange(scene.obj_qpos_adr, scene.obj_qpos_adr + 7)
    np.testing.assert_array_equal(q[obj], scene.home_qpos[obj])
    assert 1e-4 < np.abs(q - scene.home_qpos).max() < 0.05
    np.testing.assert_array_equal(perturb.held_home(scene, q0, perturb.nominal(scene, jnp.float64)), q0)


def test_link_masses_change_the_mass_matrix_as_the_c_engine_does(scene, mx):
    rng = np.random.default_rng(0)
    f = jnp.asarray(rng.uniform(0.7, 1.4, (scene.k, scene.n_joints)))
    mx_p = perturb.scale_links(mx, scene, f)
    q = scene.home_qpos.copy()
    for a in scene.arms:
        q[a.qpos_adr] += rng.uniform(-0.3, 0.3, 6)
    M, *_ = _mass_matrix()(mx_p, jnp.asarray(q))
    M_nom, *_ = _mass_matrix()(mx, jnp.asarray(q))

    def full_m(m_c):
        d_c = mujoco.MjData(m_c)
        d_c.qpos[:] = q
        mujoco.mj_forward(m_c, d_c)
        out = np.zeros((m_c.nv, m_c.nv))
        mujoco.mj_fullM(m_c, d_c, out)
        return out

    # The change of M(q) is the C engine's for the same model change. (MJX's and the C
    # engine's nominal M differ by a constant 0.008 kg m^2 on joints 2-3 of each arm, with
    # or without a perturbation; the difference cancels it.)
    np.testing.assert_allclose(M - M_nom, full_m(_c_copy(scene, mx_p)) - full_m(scene.model), atol=1e-10)
    # One factor on all of arm 0's links scales its joint-space inertia, armature aside
    # (the flange and sensor bodies, 1e-7 kg, are not links); arm 1 is untouched.
    g = jnp.ones((scene.k, scene.n_joints)).at[0].set(1.3)
    M0, *_ = _mass_matrix()(mx, jnp.asarray(q))
    M1, *_ = _mass_matrix()(perturb.scale_links(mx, scene, g), jnp.asarray(q))
    i0, i1 = np.ix_(scene.arms[0].dof_adr, scene.arms[0].dof_adr), np.ix_(scene.arms[1].dof_adr, scene.arms[1].dof_adr)
    arm = np.diag(scene.model.dof_armature[scene.arms[0].dof_adr])
    np.testing.assert_allclose(M1[i0], 1.3 * (M0[i0] - arm) + arm, atol=1e-6)
    np.testing.assert_array_equal(M1[i1], M0[i1])
    assert not np.allclose(M1[i0], M0[i0])


def test_friction_scales_the_arm_joints_only(scene, mx):
    d = jnp.full((scene.k, 6), 1.5).at[1, 2].set(0.0)
    fl = jnp.full((scene.k, 6), 2.0)
    mx_p = perturb.scale_friction(mx, scene, d, fl)
    a0, a1 = scene.arms[0].dof_adr, scene.arms[1].dof_adr
    np.testing.assert_allclose(mx_p.dof_damping[a0], 1.5 * mx.dof_damping[a0])
    assert mx_p.dof_damping[a1[2]] == 0.0
    np.testing.assert_allclose(mx_p.dof_frictionloss[a1], 2.0 * mx.dof_frictionloss[a1])
    obj = np.arange(scene.obj_dof_adr, scene.obj_dof_adr + 6)
    np.testing.assert_array_equal(mx_p.dof_damping[obj], mx.dof_damping[obj])


def test_perturbations_vmap_over_worlds(scene, mx):
    p = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), perturb.nominal(scene, jnp.float64))
    p = p.replace(object_com=p.object_com.at[1].set(jnp.array([0.0, 0.0, 0.01])))
    ipos = jax.vmap(lambda q: perturb.apply(mx, scene, q).body_ipos)(p)
    np.testing.assert_array_equal(ipos[0], mx.body_ipos)
    expected = np.asarray(mx.body_ipos[scene.obj_body]) + np.array([0.0, 0.0, 0.01])
    np.testing.assert_allclose(ipos[1, scene.obj_body], expected)
