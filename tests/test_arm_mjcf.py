"""objimp_jax.arm_mjcf: the controller's arm model computed by MJX from an MJCF (and the
model surgery of objimp_jax.mjcf_model and the XLA options of objimp_jax.xla_options), checked
against the hand-written PUMA 560 DH model, MuJoCo's C engine and its own identities.

On the PUMA scenes the MJCF copy of an arm holds the flange and the sensor body (1e-7 kg
each) that the DH model leaves out; with them lumped into the DH model's link 6 the two
models agree to round-off, without them to about 1e-7 (relative).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from objimp_jax import arm, arm_mjcf, c_loop, controller, law, metrics, mjcf_model, xla_options
from objimp_jax.arm_dh import ArmParams
from objimp_jax.arm_mjcf import MjcfArm
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene
from objimp_jax.xla_options import jit as mjcf_jit  # XLA's level for MJCF arm models

TOL = 1e-9  # float64 agreement (relative to each quantity's largest entry, or 1)
N_CONFIGS = 12
SEED = 18


pytestmark = pytest.mark.usefixtures("_x64")  # conftest.py


@pytest.fixture(scope="module")
def puma(_x64):
    """The dual PUMA scene with each model: (MJCF scene, DH scene)."""
    return tuple(load_scene("dual_bar", coulomb_scale=1.0, arm_model=k) for k in ("mjcf", "dh"))


def lumped_dh(scene_dh, scene_mjcf) -> ArmParams:
    """The scene's DH models with the flange and sensor bodies lumped into link 6 (the DH
    frame 6 is the MJCF body ``link6``): then they describe the MJCF arm exactly."""
    m = scene_mjcf.model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    out = []
    for i, a in enumerate(scene_dh.arms):
        p = jax.tree_util.tree_map(lambda x, i=i: x[i], scene_dh.nominal.arms)
        ids = [m.body(f"{a.prefix}{b}").id for b in ("link6", "flange", "ft_sensor")]
        R6, p6 = d.xmat[ids[0]].reshape(3, 3), d.xpos[ids[0]]
        mass = m.body_mass[ids]
        com = np.array([R6.T @ (d.xipos[b] - p6) for b in ids])
        c = mass @ com / mass.sum()
        inertia = sum(
            R6.T @ d.ximat[b].reshape(3, 3) @ np.diag(m.body_inertia[b]) @ d.ximat[b].reshape(3, 3).T @ R6
            + mb * ((r - c) @ (r - c) * np.eye(3) - np.outer(r - c, r - c))
            for b, mb, r in zip(ids, mass, com, strict=True)
        )
        out.append(p.replace(m=p.m.at[5].set(mass.sum()), r=p.r.at[5].set(c), I=p.I.at[5].set(inertia)))
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *out)


def _one(params, i):
    return jax.tree_util.tree_map(lambda x: x[i], params)


@pytest.fixture(scope="module")
def states():
    """(q, q̇, q̈), each (N_CONFIGS, 6): q uniform within the PUMA's joint limits."""
    rng = np.random.default_rng(SEED)
    lo = np.radians([-160.0, -45.0, -225.0, -110.0, -100.0, -266.0])
    hi = np.radians([160.0, 225.0, 45.0, 170.0, 100.0, 266.0])
    q = rng.uniform(lo, hi, (N_CONFIGS, 6))
    return jnp.asarray(q), jnp.asarray(rng.normal(size=(N_CONFIGS, 6))), jnp.asarray(rng.normal(size=(N_CONFIGS, 6)))


def _terms(a, q, qd):
    J, jd, M, h = a.dynamics_terms(q, qd)
    R, p = a.fk(q)
    return dict(J=J, jd=jd, M=M, h=h, R=R, p=p)


# One compiled program per model type: every state, both arms.
TERMS = mjcf_jit(jax.vmap(jax.vmap(_terms, in_axes=(None, 0, 0)), in_axes=(0, None, None)))


def _rel(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1.0))


@pytest.fixture(scope="module")
def puma_terms(puma, states):
    mj, dh = puma
    q, qd, _ = states
    return dict(
        mjcf=TERMS(mj.nominal.arms, q, qd),
        dh_lumped=TERMS(lumped_dh(dh, mj), q, qd),
        dh=TERMS(dh.nominal.arms, q, qd),
    )


