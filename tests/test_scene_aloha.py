"""scenes/aloha_bar.xml and aloha_scale.xml (two ViperX 300 s) and scenes/vx300s.xml: the
build is reproducible, the grasps are found, the controller's MJCF arm model is MuJoCo's
own, and gravity is held at home within the servos' torque limits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import shared

from objimp_jax import grasp
from objimp_jax.arm_mjcf import MjcfArm
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import load_scene
from objimp_jax.scenes import build_aloha, known_scenes, scene_path
from objimp_jax.xla_options import jit as mjcf_jit  # XLA's level for MJCF arm models

ALOHA = ("aloha_bar", "aloha_scale")
SIDES = ("left", "right")
TOL = 1e-9  # MJX (the controller's arm model) against the C engine, float64
N_CONFIGS = 8
# Stall torques at 12 V (scenes/vx300s.xml): XM540-W270 10.6 N m, shoulder and elbow two.
TAU_MAX = np.array([10.6, 21.2, 21.2, 10.6, 10.6, 4.1])


pytestmark = pytest.mark.usefixtures("_x64")  # conftest.py


@pytest.fixture(scope="module", params=ALOHA)
def scene(request, _x64):
    return load_scene(request.param, coulomb_scale=1.0)


@pytest.fixture(scope="module")
def bar_scene(_x64):
    return load_scene("aloha_bar", coulomb_scale=1.0)


@pytest.fixture(scope="module")
def arm_terms():
    """One compiled function: one arm's model at one state (h at q̇ = 0 is gravity)."""

    def f(a, q, qd):
        J, jd, M, h = a.dynamics_terms(q, qd)
        R, p = a.fk(q)
        return dict(J=J, jd=jd, M=M, h=h, R=R, p=p)

    return mjcf_jit(f)


def _home(m: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    return d


def _arm(scene, i):
    return jax.tree_util.tree_map(lambda x: x[i], scene.nominal.arms)


def test_the_build_script_reproduces_the_committed_scenes():
    for name, xml in build_aloha.scenes().items():
        assert shared.same_text_and_numbers(xml, scene_path(name.removesuffix(".xml")).read_text()), name


def test_the_scene_comparison_tells_a_moved_number_from_rounding():
    assert shared.same_text_and_numbers('pos="0.3155000595187339 1e-27"', 'pos="0.31550005951873394 7e-28"')
    assert not shared.same_text_and_numbers('pos="0.3155"', 'pos="0.3156"')
    assert not shared.same_text_and_numbers('pos="0.3155"', 'quat="0.3155"')


def test_scenes_are_known_and_load_with_mjcf_arm_models(scene):
    assert set(ALOHA) | {"vx300s"} <= set(known_scenes())
    assert scene.arm_model == "mjcf" and isinstance(scene.nominal.arms, MjcfArm)
    assert scene.k == 2 and scene.nominal.grasps.kinds == (grasp.RIGID, grasp.RIGID)
    assert [a.prefix for a in scene.arms] == ["left_", "right_"]
    np.testing.assert_allclose(np.asarray(scene.nominal.arms.tau_max), np.stack([TAU_MAX] * 2))
    assert float(scene.nominal.obj.mass) == build_aloha.BAR_MASS
    assert (scene.scale_adr >= 0) == (scene.name == "aloha_scale")


def test_the_dh_model_is_refused_for_the_viperx(bar_scene):
    with pytest.raises(ObjimpError, match=r"arm 'left' is not a PUMA 560.*arm_model='mjcf'"):
        load_scene("aloha_bar", arm_model="dh")


def test_the_arm_file_is_the_parameters_table():
    m = mujoco.MjModel.from_xml_path(str(scene_path("vx300s")))
    assert m.nq == 6 and m.nu == 6
    np.testing.assert_array_equal(m.actuator_ctrlrange[:, 1], TAU_MAX)
    masses = [m.body(b).mass[0] for b in ("shoulder_link", "upper_arm_link", "gripper_link", "left_finger_link")]
    np.testing.assert_array_equal(masses, [0.798614, 0.792592, 0.251652, 0.034796])
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    # Trossen's home pose of the end-effector frame: (0.536494, 0, 0.42705) for its
    # ee_gripper_link; our sensor site lies on the same axis, at the fingers' mid-length.
    np.testing.assert_allclose(d.site_xpos[m.site("ft_mount").id], [0.554294, 0.0, 0.42705], atol=1e-12)


def test_home_satisfies_the_welds_and_is_symmetric(scene):
    m = scene.model
    d = _home(m)
    eq = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    assert eq.sum() == 12 and np.abs(d.efc_pos[eq]).max() < 1e-12
    q = np.stack([scene.home_qpos[a.qpos_adr] for a in scene.arms])
    np.testing.assert_allclose(q[0], q[1], atol=1e-12)
    np.testing.assert_allclose(q[0], build_aloha.margins()["q_home"], atol=1e-9)


def test_home_margins_are_the_documented_ones():
    r = build_aloha.margins()
    assert r["sigma_min"] > 0.58 and np.degrees(r["limit_rad"]) > 45.0
    assert 60.0 < np.degrees(r["wrist_angle"][0]) and np.degrees(r["wrist_angle"][1]) < 85.0


def test_the_arm_model_is_mujocos_own_on_the_plant(bar_scene, arm_terms):
    """M, h, J, J̇q̇ and the sensor frame of the controller's MJCF model against the C
    engine's mj_fullM, qfrc_bias, mj_jacSite and site pose on the plant, at random states."""
    m = bar_scene.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(300)
    worst = dict.fromkeys(("M", "h", "J", "jd", "fk"), 0.0)
    for i, a in enumerate(bar_scene.arms):
        lo, hi = m.jnt_range[m.dof_jntid[a.dof_adr]].T
        q = rng.uniform(lo, hi, (N_CONFIGS, 6))
        qd = rng.normal(size=(N_CONFIGS, 6))
        for c in range(N_CONFIGS):
            out = jax.tree_util.tree_map(
                np.asarray, arm_terms(_arm(bar_scene, i), jnp.asarray(q[c]), jnp.asarray(qd[c]))
            )
            d.qpos[:] = bar_scene.home_qpos
            d.qvel[:] = 0.0
            d.qpos[a.qpos_adr], d.qvel[a.dof_adr] = q[c], qd[c]
            mujoco.mj_forward(m, d)
            M = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, d, M)
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jacp, jacr, a.ft_site)
            R = d.site_xmat[a.ft_site].reshape(3, 3)
            J = np.vstack([R.T @ jacp, R.T @ jacr])[:, a.dof_adr]
            # J̇ q̇ of the body twist from the C engine's mj_jacDot (world axes, q̈ = 0):
            # d/dt (Rᵀ ṗ) = Rᵀ p̈ - ω_b × v_b, d/dt (Rᵀ ω) = Rᵀ ω̇.
            jdp, jdr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacDot(m, d, jdp, jdr, d.site_xpos[a.ft_site], m.site_bodyid[a.ft_site])
            V = J @ qd[c]
            jd = np.concatenate([R.T @ jdp @ d.qvel - np.cross(V[3:], V[:3]), R.T @ jdr @ d.qvel])
            rel = lambda x, y: np.abs(x - y).max() / max(np.abs(y).max(), 1.0)  # noqa: E731
            worst["M"] = max(worst["M"], rel(out["M"], M[np.ix_(a.dof_adr, a.dof_adr)]))
            worst["h"] = max(worst["h"], rel(out["h"], d.qfrc_bias[a.dof_adr]))
            worst["J"] = max(worst["J"], rel(out["J"], J))
            worst["jd"] = max(worst["jd"], rel(out["jd"], jd))
            worst["fk"] = max(worst["fk"], rel(out["p"], d.site_xpos[a.ft_site]), rel(out["R"], R))
    assert max(worst.values()) < TOL, worst


