"""The controller's arm model computed by MJX from an MJCF: any serial arm MuJoCo can load.

:mod:`objimp_jax.arm` holds the PUMA 560's model written out by hand from its DH
parameters. This module computes the same quantities for any arm from an MJX model of
the arm *alone*: its bodies, joints, inertias, armature and fixed tendons copied from a
scene (the subtree under the arm's base, the base fixed at its pose in the world, static
bodies fused into the links that carry them), with the wrist force/torque site as the
tool frame. That model is the controller's own nominal copy: a plant perturbed per world
(mass, friction, ...) leaves it as it was, and it can be changed apart from the plant
(``arm.replace(model=arm.model.replace(...))``).

:func:`dynamics_terms` gives ``J``, ``J̇ q̇``, ``M`` and ``h`` from one pass of MJX's
stages (kinematics, composite inertia, velocities, RNE), which is what the arm module
calls; the other functions run the stages they need.

Call these functions through :mod:`objimp_jax.arm` (``arm.fk``, ``arm.mass_matrix``, ...),
which dispatches on the parameters' type, so the law runs on either model.

Conventions are those of :mod:`objimp_jax.arm`: body twists ``[v; ω]`` of the tool frame
in tool axes, ``τ = M(q) q̈ + h(q, q̇)`` with ``M`` including the armature (dof and fixed
tendon armature, as MuJoCo's ``mj_fullM``) and ``h`` MuJoCo's ``qfrc_bias`` (Coriolis,
centrifugal, gravity); friction kept apart (``arm.friction``: viscous ``dof_damping`` and
symmetric Coulomb ``dof_frictionloss``).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import Array

from objimp_jax._pytree import pytree_dataclass, static_field
from objimp_jax.backends import mjx  # MJX, imported quietly
from objimp_jax.errors import ObjimpError

__all__ = [
    "COMPILER_OPTIONS",
    "TOOL_SITE",
    "MjcfArm",
    "arm_alone",
    "backend_options",
    "bias",
    "body_jacobian",
    "chain_joints",
    "compiler_options",
    "dynamics_terms",
    "fk",
    "from_model",
    "gravity",
    "holds_mjcf_arm",
    "jacobian_and_jdot_qdot",
    "jdot_qdot",
    "jit",
    "link_poses",
    "mass_matrix",
    "rnea",
]

TOOL_SITE = "tool"  # the tool (wrist sensor) site of a model made by arm_alone

# XLA options of every program that holds an MJCF arm model. MJX's stages on an arm alone
# (a handful of bodies, one per tree level) run far slower than they should with two of
# XLA's CPU settings, measured on a ViperX 300 s on the 2-core CPU:
# * below backend optimisation level 1 (``XLA_FLAGS=--xla_backend_optimization_level=0``,
#   or ``objimp tune``'s ``compile = "fast"``) one kinematics pass takes 13 ms against
#   0.2 ms (a whole scene's kinematics does not slow down); level 3 is XLA's default;
# * with XLA's newer CPU fusion emitters (its default) ``dynamics_terms`` of one arm takes
#   7.4 ms against 0.55 ms with the older ones (the PUMA's DH model: 0.17 ms either way).
# The CPU's option goes to CPU compiles only: a GPU's compiler refuses an option it does not
# know ("No such compile option"), so :func:`backend_options` leaves it out there.
COMPILER_OPTIONS = {"xla_backend_optimization_level": 3, "xla_cpu_use_fusion_emitters": False}


@pytree_dataclass
class MjcfArm:
    """Nominal model of one serial arm as an MJX model of the arm alone.

    Attributes:
        model: ``mjx.Model`` of the arm alone (:func:`arm_alone`): ``nq = nv = n``, qpos
            ``i`` is joint ``i`` counted from the base, the base fixed in the world.
        viscous: (n,) joint viscous friction, ``dof_damping`` (N m s/rad).
        coulomb_pos: (n,) Coulomb friction for q̇ > 0, ``dof_frictionloss`` (N m, ≥ 0).
        coulomb_neg: (n,) Coulomb friction for q̇ < 0, ``-dof_frictionloss`` (N m, ≤ 0).
        q_min: (n,) lower joint limits (rad; -inf where the joint is not limited).
        q_max: (n,) upper joint limits (rad; +inf where not limited).
        tau_max: (n,) joint torque limits (N m), symmetric.
        tool_site: site id of the tool (wrist sensor) frame in ``model`` (static).
        link_bodies: body id in ``model`` of the link each joint moves, base outwards
            (static).
    """

    model: Any
    viscous: Array
    coulomb_pos: Array
    coulomb_neg: Array
    q_min: Array
    q_max: Array
    tau_max: Array
    tool_site: int = static_field()
    link_bodies: tuple[int, ...] = static_field()

    @property
    def dtype(self) -> jnp.dtype:
        """Floating dtype of the parameters; every output follows it."""
        return self.tau_max.dtype

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.link_bodies)


def holds_mjcf_arm(tree: Any) -> bool:
    """Whether the pytree ``tree`` holds an :class:`MjcfArm`."""
    leaves = jax.tree_util.tree_leaves(tree, is_leaf=lambda x: isinstance(x, MjcfArm))
    return any(isinstance(x, MjcfArm) for x in leaves)


def backend_options() -> dict[str, Any]:
    """:data:`COMPILER_OPTIONS` for the backend JAX compiles for (its default one): all of
    them on a CPU, elsewhere those that are not the CPU's own (``xla_cpu_*``)."""
    cpu = jax.default_backend() == "cpu"
    return {k: v for k, v in COMPILER_OPTIONS.items() if cpu or not k.startswith("xla_cpu_")}