@pytest.mark.slow
@pytest.mark.parametrize("quantity", ["M", "h", "J", "jd", "p", "R"])
def test_on_the_puma_the_mjcf_model_is_the_dh_model(puma_terms, quantity):
    """M, bias, J, J̇q̇ and fk at 12 random states of both arms, float64."""
    assert _rel(puma_terms["mjcf"][quantity], puma_terms["dh_lumped"][quantity]) < TOL


def test_without_the_flange_and_sensor_the_dh_model_differs_by_their_mass(puma_terms):
    worst = max(_rel(puma_terms["mjcf"][k], puma_terms["dh"][k]) for k in ("M", "h", "J", "jd", "p", "R"))
    assert 1e-9 < worst < 1e-6


# A small arm for the functions one by one against the C engine (cheap to compile): two
# hinges and a slide, a fixed tendon with armature, a static hand carrying the tool site.
SMALL = """
<mujoco><option gravity="0 0 -9.81"/><worldbody>
  <body name="base" pos="0.1 0.2 0.3" euler="10 20 30">
    <body name="l1"><joint name="j1" axis="0 0 1" armature="0.1" damping="0.3" frictionloss="0.2" range="-2 2"/>
      <inertial pos="0.1 0 0.05" quat="0.9 0.1 0.2 0.3" mass="1.5" diaginertia="0.02 0.03 0.04"/>
      <body name="l2" pos="0.2 0 0.1"><joint name="j2" axis="0 1 0" pos="0 0 -0.05"/>
        <inertial pos="0 0.05 0.1" mass="0.8" diaginertia="0.01 0.01 0.005"/>
        <body name="l3" pos="0 0 0.3"><joint type="slide" axis="1 0 0"/>
          <inertial pos="0.05 0 0" mass="0.3" diaginertia="0.002 0.003 0.004"/>
          <body name="hand" pos="0.1 0 0" euler="0 90 0">
            <inertial pos="0 0 0.02" mass="0.2" diaginertia="0.001 0.001 0.001"/>
            <site name="ft" pos="0.01 0.02 0.03" euler="5 -5 15"/>
          </body></body></body></body></body>
</worldbody>
<tendon><fixed armature="0.05"><joint joint="j1" coef="1"/><joint joint="j2" coef="-0.5"/></fixed></tendon>
</mujoco>
"""


@pytest.fixture(scope="module")
def small():
    m = mujoco.MjModel.from_xml_string(SMALL)
    m_arm = mjcf_model.arm_alone(m, m.body("base").id, m.site("ft").id)
    return m, m_arm, arm_mjcf.from_model(m_arm, [5.0, 4.0, 3.0], dtype=jnp.float64)


