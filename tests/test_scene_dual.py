"""scenes/dual_bar.xml and scenes/dual_bar_scale.xml: names, grasps, placement, statics."""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from objimp_jax.scenes import known_scenes, scene_path

DUAL_SCENES = ("dual_bar", "dual_bar_scale")
SIDES = ("left", "right")
N_ARM_DOF = 12  # left_j1..j6, right_j1..j6 come first in qpos and qvel

BAR_MASS = 0.5
BAR_INERTIA = (0.04, 0.001, 0.04)
HALF_WEIGHT = BAR_MASS * 9.81 / 2
GRAVITY_Z = -9.81

# Documented placement (scenes/README.md, scenes/_placement.py).
BASE_HALF_DISTANCE = 1.085
BAR_HEIGHT = 0.70
HOME_MIN_SIGMA = 0.24  # wrist Jacobian, at home (0.229 is the minimum over the task)
HOME_MIN_LIMIT_DEG = 42.0  # at home (41.3 deg is the minimum over the task)

WELD_TOL = 1e-9
MJX_TOL = 1e-8


def _load(name: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(scene_path(name)))


@pytest.fixture(scope="module", params=DUAL_SCENES)
def model(request) -> mujoco.MjModel:
    return _load(request.param)


@pytest.fixture(scope="module")
def scale_model() -> mujoco.MjModel:
    return _load("dual_bar_scale")