class _BackendJit:
    """``jax.jit`` of ``fun`` made at first use, once the backend is known (a module may
    wrap its functions at import): calls and attributes (``lower``, ...) go to it."""

    def __init__(self, fun: Any, options: dict[str, Any], kwargs: dict[str, Any]) -> None:
        functools.update_wrapper(self, fun)
        self._fun, self._options, self._kwargs, self._jitted = fun, options, kwargs, None

    def _get(self) -> Any:
        if self._jitted is None:
            opts = {**backend_options(), **self._options}
            self._jitted = jax.jit(self._fun, compiler_options=opts, **self._kwargs)
        return self._jitted

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._get()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_fun", "_options", "_kwargs", "_jitted"):
            raise AttributeError(name)
        return getattr(self._get(), name)


def jit(fun: Any, **kwargs: Any) -> Any:
    """``jax.jit`` of a function of MJCF arm models, with :func:`backend_options` (what the
    package's own programs get from :func:`compiler_options`), made at the first call."""
    return _BackendJit(fun, kwargs.pop("compiler_options", {}), kwargs)


def compiler_options(tree: Any, options: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """XLA compiler options of a program of the arguments ``tree``: ``options``, with
    :func:`backend_options` where ``tree`` holds an MJCF arm model."""
    return {**(options or {}), **backend_options()} if holds_mjcf_arm(tree) else options


# ----------------------------------------------------------------------------------------
# Building the model


def _subtree(m: mujoco.MjModel, root: int) -> list[int]:
    """Bodies of the subtree under ``root`` (itself first), in MuJoCo's order."""
    out = [root]
    for b in range(root + 1, m.nbody):
        if int(m.body_parentid[b]) in out:
            out.append(b)
    return out


def _name(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


def chain_joints(m: mujoco.MjModel, root: int, tool_site: int) -> list[int]:
    """Joint ids of the serial chain from body ``root`` to the body of ``tool_site``.

    Args:
        m: a compiled MuJoCo model.
        root: body id of the arm's base (fixed: no joint on it or above it).
        tool_site: site id of the tool frame, on a body of the subtree under ``root``.

    Returns:
        Joint ids, base outwards.

    Raises:
        ObjimpError: if the site is not under ``root``, the base can move, a joint of the
            chain is not a hinge or a slide, or a joint of the subtree lies off the chain.
    """
    b = int(m.site_bodyid[tool_site])
    path = []
    while b != root:
        if b <= 0:
            raise ObjimpError(
                f"site {_name(m, mujoco.mjtObj.mjOBJ_SITE, tool_site)!r} is not on the arm under body "
                f"{_name(m, mujoco.mjtObj.mjOBJ_BODY, root)!r}"
            )
        path.append(b)
        b = int(m.body_parentid[b])
    b = root
    while b > 0:
        if m.body_jntnum[b]:
            raise ObjimpError(f"the arm's base {_name(m, mujoco.mjtObj.mjOBJ_BODY, root)!r} is not fixed in the world")
        b = int(m.body_parentid[b])
    on_path = set(path)
    joints = []
    for body in _subtree(m, root):
        for j in range(int(m.body_jntadr[body]), int(m.body_jntadr[body] + m.body_jntnum[body])):
            name = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            if body not in on_path:
                raise ObjimpError(f"joint {name!r} of the arm is not on the chain to its sensor site")
            if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ObjimpError(f"joint {name!r} of the arm is neither a hinge nor a slide")
            joints.append(j)
    return joints


def arm_alone(m: mujoco.MjModel, root: int, tool_site: int, T_world_base: np.ndarray | None = None) -> mujoco.MjModel:
    """A MuJoCo model of one arm alone, copied from a scene.

    The copy holds the subtree under ``root`` with its masses, inertias, joints (axis,
    anchor, reference, range, armature, damping, frictionloss) and the fixed tendons
    among its joints (their armature adds to M), and one site ``"tool"`` where
    ``tool_site`` is. It has no geoms, actuators, sensors or equalities: only what the
    controller's model needs. Gravity is the scene's. Static bodies (no joint) are fused
    into the bodies that carry them (MuJoCo's ``fusestatic``: the same dynamics; MJX's
    kinematics of jointless bodies compiles to code tens of times slower on the CPU).
    Bodies carry no names and joints the names ``q0``, ``q1``, ..., so that copies of like
    arms have like structure (they stack over arms).

    Args:
        m: the scene's compiled model.
        root: body id of the arm's base.
        tool_site: site id of the tool (wrist sensor) frame.
        T_world_base: (4, 4) pose of the base in the world; by default the base's pose in
            ``m`` at ``qpos0`` (the base is fixed, so at every state).

    Returns:
        The compiled model; qpos ``i`` is the i-th joint of :func:`chain_joints`.
    """
    joints = chain_joints(m, root, tool_site)
    if T_world_base is None:
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        pos, quat = d.xpos[root].copy(), d.xquat[root].copy()
    else:
        pos, quat = np.asarray(T_world_base[:3, 3], float), np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.asarray(T_world_base[:3, :3], float).reshape(-1))
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # the compiled model's angles (ranges, refs) are radians
    spec.compiler.fusestatic = True
    spec.option.gravity = m.opt.gravity.copy()
    made: dict[int, Any] = {}
    for b in _subtree(m, root):
        parent = spec.worldbody if b == root else made[int(m.body_parentid[b])]
        body_pos, body_quat = (pos, quat) if b == root else (m.body_pos[b], m.body_quat[b])
        made[b] = parent.add_body(
            pos=body_pos,
            quat=body_quat,
            mass=m.body_mass[b],
            ipos=m.body_ipos[b],
            iquat=m.body_iquat[b],
            inertia=m.body_inertia[b],
            explicitinertial=True,
        )
    names = {}
    for i, j in enumerate(joints):
        dof = int(m.jnt_dofadr[j])
        names[j] = f"q{i}"
        made[int(m.jnt_bodyid[j])].add_joint(
            name=names[j],
            type=mujoco.mjtJoint(m.jnt_type[j]),
            axis=m.jnt_axis[j],
            pos=m.jnt_pos[j],
            ref=m.qpos0[m.jnt_qposadr[j]],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE if m.jnt_limited[j] else mujoco.mjtLimited.mjLIMITED_FALSE,
            range=m.jnt_range[j],
            armature=m.dof_armature[dof],
            damping=m.dof_damping[dof],
            frictionloss=m.dof_frictionloss[dof],
        )
    made[int(m.site_bodyid[tool_site])].add_site(name=TOOL_SITE, pos=m.site_pos[tool_site], quat=m.site_quat[tool_site])
    for t in range(m.ntendon):
        wraps = range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t]))
        joint_wraps = (int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT) for w in wraps)
        if all(joint_wraps) and all(int(m.wrap_objid[w]) in names for w in wraps):
            tendon = spec.add_tendon(armature=m.tendon_armature[t])
            for w in wraps:
                tendon.wrap_joint(names[int(m.wrap_objid[w])], m.wrap_prm[w])
    return spec.compile()