@pytest.mark.slow
def test_every_function_is_the_c_engines_on_a_small_arm(small):
    """fk, body_jacobian, jacobian_and_jdot_qdot, jdot_qdot, mass_matrix, bias, gravity,
    rnea (with and without gravity), link_poses and dynamics_terms, one compiled program,
    against the C engine on the scene the copy came from."""
    m, m_arm, a = small
    rng = np.random.default_rng(3)
    q, qd, qdd = rng.uniform(-1, 1, 3), rng.normal(size=3), rng.normal(size=3)

    def f(a, q, qd, qdd):
        J, jd = a.jacobian_and_jdot_qdot(q, qd)
        return dict(
            fk=a.fk(q),
            J=a.body_jacobian(q),
            J2=J,
            jd=jd,
            jd2=a.jdot_qdot(q, qd),
            M=a.mass_matrix(q),
            h=a.bias(q, qd),
            g=a.gravity(q),
            tau=a.rnea(q, qd, qdd),
            tau_no_g=a.rnea(q, qd, qdd, g=False),
            links=a.link_poses(q),
            terms=a.dynamics_terms(q, qd),
        )

    out = jax.tree_util.tree_map(np.asarray, mjcf_jit(f)(a, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd)))
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    site = m.site("ft").id
    R = d.site_xmat[site].reshape(3, 3)
    jacp, jacr, jdp, jdr = (np.zeros((3, 3)) for _ in range(4))
    mujoco.mj_jacSite(m, d, jacp, jacr, site)
    mujoco.mj_jacDot(m, d, jdp, jdr, d.site_xpos[site], m.site_bodyid[site])
    J = np.vstack([R.T @ jacp, R.T @ jacr])
    V = J @ qd
    jd = np.concatenate([R.T @ jdp @ qd - np.cross(V[3:], V[:3]), R.T @ jdr @ qd])
    M = np.zeros((3, 3))
    mujoco.mj_fullM(m, d, M)
    d0 = mujoco.MjData(m)
    d0.qpos[:] = q
    mujoco.mj_forward(m, d0)
    assert _rel(out["fk"][0], R) < TOL and _rel(out["fk"][1], d.site_xpos[site]) < TOL
    for key in ("J", "J2"):
        assert _rel(out[key], J) < TOL
    for key in ("jd", "jd2"):
        assert _rel(out[key], jd) < TOL
    assert _rel(out["M"], M) < TOL and _rel(out["h"], d.qfrc_bias) < TOL and _rel(out["g"], d0.qfrc_bias) < TOL
    assert _rel(out["tau"], M @ qdd + d.qfrc_bias) < TOL
    assert _rel(out["tau_no_g"], M @ qdd + d.qfrc_bias - d0.qfrc_bias) < TOL
    links = [m.body(b).id for b in ("l1", "l2", "l3")]
    assert _rel(out["links"][0], d.xmat[links].reshape(-1, 3, 3)) < TOL and _rel(out["links"][1], d.xpos[links]) < TOL
    for x, y in zip(out["terms"], (J, jd, M, d.qfrc_bias), strict=True):
        assert _rel(x, y) < TOL
    # The arm's own numbers: friction, limits, torque limits.
    np.testing.assert_array_equal(np.asarray(a.viscous), [0.3, 0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(a.coulomb_pos), [0.2, 0.0, 0.0])
    np.testing.assert_allclose(np.asarray(a.q_min), [np.radians(-2.0), -np.inf, -np.inf])  # MJCF degrees
    assert a.n == 3 and a.link_bodies == (1, 2, 3)  # the static base is fused into the world
    assert m_arm.nbody == 4  # world, l1, l2, l3: base and hand fused


@pytest.mark.slow
def test_a_float32_model_computes_in_float32(small):
    """In float32 (with x64 off, as MJX in float32 wants) every output is float32 and
    close to the float64 one."""
    _, m_arm, a64 = small
    q, qd = np.array([0.3, -0.4, 0.05]), np.array([0.5, -1.0, 0.2])
    ref = [np.asarray(x) for x in mjcf_jit(MjcfArm.dynamics_terms)(a64, jnp.asarray(q), jnp.asarray(qd))]
    jax.config.update("jax_enable_x64", False)
    try:
        a32 = arm_mjcf.from_model(m_arm, [5.0, 4.0, 3.0], dtype=jnp.float32)
        out = mjcf_jit(MjcfArm.dynamics_terms)(a32, jnp.asarray(q, jnp.float32), jnp.asarray(qd, jnp.float32))
        assert all(x.dtype == jnp.float32 for x in out)
        out = [np.asarray(x) for x in out]
    finally:
        jax.config.update("jax_enable_x64", True)
    for x, y in zip(out, ref, strict=True):
        assert _rel(x, y) < 1e-5


def test_the_copy_holds_the_arm_only_with_its_tendon_armature(puma):
    scene = puma[0]
    m = scene.model
    m_arm = mjcf_model.arm_alone(m, m.body("left_base").id, scene.arms[0].ft_site)
    assert m_arm.nq == m_arm.nv == m_arm.njnt == 6 and m_arm.ngeom == m_arm.nu == m_arm.neq == 0
    assert m_arm.ntendon == 1 and m_arm.tendon_armature[0] == 0.008
    np.testing.assert_allclose(m_arm.body_mass.sum(), m.body_mass[m.body_rootid == m.body("left_base").id].sum())
    np.testing.assert_array_equal(m_arm.jnt_range, m.jnt_range[:6])
    a = _one(scene.nominal.arms, 0)
    np.testing.assert_array_equal(np.asarray(a.viscous), m.dof_damping[:6])
    np.testing.assert_array_equal(np.asarray(a.coulomb_pos), m.dof_frictionloss[:6])
    np.testing.assert_array_equal(np.asarray(a.coulomb_neg), -m.dof_frictionloss[:6])
    np.testing.assert_array_equal(np.asarray(a.q_min), m.jnt_range[:6, 0])
    qd = jnp.linspace(-1.0, 1.0, 6)
    dh = _one(puma[1].nominal.arms, 0)
    np.testing.assert_allclose(arm.friction(a, qd), arm.friction(dh, qd), rtol=1e-12)
    # A base placed elsewhere carries the tool frame with it.
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], [1.0, 2.0, 3.0]
    moved = mjcf_model.arm_alone(m, m.body("left_base").id, scene.arms[0].ft_site, T_world_base=T)
    d_scene, d_moved = mujoco.MjData(m), mujoco.MjData(moved)
    mujoco.mj_kinematics(m, d_scene)
    mujoco.mj_kinematics(moved, d_moved)
    base, ft = m.body("left_base").id, scene.arms[0].ft_site
    R_b = d_scene.xmat[base].reshape(3, 3)
    p_tool_in_base = R_b.T @ (d_scene.site_xpos[ft] - d_scene.xpos[base])
    np.testing.assert_allclose(d_moved.site_xpos[0], T[:3, :3] @ p_tool_in_base + T[:3, 3], atol=1e-12)
    # Like arms give like structures: they stack over arms.
    assert jax.tree_util.tree_structure(_one(scene.nominal.arms, 0)) == jax.tree_util.tree_structure(
        _one(scene.nominal.arms, 1)
    )


