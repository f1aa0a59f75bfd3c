"""scenes/puma560.xml against the Robotics Toolbox's Puma560 (shared/puma560/PARAMETERS.md)."""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from objimp_jax.errors import ObjimpError
from objimp_jax.scenes import known_scenes, scene_path

# Relative tolerance of every toolbox comparison. What is left comes from the 1e-7 kg
# flange and sensor bodies (about 4e-8 on M, 1.5e-7 on forces).
REL_TOL = 1e-6
# One MJX step against one C step, both in float64.
MJX_TOL = 1e-8
N_CONFIGS = 12
SEED = 560

JOINTS = tuple(f"j{i}" for i in range(1, 7))
MOTORS = tuple(f"m{i}" for i in range(1, 7))
TORQUE_LIMITS = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(scene_path("puma560")))


@pytest.fixture(scope="module")
def puma():
    rtb = pytest.importorskip("roboticstoolbox")  # here, not at collection: 3 s for each pytest worker
    return rtb.models.DH.Puma560()


@pytest.fixture(scope="module")
def configs(puma) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd), each (N_CONFIGS, 6): q uniform inside the joint limits, qd in ±2 rad/s."""
    rng = np.random.default_rng(SEED)
    lo, hi = puma.qlim
    q = rng.uniform(lo, hi, size=(N_CONFIGS, 6))
    qd = rng.uniform(-2.0, 2.0, size=(N_CONFIGS, 6))
    return q, qd


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_scene_path_finds_puma():
    assert "puma560" in known_scenes()
    path = scene_path("puma560")
    assert path.name == "puma560.xml"
    assert path.is_file()


def test_scene_path_unknown_name_lists_known_scenes():
    with pytest.raises(ObjimpError, match=r"known scenes: .*puma560"):
        scene_path("puma561")


def test_names_and_options(model):
    names = [model.joint(i).name for i in range(model.njnt)]
    assert tuple(names) == JOINTS
    assert all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)
    assert tuple(model.actuator(i).name for i in range(model.nu)) == MOTORS
    np.testing.assert_array_equal(model.actuator_trnid[:, 0], np.arange(6))
    np.testing.assert_array_equal(model.actuator_gear[:, 0], np.ones(6))
    np.testing.assert_array_equal(model.actuator_ctrlrange[:, 1], TORQUE_LIMITS)
    np.testing.assert_array_equal(model.actuator_ctrlrange[:, 0], -TORQUE_LIMITS)
    assert model.opt.timestep == 1e-4
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_array_equal(model.opt.gravity, [0.0, 0.0, -9.81])
    for name in ("base", *(f"link{i}" for i in range(1, 7)), "flange", "ft_sensor"):
        model.body(name)
    assert model.site("wrist").bodyid == model.body("link6").id
    assert model.site("ft").bodyid == model.body("ft_sensor").id
    # Arm geoms are looks only.
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()


def test_joint_parameters_match_toolbox(model, puma):
    """Limits, armature J_m G², damping B G², frictionloss |G| (T_c+ − T_c−)/2."""
    np.testing.assert_allclose(model.jnt_range, np.asarray(puma.qlim).T, rtol=1e-12)
    assert all(model.jnt_limited)
    G = np.array([link.G for link in puma.links])
    Jm = np.array([link.Jm for link in puma.links])
    B = np.array([link.B for link in puma.links])
    Tc = np.array([link.Tc for link in puma.links])
    np.testing.assert_allclose(model.dof_armature, Jm * G**2, rtol=1e-12)
    np.testing.assert_allclose(model.dof_damping, B * G**2, rtol=1e-12)
    np.testing.assert_allclose(model.dof_frictionloss, np.abs(G) * (Tc[:, 0] - Tc[:, 1]) / 2, rtol=1e-12)


def test_link3_excess_inertia_is_on_a_fixed_tendon(model):
    assert model.ntendon == 1
    assert model.tendon_armature[0] == pytest.approx(0.086 - 0.078)


def test_mass_matrix_matches_toolbox(model, puma, configs):
    data = mujoco.MjData(model)
    full_m = np.zeros((model.nv, model.nv))
    for q in configs[0]:
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, full_m)
        assert _rel(full_m, puma.inertia(q)) < REL_TOL


def test_gravity_matches_toolbox(model, puma, configs):
    data = mujoco.MjData(model)
    for q in configs[0]:
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        assert _rel(data.qfrc_bias, puma.gravload(q)) < REL_TOL


def test_bias_at_velocity_matches_friction_free_rne(model, puma, configs):
    """qfrc_bias = C(q, q̇) q̇ + g(q) = rne(q, q̇, 0) of the friction-free toolbox copy."""
    frictionless = puma.nofriction(True, True)
    data = mujoco.MjData(model)
    for q, qd in zip(*configs, strict=True):
        data.qpos[:] = q
        data.qvel[:] = qd
        mujoco.mj_forward(model, data)
        assert _rel(data.qfrc_bias, frictionless.rne(q, qd, np.zeros(6))) < REL_TOL


def test_wrist_site_matches_fkine(model, puma, configs):
    data = mujoco.MjData(model)
    for q in configs[0]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        T_base_wrist = puma.fkine(q).A
        site = data.site("wrist")
        assert _rel(site.xpos, T_base_wrist[:3, 3]) < REL_TOL
        assert np.abs(site.xmat.reshape(3, 3) - T_base_wrist[:3, :3]).max() < REL_TOL


def test_flange_and_sensor_frames(model, puma, configs):
    """Flange 0.056 m along z6, sensor frame = flange frame."""
    data = mujoco.MjData(model)
    q = configs[0][0]
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    T_base_wrist = puma.fkine(q).A
    expected = T_base_wrist[:3, 3] + 0.056 * T_base_wrist[:3, 2]
    np.testing.assert_allclose(data.site("ft").xpos, expected, atol=1e-12)
    np.testing.assert_allclose(data.site("ft").xmat.reshape(3, 3), T_base_wrist[:3, :3], atol=1e-12)


def test_ft_sensor_reads_zero_when_static_and_unloaded(model, configs):
    """Motors hold gravity, arm at rest, nothing held: the wrist sensor sees only its own
    (1e-7 kg) body."""
    data = mujoco.MjData(model)
    force_adr = model.sensor("ft_force").adr[0]
    torque_adr = model.sensor("ft_torque").adr[0]
    for q in configs[0]:
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        data.ctrl[:] = data.qfrc_bias
        mujoco.mj_forward(model, data)
        assert np.abs(data.qacc).max() < 1e-6
        assert np.abs(data.sensordata[force_adr : force_adr + 3]).max() < 1e-5
        assert np.abs(data.sensordata[torque_adr : torque_adr + 3]).max() < 1e-5


@pytest.mark.slow
def test_mjx_step_matches_c_engine(model):
    """One mjx.step against one mujoco.mj_step, float64 (enabled for this test only)."""
    rng = np.random.default_rng(SEED)
    data = mujoco.MjData(model)
    data.qpos[:] = 0.5 * rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
    data.qvel[:] = rng.uniform(-1.0, 1.0, model.nv)
    data.ctrl[:] = rng.uniform(-5.0, 5.0, model.nu)
    with jax.enable_x64(True):
        mx = mjx.put_model(model)
        dx = mjx.put_data(model, data)
        dx = jax.jit(mjx.step)(mx, dx)
        qpos_mjx = np.asarray(dx.qpos)
        qvel_mjx = np.asarray(dx.qvel)
    assert qpos_mjx.dtype == np.float64
    mujoco.mj_step(model, data)
    np.testing.assert_allclose(qpos_mjx, data.qpos, rtol=0, atol=MJX_TOL)
    np.testing.assert_allclose(qvel_mjx, data.qvel, rtol=0, atol=1e-6)