def from_model(
    m_arm: mujoco.MjModel,
    tau_max: Sequence[float] | np.ndarray,
    dtype: Any = None,
) -> MjcfArm:
    """The controller's model of one arm from a model of the arm alone (:func:`arm_alone`).

    Args:
        m_arm: the arm alone, with one site named ``"tool"``.
        tau_max: (n,) joint torque limits (N m).
        dtype: floating dtype of all arrays; JAX's default float if ``None``.

    Returns:
        The ``MjcfArm``.

    Raises:
        ObjimpError: if the model is not one serial arm with a ``"tool"`` site, or
            ``tau_max`` has the wrong length or is not positive.
    """
    if dtype is None:
        dtype = jnp.asarray(0.0).dtype
    tool = mujoco.mj_name2id(m_arm, mujoco.mjtObj.mjOBJ_SITE, TOOL_SITE)
    if tool < 0:
        raise ObjimpError(f"the arm model has no site {TOOL_SITE!r}")
    joints = chain_joints(m_arm, 0, tool)
    n = len(joints)
    if m_arm.njnt != n or m_arm.nq != n or m_arm.nv != n:
        raise ObjimpError("the arm model must hold one serial arm and nothing else")
    tau = np.asarray(tau_max, dtype=float).reshape(-1)
    if tau.shape != (n,) or not np.all(tau > 0):
        raise ObjimpError(f"tau_max must be {n} positive torques, got {tau.tolist()}")
    limited = m_arm.jnt_limited[joints].astype(bool)
    lo = np.where(limited, m_arm.jnt_range[joints, 0], -np.inf)
    hi = np.where(limited, m_arm.jnt_range[joints, 1], np.inf)
    mx = mjx.put_model(m_arm)
    mx = jax.tree_util.tree_map(lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, mx)
    fl = m_arm.dof_frictionloss
    return MjcfArm(
        model=mx,
        viscous=jnp.asarray(m_arm.dof_damping, dtype),
        coulomb_pos=jnp.asarray(fl, dtype),
        coulomb_neg=jnp.asarray(-fl, dtype),
        q_min=jnp.asarray(lo, dtype),
        q_max=jnp.asarray(hi, dtype),
        tau_max=jnp.asarray(tau, dtype),
        tool_site=int(tool),
        link_bodies=tuple(int(m_arm.jnt_bodyid[j]) for j in joints),
    )