@pytest.mark.slow
def test_the_law_runs_on_either_model_without_recompiling(puma, states):
    """The arm module on the MJCF and the lumped-DH models gives the same torques; a
    second state does not compile again."""
    mj, dh = puma
    gains = paper.make_gains(paper.get("fig4"), mj, dtype=jnp.float64)
    f = mjcf_jit(jax.vmap(law.arm_module, in_axes=(None, 0, 0, 0, 0, 0)))
    q, qd, _ = states
    V = jnp.asarray(np.random.default_rng(1).normal(size=(2, 6)))
    F = jnp.asarray(np.random.default_rng(2).normal(size=(2, 6)))
    qs = jnp.stack([q[0], q[1]])
    out_mj = f(gains, mj.nominal.arms, qs, qd[:2], V, F)
    out_dh = f(gains, lumped_dh(dh, mj), qs, qd[:2], V, F)
    assert _rel(out_mj.tau, out_dh.tau) < TOL
    size = f._cache_size()
    f(gains, mj.nominal.arms, qs + 0.01, qd[:2], V, F)
    assert f._cache_size() == size


def _model(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{xml}</worldbody></mujoco>")


LINK = '<inertial pos="0 0 0.05" mass="1" diaginertia="0.01 0.01 0.01"/>'


def test_chain_joints_refuses_what_is_not_one_serial_arm():
    branch = _model(
        f'<body name="base"><body name="a"><joint name="j1" axis="0 1 0"/>{LINK}<site name="tool"/></body>'
        f'<body name="b"><joint name="side" axis="0 1 0"/>{LINK}</body></body>'
    )
    with pytest.raises(ObjimpError, match=r"joint 'side' of the arm is not on the chain to its sensor site"):
        mjcf_model.chain_joints(branch, branch.body("base").id, branch.site("tool").id)
    ball = _model(f'<body name="base"><body><joint name="j1" type="ball"/>{LINK}<site name="tool"/></body></body>')
    with pytest.raises(ObjimpError, match=r"joint 'j1' of the arm is neither a hinge nor a slide"):
        mjcf_model.chain_joints(ball, ball.body("base").id, ball.site("tool").id)
    loose = _model(
        f'<body name="base"><freejoint/>{LINK}<body><joint axis="0 1 0"/>{LINK}<site name="tool"/></body></body>'
    )
    with pytest.raises(ObjimpError, match=r"the arm's base 'base' is not fixed in the world"):
        mjcf_model.chain_joints(loose, loose.body("base").id, loose.site("tool").id)
    two = _model(f'<body name="base"><body>{LINK}</body></body><body name="other"><site name="tool"/></body>')
    with pytest.raises(ObjimpError, match=r"site 'tool' is not on the arm under body 'base'"):
        mjcf_model.chain_joints(two, two.body("base").id, two.site("tool").id)
    ok = _model(
        f'<body name="base"><body><joint name="a" axis="0 1 0"/>{LINK}'
        f'<body pos="0 0 0.1"><joint name="b" axis="1 0 0"/>{LINK}<site name="tool"/></body></body></body>'
    )
    assert mjcf_model.chain_joints(ok, ok.body("base").id, ok.site("tool").id) == [0, 1]


def test_from_model_refuses_a_model_without_a_tool_or_with_bad_limits():
    m = _model(f'<body name="base"><body><joint axis="0 1 0"/>{LINK}<site name="ft"/></body></body>')
    with pytest.raises(ObjimpError, match=r"the arm model has no site 'tool'"):
        arm_mjcf.from_model(m, [1.0])
    m_arm = mjcf_model.arm_alone(m, m.body("base").id, m.site("ft").id)
    with pytest.raises(ObjimpError, match=r"tau_max must be 1 positive torques"):
        arm_mjcf.from_model(m_arm, [1.0, 2.0])
    with pytest.raises(ObjimpError, match=r"tau_max must be 1 positive torques"):
        arm_mjcf.from_model(m_arm, [-1.0])
    a = arm_mjcf.from_model(m_arm, [3.0], dtype=jnp.float64)
    assert a.n == 1 and float(a.q_min[0]) == -np.inf  # an unlimited joint


# A figure-4 descent shortened to 0.15 s (1 cm from t = 0.05 s), on the C engine in float64.
SHORT = dataclasses.replace(
    paper.get("fig4"), name="fig4-short", duration=0.15, move=dict(dp=(0.0, 0.0, -0.01), angle=0.0, t0=0.05, T=0.1)
)


def _run(scene):
    timing = paper.timing_for(SHORT)
    n_windows = round(SHORT.duration / (timing.arm_every * scene.dt))
    ctrl = controller.nominal_controller(scene, paper.make_gains(SHORT, scene, dtype=jnp.float64), timing, jnp.float64)
    out = c_loop.run_c(scene, ctrl, paper.build_task(SHORT, scene, jnp.float64), timing, n_windows)
    return out, jax.tree_util.tree_map(np.asarray, metrics.rollout_metrics("free", out, scene.nominal.grasps))


@pytest.mark.slow
def test_a_closed_loop_descent_gives_the_same_metrics_with_either_model():
    """The MJCF model against the DH model with the flange and sensor lumped into link 6
    (the same arm): the metrics agree to 1e-6 relative (measured ~1e-9); against the DH
    model as shipped (without those 2 × 1e-7 kg) to 1e-4 (measured ~1e-5, the internal
    force, a small difference of large wrist forces, being the most sensitive)."""
    mj = load_scene(SHORT.scene, coulomb_scale=SHORT.coulomb_scale, arm_model="mjcf")
    dh = load_scene(SHORT.scene, coulomb_scale=SHORT.coulomb_scale, arm_model="dh")
    runs = {
        "mjcf": _run(mj),
        "dh_lumped": _run(dataclasses.replace(dh, nominal=dh.nominal.replace(arms=lumped_dh(dh, mj)))),
        "dh": _run(dh),
    }
    out, m = runs["mjcf"]
    assert bool(m["pass"]) and not bool(out.diverged)
    for other, tol in (("dh_lumped", 1e-6), ("dh", 1e-4)):
        out_o, m_o = runs[other]
        for key, value in m.items():
            value, ref = np.asarray(value, float), np.asarray(m_o[key], float)
            assert np.linalg.norm(value - ref) <= tol * max(np.linalg.norm(ref), 1e-12), (other, key, value, ref)
        gap = np.abs(np.asarray(out.records.obj_pos) - np.asarray(out_o.records.obj_pos)).max()
        assert gap < (1e-12 if other == "dh_lumped" else 1e-9), (other, gap)


def test_the_cpus_compiler_option_goes_to_cpu_compiles_only(monkeypatch, small):
    """A GPU's compiler refuses an option it does not know ("No such compile option:
    'xla_cpu_use_fusion_emitters'"): on any backend but the CPU the MJCF arm programs get
    the backend-neutral options only, on the CPU all of them."""
    assert xla_options.backend_options() == xla_options.COMPILER_OPTIONS  # this suite runs on the CPU
    tree = {"arm": small[2]}
    assert xla_options.compiler_options(tree, {"a": 1}) == {"a": 1, **xla_options.COMPILER_OPTIONS}
    assert xla_options.compiler_options({"x": 1.0}, None) is None
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    gpu = xla_options.backend_options()
    assert gpu == {"xla_backend_optimization_level": 3} and xla_options.compiler_options(tree, None) == gpu