@pytest.mark.slow
def test_gravity_at_home_is_held_within_the_torque_limits(scene, arm_terms):
    """Each arm's gravity torque (the controller's model) plus half the bar's weight
    through its sensor frame: inside the servos' stall torques, and it holds the plant
    still (ctrl = those torques, 0.2 s) with each sensor reading half the weight."""
    m = scene.model
    d = _home(m)
    weight = float(scene.nominal.obj.mass) * 9.81
    ctrl = np.zeros(m.nu)
    for i, a in enumerate(scene.arms):
        q = jnp.asarray(scene.home_qpos[a.qpos_adr])
        out = jax.tree_util.tree_map(np.asarray, arm_terms(_arm(scene, i), q, jnp.zeros(6)))
        out["g"] = out["h"]  # at q̇ = 0
        np.testing.assert_allclose(out["g"], d.qfrc_bias[a.dof_adr], atol=1e-12)
        # The hand pushes up on the bar with half its weight: in the sensor frame (z down).
        F = np.concatenate([out["R"].T @ [0.0, 0.0, weight / 2], np.zeros(3)])
        tau = out["g"] + out["J"].T @ F
        assert np.all(np.abs(tau) < 0.5 * TAU_MAX), tau
        ctrl[a.actuators] = tau
    d.ctrl[:] = ctrl
    start = d.qpos.copy()
    for _ in range(2000):
        mujoco.mj_step(m, d)
    moved = np.abs(d.qpos - start)
    moved[scene.obj_qpos_adr + 3 : scene.obj_qpos_adr + 7] = 0.0  # quaternion: checked through positions
    assert moved.max() < 1e-6, moved.max()
    for a in scene.arms:
        np.testing.assert_allclose(d.sensordata[a.force_adr : a.force_adr + 3], [0, 0, -weight / 2], atol=1e-4)


def test_the_bar_starts_clear_of_the_scale_and_only_they_can_touch():
    m = load_scene("aloha_scale", coulomb_scale=1.0).model
    d = _home(m)
    assert d.ncon == 0
    pad, bar = m.geom("scale_pad_geom").id, m.geom("bar_geom").id
    top = d.geom_xpos[pad][2] + m.geom_size[pad][2]
    bottom = d.xpos[m.body("bar").id][2] - build_aloha.BAR_RADIUS
    np.testing.assert_allclose(bottom - top, build_aloha.SCALE_GAP, atol=1e-6)
    can = [
        (i, j)
        for i in range(m.ngeom)
        for j in range(i + 1, m.ngeom)
        if (m.geom_contype[i] & m.geom_conaffinity[j]) or (m.geom_contype[j] & m.geom_conaffinity[i])
    ]
    assert can == [tuple(sorted((pad, bar)))]
    # The scale rests at slide 0 under gravity, and reads its pad's weight only.
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert abs(d.qpos[m.jnt_qposadr[m.joint("scale_slide").id]]) < 1e-9


def test_the_build_script_prints_the_placement_grid(capsys):
    build_aloha.main(["--margins"])
    rows = capsys.readouterr().out.strip().splitlines()[1:]
    assert len(rows) == 20
    chosen = [r for r in rows if r.split()[:2] == ["0.30", "0.20"]]
    assert len(chosen) == 1 and float(chosen[0].split()[2]) == max(float(r.split()[2]) for r in rows)
