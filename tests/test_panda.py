"""A redundant arm: the Franka Emika Panda (``scenes/panda.xml``, 7 joints) and the arm
module's null-space term (eq. 16 for n > 6, :func:`objimp_jax.law.null_space_torque`).

* The controller's MJCF model of the arm against two other implementations: the MuJoCo C
  engine on the arm file (M, h, J, J̇q̇ and the tool pose at random states, to round-off)
  and the Robotics Toolbox's modified-DH Panda (Corke; the tool pose and the body Jacobian,
  computed from Franka's published kinematics, not from the MJCF).
* The null-space torque moves no wrist: ``J M⁻¹ τ_null = 0``, and the wrist acceleration of
  the arm module's torque is the same with the posture term on or off.
* In a closed loop on the C engine (the arm alone, its wrist held where it starts by a PD
  on the wrist pose through the arm module), the self-motion started off its rest posture
  returns to it with the posture term and stays off it without; the wrist holds either way.
"""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import shared

from objimp_jax import arm_mjcf, grasp, law, mjcf_model, params, se3
from objimp_jax.api import run as oj_run
from objimp_jax.scenes import scene_path
from objimp_jax.xla_options import jit as mjcf_jit  # XLA's level for MJCF arm models

pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("_x64")]  # conftest.py

TAU_MAX = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # Franka's data sheet, N m
HOME = (0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853)  # Menagerie's home posture (scenes/panda.xml)
TOL = 1e-9  # MJX against the C engine, float64 (relative to each quantity's largest entry, or 1)
N_CONFIGS = 8
I3 = np.eye(3)
# Any grasp set builds gains; only the arm module's fields (DLS, posture) act here.
GAINS = params.make_gains(
    grasp.make_grasp_set(("rigid", "rigid"), np.stack([I3, I3]), np.array([[0, -0.3, 0], [0, 0.3, 0]])),
    dtype=jnp.float64,
)
NO_POSTURE = GAINS.replace(posture_kp=jnp.zeros((), jnp.float64), posture_kv=jnp.zeros((), jnp.float64))


@pytest.fixture(scope="module")
def panda():
    m = mujoco.MjModel.from_xml_path(str(scene_path("panda")))
    m_arm = mjcf_model.arm_alone(m, m.body("link0").id, m.site("ft_mount").id)
    return m, arm_mjcf.from_model(m_arm, TAU_MAX, dtype=jnp.float64, q_rest=HOME)


def _rel(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(np.asarray(b)).max(), 1.0))


@mjcf_jit
def _tick(gains, arm, q, qd, R_d, p_d):
    """The arm module on the Panda holding its wrist at ``(R_d, p_d)`` by a PD on the wrist
    pose (stiffness 400 1/s², damping 40 1/s), and what the tests read beside it."""
    J, jd, M, h = arm.dynamics_terms(q, qd)
    R, p = arm.fk(q)
    V = J @ qd
    Vdot_d = 400.0 * se3.pose_error(R, p, R_d, p_d) - 40.0 * V
    out = law.arm_module(gains, arm, q, qd, Vdot_d, jnp.zeros(6, q.dtype))
    s_min = jnp.linalg.svd(J, compute_uv=False)[-1]
    tau_null = law.null_space_torque(gains, arm, J, M, q, qd, s_min)
    return dict(
        tau=out.tau, tau_null=tau_null, J=J, jd=jd, M=M, h=h, R=R, p=p, Vdot_d=Vdot_d, self_motion=out.self_motion
    )