def _home(model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return data


def _holding_ctrl(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Motor torques for static equilibrium at the current pose: each arm's own gravity
    plus half the bar's weight, pushed up at its ft origin (the grasps are symmetric
    about the bar centre, so this balances the bar with zero internal wrench)."""
    ctrl = data.qfrc_bias[:N_ARM_DOF].copy()
    jacp = np.zeros((3, model.nv))
    for side in SIDES:
        mujoco.mj_jacSite(model, data, jacp, None, model.site(f"{side}_ft").id)
        ctrl += jacp[:, :N_ARM_DOF].T @ np.array([0.0, 0.0, HALF_WEIGHT])
    return ctrl


def _simulate(model: mujoco.MjModel, data: mujoco.MjData, seconds: float) -> None:
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)


def test_known_scenes_lists_the_dual_scenes_not_the_fragment():
    assert set(DUAL_SCENES) <= set(known_scenes())
    assert "_dual_bar_world" not in known_scenes()


@pytest.mark.parametrize("name", DUAL_SCENES)
def test_loads_by_relative_path(name, monkeypatch):
    """Regression: with the arm's <model> asset declared inside the included fragment,
    mujoco 4.0.1 looked for 'scenes/scenes/puma560.xml' when loaded by a relative path."""
    monkeypatch.chdir(scene_path(name).parent.parent)
    mujoco.MjModel.from_xml_path(f"scenes/{name}.xml")


def test_names(model):
    for side in SIDES:
        for i in range(1, 7):
            model.joint(f"{side}_j{i}")
            model.actuator(f"{side}_m{i}")
            model.body(f"{side}_link{i}")
        for body in ("base", "flange", "ft_sensor"):
            model.body(f"{side}_{body}")
        for site in ("wrist", "ft"):
            model.site(f"{side}_{site}")
        model.sensor(f"{side}_ft_force")
        model.sensor(f"{side}_ft_torque")
        model.site(f"grasp_{side}")
        assert model.equality(f"weld_{side}").type == mujoco.mjtEq.mjEQ_WELD
    model.body("bar")
    model.site("bar_centre")
    assert model.joint("bar_free").type == mujoco.mjtJoint.mjJNT_FREE
    assert model.nu == N_ARM_DOF
    assert model.neq == 2
    # Arm dofs first, then the bar.
    np.testing.assert_array_equal(model.jnt_dofadr[:N_ARM_DOF], np.arange(N_ARM_DOF))
    assert model.joint("bar_free").dofadr[0] == N_ARM_DOF
    assert model.opt.timestep == 1e-4
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_mjx_put_model(model):
    mjx.put_model(model)


def test_bar_mass_and_inertia(model):
    bar = model.body("bar")
    assert bar.mass[0] == pytest.approx(BAR_MASS)
    np.testing.assert_allclose(bar.inertia, BAR_INERTIA, rtol=1e-12)
    np.testing.assert_allclose(bar.ipos, 0.0, atol=1e-15)
    np.testing.assert_allclose(np.abs(bar.iquat), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    # Grasp sites at the bar ends along its y axis.
    np.testing.assert_allclose(model.site("grasp_left").pos, [0.0, -0.49, 0.0])
    np.testing.assert_allclose(model.site("grasp_right").pos, [0.0, 0.49, 0.0])


def test_bases_are_placed_symmetrically(model):
    data = _home(model)
    for side, sign in zip(SIDES, (-1.0, 1.0), strict=True):
        np.testing.assert_allclose(data.body(f"{side}_base").xpos, [0.0, sign * BASE_HALF_DISTANCE, 0.0], atol=1e-15)
        # Each base's x axis points towards the bar: +Y for the left arm, −Y for the right.
        x_axis = data.body(f"{side}_base").xmat.reshape(3, 3)[:, 0]
        np.testing.assert_allclose(x_axis, [0.0, -sign, 0.0], atol=1e-15)
    np.testing.assert_allclose(data.body("bar").xpos, [0.0, 0.0, BAR_HEIGHT], atol=1e-15)
    # Half-turn symmetry: both arms at the same joint angles.
    np.testing.assert_array_equal(data.qpos[:6], data.qpos[6:12])


def test_home_key_satisfies_the_welds(model):
    data = _home(model)
    is_eq = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    assert is_eq.sum() == 12
    assert np.abs(data.efc_pos[is_eq]).max() < WELD_TOL
    for side in SIDES:
        ft, grasp = data.site(f"{side}_ft"), data.site(f"grasp_{side}")
        np.testing.assert_allclose(ft.xpos, grasp.xpos, rtol=0, atol=WELD_TOL)
        np.testing.assert_allclose(ft.xmat, grasp.xmat, rtol=0, atol=WELD_TOL)


def test_home_is_far_from_singularities_and_limits(model):
    data = _home(model)
    jac = np.zeros((6, model.nv))
    for side, dofs in zip(SIDES, (slice(0, 6), slice(6, 12)), strict=True):
        mujoco.mj_jacSite(model, data, jac[:3], jac[3:], model.site(f"{side}_wrist").id)
        sigma_min = np.linalg.svd(jac[:, dofs], compute_uv=False)[-1]
        assert sigma_min > HOME_MIN_SIGMA
        q = data.qpos[dofs]
        lo, hi = model.jnt_range[dofs].T
        assert np.degrees(np.minimum(q - lo, hi - q).min()) > HOME_MIN_LIMIT_DEG


def test_gravity_held_by_motors_stays_put(model):
    """ctrl = qfrc_bias of the arm dofs: the arms hold themselves; the bar's weight, not
    compensated, is held by joint friction, which in MuJoCo is soft and creeps (about
    0.25 mm/s), so 0.2 s stays within 1e-4 m."""
    data = _home(model)
    xpos0 = data.xpos.copy()
    data.ctrl[:] = data.qfrc_bias[:N_ARM_DOF]
    _simulate(model, data, 0.2)
    assert np.abs(data.xpos - xpos0).max() < 1e-4


def test_exact_holding_torques_keep_it_static_and_sensors_read_half_weight(model):
    data = _home(model)
    data.ctrl[:] = _holding_ctrl(model, data)
    mujoco.mj_forward(model, data)
    for side in SIDES:
        force = data.sensor(f"{side}_ft_force").data
        torque = data.sensor(f"{side}_ft_torque").data
        # The force the arm applies to the bar, in the ft frame, whose z points down.
        np.testing.assert_allclose(force, [0.0, 0.0, -HALF_WEIGHT], atol=0.02 * HALF_WEIGHT)
        assert np.abs(torque).max() < 1e-3
    xpos0 = data.xpos.copy()
    _simulate(model, data, 0.2)
    assert np.abs(data.xpos - xpos0).max() < 1e-6
    for side in SIDES:
        np.testing.assert_allclose(data.sensor(f"{side}_ft_force").data, [0.0, 0.0, -HALF_WEIGHT], atol=1e-3)


# --- the scale -------------------------------------------------------------------------


def test_only_bar_and_pad_can_collide(scale_model):
    m = scale_model
    colliding = {m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i]}
    accepting = {m.geom(i).name for i in range(m.ngeom) if m.geom_conaffinity[i]}
    assert colliding == {"bar_geom"}
    assert accepting == {"scale_pad_geom"}
    assert m.npair == 0
    for name in ("bar_geom", "scale_pad_geom"):
        assert m.geom(name).condim[0] == 1  # frictionless pan (see dual_bar_scale.xml)
    assert m.geom("bar_geom").type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
    # The crowned pad: a capsule across the bar (one contact point), whose contact
    # parameters govern the pair (priority), not an average with the bar's.
    assert m.geom("scale_pad_geom").type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
    assert m.geom_priority[m.geom("scale_pad_geom").id] > m.geom_priority[m.geom("bar_geom").id]
    assert tuple(m.geom("scale_pad_geom").solref) == (0.05, 1.0)


def test_bar_starts_clear_of_the_scale(scale_model):
    data = _home(scale_model)
    assert data.ncon == 0
    bar_bottom = data.body("bar").xpos[2] - scale_model.geom("bar_geom").size[0]
    pad = data.geom("scale_pad_geom")
    pad_top = pad.xpos[2] + scale_model.geom("scale_pad_geom").size[0]  # capsule: its radius
    assert 0.10 <= bar_bottom - pad_top <= 0.15


def test_scale_rests_at_zero_under_gravity(scale_model):
    m = scale_model
    data = _home(m)
    data.ctrl[:] = _holding_ctrl(m, data)
    slide = m.joint("scale_slide")
    assert slide.type[0] == mujoco.mjtJoint.mjJNT_SLIDE
    assert m.jnt_stiffness[slide.id] == pytest.approx(2000.0)
    _simulate(m, data, 0.05)
    assert abs(data.qpos[slide.qposadr[0]]) < 1e-8
    # Unloaded, the load cell reads only the pad's own 1e-6 kg.
    assert np.abs(data.sensor("scale_force").data).max() < 1e-4


def test_scale_force_reads_the_load(scale_model):
    """Welds off, the bar dropped onto the pad: after settling, scale_force = (0, 0, m g)."""
    m = scale_model
    data = _home(m)
    data.eq_active[:] = 0
    bar_z = m.joint("bar_free").qposadr[0] + 2
    data.qpos[bar_z] -= 0.125  # bar bottom on the pad top
    _simulate(m, data, 0.6)  # the rubber pad: 0.3 s left 3 mN
    assert data.ncon == 1  # crossed cylinders: one point
    np.testing.assert_allclose(data.sensor("scale_force").data, [0.0, 0.0, 2 * HALF_WEIGHT], atol=1e-3)


@pytest.mark.slow
def test_mjx_step_matches_c_engine_free_and_in_contact(scale_model):
    """float64 (this test only). At home (welds, friction, no contact) one mjx.step matches
    mj_step to MJX_TOL; at touchdown (welds off, bar 1 mm into the pad) the contact force
    agrees to 2 % (the crossed capsules give one contact point on both engines; the rubber
    pad's force builds up, 1.45 N on the first step)."""
    m = scale_model
    home = _home(m)
    home.ctrl[:] = _holding_ctrl(m, home)
    touch = _home(m)
    touch.eq_active[:] = 0
    touch.qpos[m.joint("bar_free").qposadr[0] + 2] -= 0.126
    mujoco.mj_forward(m, touch)
    with jax.enable_x64(True):
        mx = mjx.put_model(m)
        step = jax.jit(mjx.step)
        dx_home = step(mx, mjx.put_data(m, home))
        dx_touch = step(mx, mjx.put_data(m, touch))
        qpos_home = np.asarray(dx_home.qpos)
        sensors_home = np.asarray(dx_home.sensordata)
        scale_touch = np.asarray(dx_touch.sensordata)[m.sensor("scale_force").adr[0] + 2]
    assert qpos_home.dtype == np.float64
    mujoco.mj_step(m, home)
    mujoco.mj_step(m, touch)
    np.testing.assert_allclose(qpos_home, home.qpos, rtol=0, atol=MJX_TOL)
    np.testing.assert_allclose(sensors_home, home.sensordata, rtol=0, atol=1e-6)
    scale_c = touch.sensor("scale_force").data[2]
    assert scale_c > 1.0
    assert scale_touch == pytest.approx(scale_c, rel=0.02)