# ----------------------------------------------------------------------------------------
# Kinematics and dynamics (one arm, one instant)


def _raw(arm: MjcfArm, q: Array, qd: Array | None = None) -> Any:
    """MJX data of the arm at ``(q, q̇)`` (q̇ = 0 if ``None``), in the arm's dtype, no stage run."""
    d = mjx.make_data(arm.model)
    d = jax.tree_util.tree_map(lambda x: x.astype(arm.dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, d)
    d = d.replace(qpos=jnp.asarray(q, arm.dtype))
    return d if qd is None else d.replace(qvel=jnp.asarray(qd, arm.dtype))


def _positions(arm: MjcfArm, q: Array, qd: Array | None = None) -> Any:
    """MJX data at ``(q, q̇)`` with the position stages done (kinematics, com_pos, tendon)."""
    m = arm.model
    d = mjx.com_pos(m, mjx.kinematics(m, _raw(arm, q, qd)))
    return mjx.tendon(m, d) if m.ntendon else d


def fk(arm: MjcfArm, q: Array) -> tuple[Array, Array]:
    """Forward kinematics of the tool frame.

    Args:
        arm: the arm.
        q: (n,) joint positions.

    Returns:
        ``R_world_tool`` (3, 3) and ``p_world_tool`` (3,).
    """
    d = mjx.kinematics(arm.model, _raw(arm, q))
    return d.site_xmat[arm.tool_site].astype(arm.dtype), d.site_xpos[arm.tool_site].astype(arm.dtype)


def link_poses(arm: MjcfArm, q: Array) -> tuple[Array, Array]:
    """World poses of the links the joints move (the body of each joint), base outwards.

    Args:
        arm: the arm.
        q: (n,) joint positions.

    Returns:
        ``R_world_link`` (n, 3, 3) and ``p_world_link`` (n, 3).
    """
    d = mjx.kinematics(arm.model, _raw(arm, q))
    ids = np.asarray(arm.link_bodies)
    return d.xmat[ids].astype(arm.dtype), d.xpos[ids].astype(arm.dtype)


def _jacobian(arm: MjcfArm, d: Any) -> tuple[Array, Array]:
    """Body Jacobian (6, n) of the tool frame, and the tool's orientation ``R_world_tool``,
    from data with the position stages done."""
    m = arm.model
    body = int(m.site_bodyid[arm.tool_site])
    jacp, jacr = mjx.jac(m, d, d.site_xpos[arm.tool_site], body)  # (n, 3) each, world axes
    R = d.site_xmat[arm.tool_site]
    return jnp.concatenate([(jacp @ R).T, (jacr @ R).T], axis=0), R


def _jdot_qdot(arm: MjcfArm, d: Any, J: Array, R: Array) -> Array:
    """``J̇ q̇`` (6,) of the tool's body twist from data with ``com_vel`` done.

    The world-frame ``J̇`` of the tool point is MuJoCo's ``mj_jacDot`` (every dof of the
    arm moves the tool; all are hinges or slides): with the offset ``r`` of the point
    from the subtree's centre of mass and the tool body's velocity ``[ω; v]`` at it,
    ``J̇_p = ċdof_lin + ċdof_ang × r + cdof_ang × ṗ`` and ``J̇_r = ċdof_ang``. Then, with
    ``V_body = [Rᵀ ṗ; Rᵀ ω]`` and ``Ṙᵀ = -ω̂_b Rᵀ``: ``d/dt (Rᵀ ṗ) = Rᵀ p̈ - ω_b × v_b``
    and ``d/dt (Rᵀ ω) = Rᵀ ω̇``, where at q̈ = 0 ``p̈ = J̇_p q̇`` and ``ω̇ = J̇_r q̇``.
    """
    m = arm.model
    body = int(m.site_bodyid[arm.tool_site])
    r = d.site_xpos[arm.tool_site] - d.subtree_com[int(m.body_rootid[body])]
    cvel = d.cvel[body]  # [ω; v at the subtree's centre of mass], world axes
    p_dot = cvel[3:] - jnp.cross(r, cvel[:3])
    cdof, cdof_dot = d.cdof, d.cdof_dot  # (n, 6) each, [angular; linear]
    jdp = cdof_dot[:, 3:] + jnp.cross(cdof_dot[:, :3], r) + jnp.cross(cdof[:, :3], p_dot)
    jdr = cdof_dot[:, :3]
    V = J @ d.qvel
    return jnp.concatenate([R.T @ (d.qvel @ jdp) - jnp.cross(V[3:], V[:3]), R.T @ (d.qvel @ jdr)])


def _mass(arm: MjcfArm, d: Any) -> Array:
    """``M`` (n, n) from data with the position stages done."""
    m = arm.model
    d = mjx.crb(m, d)
    if m.ntendon:
        d = mjx.tendon_armature(m, d)
    return mjx.full_m(m, d)


def _bias(arm: MjcfArm, d: Any) -> Array:
    """``qfrc_bias`` (n,) from data with ``com_vel`` done."""
    m = arm.model
    d = mjx.rne(m, d)
    if m.ntendon:
        d = mjx.tendon_bias(m, d)
    return d.qfrc_bias


def body_jacobian(arm: MjcfArm, q: Array) -> Array:
    """Body Jacobian of the tool frame: ``V_tool_body = J q̇``, rows ``[v; ω]`` in tool axes.

    Args:
        arm: the arm.
        q: (n,) joint positions.

    Returns:
        J: (6, n), column j for joint j.
    """
    return _jacobian(arm, _positions(arm, q))[0].astype(arm.dtype)


def jacobian_and_jdot_qdot(arm: MjcfArm, q: Array, qd: Array) -> tuple[Array, Array]:
    """Body Jacobian and the velocity-product term ``J̇ q̇`` (tool frame), in one pass.

    ``V̇_tool_body = J q̈ + J̇ q̇``.

    Args:
        arm: the arm.
        q: (n,) joint positions.
        qd: (n,) joint velocities.

    Returns:
        ``J`` (6, n) and ``jdot_qdot`` (6,).
    """
    d = mjx.com_vel(arm.model, _positions(arm, q, qd))
    J, R = _jacobian(arm, d)
    return J.astype(arm.dtype), _jdot_qdot(arm, d, J, R).astype(arm.dtype)


def jdot_qdot(arm: MjcfArm, q: Array, qd: Array) -> Array:
    """Velocity-product term ``J̇ q̇`` (6,) of the tool's body twist (``q̈ = 0``)."""
    return jacobian_and_jdot_qdot(arm, q, qd)[1]


def mass_matrix(arm: MjcfArm, q: Array) -> Array:
    """Joint-space inertia ``M(q)`` (n, n), armature included (MuJoCo's ``mj_fullM``).

    Args:
        arm: the arm.
        q: (n,) joint positions.

    Returns:
        (n, n) symmetric positive definite matrix.
    """
    return _mass(arm, _positions(arm, q)).astype(arm.dtype)


def bias(arm: MjcfArm, q: Array, qd: Array) -> Array:
    """Bias forces ``h(q, q̇)`` (n,): Coriolis, centrifugal and gravity (``qfrc_bias``).

    Args:
        arm: the arm.
        q: (n,) joint positions.
        qd: (n,) joint velocities.

    Returns:
        (n,) joint torques.
    """
    return _bias(arm, mjx.com_vel(arm.model, _positions(arm, q, qd))).astype(arm.dtype)


def dynamics_terms(arm: MjcfArm, q: Array, qd: Array) -> tuple[Array, Array, Array, Array]:
    """``J``, ``J̇ q̇``, ``M`` and ``h`` at ``(q, q̇)`` from one pass of MJX's stages.

    Args:
        arm: the arm.
        q: (n,) joint positions.
        qd: (n,) joint velocities.

    Returns:
        ``J`` (6, n), ``jdot_qdot`` (6,), ``M`` (n, n), ``h`` (n,), as the functions of
        those names.
    """
    d = _positions(arm, q, qd)
    M = _mass(arm, d)
    d = mjx.com_vel(arm.model, d)
    J, R = _jacobian(arm, d)
    out = (J, _jdot_qdot(arm, d, J, R), M, _bias(arm, d))
    return tuple(x.astype(arm.dtype) for x in out)  # type: ignore[return-value]


def gravity(arm: MjcfArm, q: Array) -> Array:
    """Gravity torques ``g(q)`` (n,): the joint torques that hold the arm still."""
    return bias(arm, q, jnp.zeros(arm.n, arm.dtype))


def rnea(arm: MjcfArm, q: Array, qd: Array, qdd: Array, g: bool = True) -> Array:
    """Inverse dynamics ``τ = M(q) q̈ + h(q, q̇)`` (n,), friction excluded.

    Args:
        arm: the arm.
        q, qd, qdd: (n,) joint positions, velocities and accelerations.
        g: include gravity (static Python bool).

    Returns:
        (n,) joint torques.
    """
    if not g:
        opt = arm.model.opt
        arm = arm.replace(model=arm.model.replace(opt=opt.replace(gravity=jnp.zeros_like(opt.gravity))))
    return mass_matrix(arm, q) @ jnp.asarray(qdd, arm.dtype) + bias(arm, q, qd)