def _random_states(m, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = m.jnt_range.T
    return rng.uniform(lo + 0.1, hi - 0.1, (n, 7)), rng.normal(size=(n, 7))


def test_the_panda_model_is_the_c_engines_at_random_states(panda):
    """M (armature included), h, the tool's body Jacobian, J̇q̇ and the tool pose of the
    controller's model against mj_fullM, qfrc_bias, mj_jacSite / mj_jacDot and site_xmat."""
    m, arm = panda
    d = mujoco.MjData(m)
    site = m.site("ft_mount").id
    qs, qds = _random_states(m, N_CONFIGS, 31)
    worst = dict.fromkeys(("M", "h", "J", "jd", "R", "p"), 0.0)
    eye, zero = jnp.eye(3), jnp.zeros(3)
    for q, qd in zip(qs, qds, strict=True):
        out = jax.tree_util.tree_map(np.asarray, _tick(GAINS, arm, jnp.asarray(q), jnp.asarray(qd), eye, zero))
        d.qpos[:], d.qvel[:] = q, qd
        mujoco.mj_forward(m, d)
        M = np.zeros((7, 7))
        mujoco.mj_fullM(m, d, M)
        R = d.site_xmat[site].reshape(3, 3)
        jacp, jacr, jdp, jdr = (np.zeros((3, 7)) for _ in range(4))
        mujoco.mj_jacSite(m, d, jacp, jacr, site)
        mujoco.mj_jacDot(m, d, jdp, jdr, d.site_xpos[site], m.site_bodyid[site])
        J = np.vstack([R.T @ jacp, R.T @ jacr])
        V = J @ qd  # d/dt (Rᵀ ṗ) = Rᵀ p̈ − ω_b × v_b, d/dt (Rᵀ ω) = Rᵀ ω̇ (q̈ = 0)
        jd = np.concatenate([R.T @ jdp @ qd - np.cross(V[3:], V[:3]), R.T @ jdr @ qd])
        for key, ref in (("M", M), ("h", d.qfrc_bias), ("J", J), ("jd", jd), ("R", R), ("p", d.site_xpos[site])):
            worst[key] = max(worst[key], _rel(out[key], ref))
    assert max(worst.values()) < TOL, worst
    np.testing.assert_array_equal(np.asarray(arm.tau_max), TAU_MAX)
    assert arm.n == 7 and np.all(m.dof_armature == 0.1)  # in M: mj_fullM adds it


def test_the_kinematics_are_the_robotics_toolbox_panda(panda):
    """The tool pose and body Jacobian against Corke's modified-DH Panda (Franka's published
    kinematics), with the file's hand as the tool: flange, −45° about z, 0.1034 m along
    the approach, +90° about it (x along the fingers' closing)."""
    rtb = pytest.importorskip("roboticstoolbox")
    sm = pytest.importorskip("spatialmath")
    _m, arm = panda
    robot = rtb.models.DH.Panda()
    robot.tool = sm.SE3.Rz(-np.pi / 4) * sm.SE3.Tz(0.1034) * sm.SE3.Rz(np.pi / 2)
    qs, _ = _random_states(_m, N_CONFIGS, 32)
    worst = 0.0
    for q in qs:
        out = _tick(GAINS, arm, jnp.asarray(q), jnp.zeros(7), jnp.eye(3), jnp.zeros(3))
        T = robot.fkine(q)
        worst = max(worst, _rel(out["R"], T.R), _rel(out["p"], T.t), _rel(out["J"], robot.jacobe(q)))
    assert worst < TOL, worst


def test_the_null_space_torque_moves_no_wrist(panda):
    """``J M⁻¹ τ_null = 0`` at random states away from singularities (measured: below
    7e-13), where ``τ_null`` is not small (7 to 17 N m); the arm module's torque with the
    posture term differs from the one without by ``τ_null`` and gives the same wrist
    acceleration ``J q̈ + J̇ q̇`` (q̈ = M⁻¹(τ − h − friction))."""
    m, arm = panda
    qs, qds = _random_states(m, N_CONFIGS, 33)
    worst_null = worst_acc = 0.0
    checked = 0
    for q, qd in zip(qs, 0.1 * qds, strict=True):
        q, qd = jnp.asarray(q), jnp.asarray(qd)
        # The wrist's pose: the PD's target (as host arrays: a tick's outputs are committed to
        # the device, its other inputs are not, and a mix would compile the tick again).
        here = _tick(GAINS, arm, q, qd, jnp.eye(3), jnp.zeros(3))
        if np.linalg.svd(np.asarray(here["J"]), compute_uv=False)[-1] < float(GAINS.sigma_threshold):
            continue  # the damped inverse's ramp is on: J M⁻¹ τ_null is then small, not 0
        checked += 1
        on, off = (
            jax.tree_util.tree_map(
                np.asarray, _tick(g, arm, q, qd, jnp.asarray(np.asarray(here["R"])), jnp.asarray(np.asarray(here["p"])))
            )
            for g in (GAINS, NO_POSTURE)
        )
        J, M, h, jd = on["J"], on["M"], on["h"], on["jd"]
        assert np.all(np.abs(on["tau"]) < TAU_MAX) and np.all(np.abs(off["tau"]) < TAU_MAX)  # the law's, unclipped
        assert np.linalg.norm(on["tau_null"]) > 0.1  # a torque of its own, not a vanishing one
        np.testing.assert_allclose(on["tau"] - off["tau"], on["tau_null"], rtol=0, atol=1e-9)
        worst_null = max(worst_null, np.abs(J @ np.linalg.solve(M, on["tau_null"])).max())
        fr = np.asarray(arm.viscous) * np.asarray(qd)  # the friction the module compensates (viscous only here)
        acc = [J @ np.linalg.solve(M, x["tau"] - h - fr) + jd for x in (on, off)]
        worst_acc = max(worst_acc, np.abs(acc[0] - acc[1]).max())
    assert checked >= N_CONFIGS - 2 and worst_null < 1e-9 and worst_acc < 1e-8, (checked, worst_null, worst_acc)


def test_the_self_motion_reading_is_the_inertia_weighted_null_space_coordinate(panda):
    """``law.self_motion`` against a second formulation: with ``n`` the unit vector spanning
    J's null space (an SVD), the self-motion part of ``x`` along ``J̄`` is ``c n`` with
    ``c = nᵀ M x / nᵀ M n`` (what is left, ``x − c n``, is ``M⁻¹ Jᵀ`` of something: ``M``-
    orthogonal to ``n``); its norm is ``|c|``. For ``x = q̇`` and ``x = q − q_rest`` at random
    states away from singularities (measured to 1e-12); a pure self-motion reads its own
    length, a pure wrist motion reads 0."""
    m, arm = panda
    qs, qds = _random_states(m, N_CONFIGS, 34)
    rest = np.asarray(arm.q_rest)
    worst, checked = 0.0, 0
    for q, qd in zip(qs, qds, strict=True):
        out = jax.tree_util.tree_map(np.asarray, _tick(GAINS, arm, jnp.asarray(q), jnp.asarray(qd), jnp.eye(3),
                                                        jnp.zeros(3)))  # fmt: skip
        J, M = out["J"], out["M"]
        if np.linalg.svd(J, compute_uv=False)[-1] < float(GAINS.sigma_threshold):
            continue
        checked += 1
        n = np.linalg.svd(J)[2][-1]
        want = [abs(n @ M @ x) / (n @ M @ n) for x in (qd, q - rest)]
        worst = max(worst, np.abs(out["self_motion"] - want).max() / max(want))
        # a pure self-motion and a pure wrist motion (M⁻¹Jᵀ of a wrench) from the same state
        Minv_JT = np.linalg.solve(M, J.T)
        for x, length in ((0.7 * n, 0.7), (Minv_JT @ np.arange(1.0, 7.0), 0.0)):
            got = np.asarray(_tick(GAINS, arm, jnp.asarray(q), jnp.asarray(x), jnp.eye(3), jnp.zeros(3))["self_motion"])
            assert abs(got[0] - length) < 1e-9, (got, length)
    assert checked >= N_CONFIGS - 2 and worst < 1e-9, (checked, worst)


def _hold(m, arm, gains, q0, push=None, seconds=1.5, period=10):
    """The arm alone on the C engine, from rest at ``q0``, its wrist held at its start pose:
    torques from :func:`_tick` every ``period`` physics steps, and a constant joint torque
    ``push`` (n,) the controller does not know. Returns the joint positions, the wrist's
    position error and the arm module's self-motion reading (speed, posture error) at
    each tick."""
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    if push is not None:
        d.qfrc_applied[:] = push
    mujoco.mj_forward(m, d)
    site = m.site("ft_mount").id
    R_d, p_d = jnp.asarray(d.site_xmat[site].reshape(3, 3).copy()), jnp.asarray(d.site_xpos[site].copy())
    qs, errs, moving = [], [], []
    for _ in range(round(seconds / (period * m.opt.timestep))):
        out = _tick(gains, arm, jnp.asarray(d.qpos), jnp.asarray(d.qvel), R_d, p_d)
        d.ctrl[:] = np.asarray(out["tau"])
        moving.append(np.asarray(out["self_motion"]))
        for _ in range(period):
            mujoco.mj_step(m, d)
        qs.append(d.qpos.copy())
        errs.append(np.linalg.norm(d.site_xpos[site] - np.asarray(p_d)))
    return np.array(qs), np.array(errs), np.array(moving)


@pytest.fixture(scope="module")
def null_at_rest(panda):
    """The rest posture and the unit vector spanning J's null space there (the self-motion)."""
    _m, arm = panda
    rest = np.asarray(arm.q_rest)
    J = np.asarray(_tick(GAINS, arm, jnp.asarray(rest), jnp.zeros(7), jnp.eye(3), jnp.zeros(3))["J"])
    return rest, np.linalg.svd(J)[2][-1]


def test_the_posture_term_returns_the_self_motion_without_moving_the_wrist(panda, null_at_rest):
    """Started 0.3 rad along the self-motion from the rest posture, the wrist held where it
    starts: with the posture term the self-motion returns to rest (measured: 0.0015 rad
    left after 1.5 s) while the wrist moves by under 2 µm (measured 0.47 µm); without it
    nothing brings it back. The arm module's posture-error reading follows: 0.3 rad at the
    start (a pure self-motion), then what is left (measured 0.0015 rad), or 0.3 rad still."""
    m, arm = panda
    rest, null = null_at_rest
    coord, reading = {}, {}
    for name, gains in (("posture", GAINS), ("none", NO_POSTURE)):
        qs, errs, moving = _hold(m, arm, gains, rest + 0.3 * null)
        coord[name] = float(null @ (qs[-1] - rest))
        reading[name] = moving[:, 1]
        assert errs.max() < 2e-6, (name, errs.max())
    assert abs(coord["posture"]) < 0.006 and abs(coord["none"] - 0.3) < 1e-6, coord
    assert abs(reading["posture"][0] - 0.3) < 1e-9 and abs(reading["none"][0] - 0.3) < 1e-9, reading
    assert abs(reading["posture"][-1] - abs(coord["posture"])) < 1e-4 and abs(reading["none"][-1] - 0.3) < 1e-5


def test_the_posture_term_stops_the_self_motion_drifting_under_a_push(panda, null_at_rest):
    """A constant 0.5 N m on joint 3 that the controller does not know: without the posture
    term the self-motion drifts without bound (measured: 3.36 rad along it after 1.5 s, 1.2
    of them in the last 0.3 s); with it the arm settles (0.120 rad, 1.5 mrad in the last
    0.3 s); the wrist holds within 1 mm either way (measured 0.22 and 0.41 mm)."""
    m, arm = panda
    rest, null = null_at_rest
    push = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    runs = {name: _hold(m, arm, gains, rest, push) for name, gains in (("posture", GAINS), ("none", NO_POSTURE))}
    coord = {name: (qs - rest) @ null for name, (qs, _, _) in runs.items()}
    assert abs(coord["none"][-1]) > 1.5
    assert abs(coord["posture"][-1]) < 0.15 and abs(coord["posture"][-1] - coord["posture"][-300]) < 5e-3
    assert max(errs.max() for _, errs, _ in runs.values()) < 1e-3


# ------------------------------------------------------------------ the scene of two Pandas


def test_the_build_script_reproduces_the_committed_scene():
    from objimp_jax.scenes import build_panda

    for name, xml in build_panda.scenes().items():
        assert shared.same_text_and_numbers(xml, scene_path(name.removesuffix(".xml")).read_text()), name


def test_the_scene_loads_two_seven_joint_arms_at_their_rest_posture():
    """``panda_bar``: two MJCF arm models of 7 joints, each resting at its home (the
    builder's solution from Menagerie's home posture), the same angles for both (the
    half-turn symmetry), with the placement's margins over the 0.10 m descent as
    documented (smallest singular value of the tool Jacobian 0.503, nearest joint limit
    32.1°)."""
    from objimp_jax.plant import load_scene
    from objimp_jax.scenes import build_panda

    scene = load_scene("panda_bar")
    assert scene.k == 2 and scene.arm_model == "mjcf" and all(len(a.qpos_adr) == 7 for a in scene.arms)
    rest = np.asarray(scene.nominal.arms.q_rest, float)
    np.testing.assert_allclose(rest[0], scene.home_qpos[scene.arms[0].qpos_adr], atol=1e-6)  # float32 model
    np.testing.assert_allclose(rest[0], rest[1], atol=1e-6)
    r = build_panda.margins()
    assert r["sigma_min"] == pytest.approx(0.503, abs=1e-3) and np.degrees(r["limit_rad"]) == pytest.approx(
        32.1, abs=0.1
    )
    # The scene and the arm alone stop their IK at points of the self-motion 1.1e-6 rad apart.
    np.testing.assert_allclose(r["q_home"], scene.home_qpos[scene.arms[0].qpos_adr], atol=5e-6)


def test_arms_of_different_joint_counts_are_refused_in_one_line(tmp_path):
    """The arm models stack over arms (one shape): a Panda beside a ViperX 300 s (6 joints)
    builds, and is refused at load naming the arm that differs."""
    from objimp_jax.errors import ObjimpError
    from objimp_jax.plant import load_scene_file
    from objimp_jax.scenes import build_aloha, build_panda
    from objimp_jax.scenes.builder import ArmSpec, build_scene

    left, _ = build_panda.arms()
    right = ArmSpec(
        name="right", mjcf=build_aloha.ARM_FILE, sensor_site=build_aloha.SENSOR_SITE, grasp_site="right",
        base_pos=(0.40, 0.0, 0.05), base_quat=(0, 0, 0, 1), q_init=build_aloha.Q_INIT,
    )  # fmt: skip
    path = tmp_path / "mixed.xml"
    path.write_text(build_scene([left, right], build_panda.bar(), name="mixed"))
    with pytest.raises(ObjimpError, match=r"^arm 'right' has 6 joints; .*the same number on every arm$"):
        load_scene_file(path)


@pytest.mark.xdist_group("panda_bar")  # with golden panda-descent/c: one run of the short descent (tests/shared.py)
def test_the_posture_term_does_no_work_on_the_object():
    """The short panda-descent on the C engine (tests/shared.py) with the posture term and
    without it (``posture_kp = posture_kv = 0``): the bar's path is the same to 1e-9 m
    (measured: 2.4e-10 m; the torques are held between ticks, so not 0) while the arms move
    differently (their joint paths apart by up to 1.7e-4 rad: the self-motion the posture
    term drives)."""
    exp = shared.experiment("panda-descent")
    on = shared.run("panda-descent", "c")
    off = oj_run(exp, gains={"posture_kp": 0.0, "posture_kv": 0.0}, engine="c")
    a, b = on["rollout"].records, off["rollout"].records
    d_obj = np.abs(np.asarray(a.obj_pos) - np.asarray(b.obj_pos)).max()
    d_q = np.abs(np.asarray(a.q) - np.asarray(b.q)).max()
    assert d_obj < 1e-9 and d_q > 5e-5, (d_obj, d_q)


def test_per_joint_draws_take_the_scenes_joint_count():
    """The shipped Panda Monte Carlo config draws 7 link factors per arm; a list of 6 for
    the 7-joint scene is refused in one line when the config is read."""
    from objimp_jax.errors import ObjimpError
    from objimp_jax.experiments import config, montecarlo, paper

    path = pathlib.Path(paper.__file__).resolve().parent / "configs" / "montecarlo_panda_descent.toml"
    raw = config.load_toml(path)
    draw = montecarlo.sample_world(config.parse_montecarlo(raw, base=path.parent), 2, 0, 7)
    assert draw["link_mass_scale"].shape == (2, 7) and np.all(np.abs(draw["link_mass_scale"] - 1.0) <= 0.1)
    assert draw["damping_scale"].shape == (2, 7) and np.all(draw["damping_scale"] == 1.0)  # not drawn: nominal
    raw["uncertain"]["link_mass_scale"] = {"dist": "uniform", "low": [0.9] * 6, "high": [1.1] * 6}
    with pytest.raises(ObjimpError, match=r"uncertain\.link_mass_scale\.low: expected 7 values \(one per joint of"):
        config.parse_montecarlo(raw, base=path.parent)
