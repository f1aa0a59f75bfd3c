"""The controller's arm model computed by MJX from an MJCF: any serial arm MuJoCo can load.

One implementation of :class:`objimp_jax.arm.ArmModel` (its conventions hold here); the
other, :class:`objimp_jax.arm_dh.ArmParams`, is the PUMA 560's written out by hand from its
DH parameters. This one computes the same quantities for any arm from an MJX model of the
arm *alone* (:func:`objimp_jax.mjcf_model.arm_alone`: its bodies, joints, inertias, armature
and fixed tendons copied from a scene, the base fixed at its pose in the world, static bodies
fused into the links that carry them), with the wrist force/torque site as the tool frame.
That model is the controller's own nominal copy: a plant perturbed per world (mass,
friction, ...) leaves it as it was, and it can be changed apart from the plant
(``arm.replace(model=arm.model.replace(...))``).

:meth:`MjcfArm.dynamics_terms` gives ``J``, ``J̇ q̇``, ``M`` and ``h`` from one pass of MJX's
stages (kinematics, composite inertia, velocities, RNE), which is what the arm module
calls; the other methods run the stages they need. ``M`` includes the dof and fixed-tendon
armature (as MuJoCo's ``mj_fullM``), ``h`` is MuJoCo's ``qfrc_bias``; friction is kept
apart (:func:`objimp_jax.arm.friction`: viscous ``dof_damping`` and symmetric Coulomb
``dof_frictionloss``). Programs of these models compile with
:data:`objimp_jax.xla_options.COMPILER_OPTIONS`.
"""

from __future__ import annotations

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
from objimp_jax.mjcf_model import TOOL_SITE, chain_joints

__all__ = ["MjcfArm", "from_model"]


@pytree_dataclass
class MjcfArm:
    """Nominal model of one serial arm as an MJX model of the arm alone, an
    :class:`~objimp_jax.arm.ArmModel` computed by MJX's stages.

    Attributes:
        model: ``mjx.Model`` of the arm alone (:func:`objimp_jax.mjcf_model.arm_alone`):
            ``nq = nv = n``, qpos ``i`` is joint ``i`` counted from the base, the base fixed
            in the world.
        viscous: (n,) joint viscous friction, ``dof_damping`` (N m s/rad).
        coulomb_pos: (n,) Coulomb friction for q̇ > 0, ``dof_frictionloss`` (N m, ≥ 0).
        coulomb_neg: (n,) Coulomb friction for q̇ < 0, ``-dof_frictionloss`` (N m, ≤ 0).
        q_min: (n,) lower joint limits (rad; -inf where the joint is not limited).
        q_max: (n,) upper joint limits (rad; +inf where not limited).
        tau_max: (n,) joint torque limits (N m), symmetric.
        q_rest: (n,) rest posture (rad): what the arm module's null-space term holds the
            self-motion of a redundant arm (n > 6) to (:func:`objimp_jax.law.null_space_torque`);
            a scene's arm has its home posture. Unused for n = 6.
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
    q_rest: Array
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

    def link_poses(self, q: Array) -> tuple[Array, Array]:
        """World poses of the body each joint moves, base outwards."""
        d = mjx.kinematics(self.model, _raw(self, q))
        ids = np.asarray(self.link_bodies)
        return d.xmat[ids].astype(self.dtype), d.xpos[ids].astype(self.dtype)

    def fk(self, q: Array) -> tuple[Array, Array]:
        """Pose of the tool site after MJX's kinematics."""
        d = mjx.kinematics(self.model, _raw(self, q))
        return d.site_xmat[self.tool_site].astype(self.dtype), d.site_xpos[self.tool_site].astype(self.dtype)

    def body_jacobian(self, q: Array) -> Array:
        """MJX's world-axes Jacobian of the tool point, rotated into tool axes."""
        return _jacobian(self, _positions(self, q))[0].astype(self.dtype)

    def jacobian_and_jdot_qdot(self, q: Array, qd: Array) -> tuple[Array, Array]:
        """``J`` and ``J̇ q̇`` from one pass of the position stages and ``com_vel``."""
        d = mjx.com_vel(self.model, _positions(self, q, qd))
        J, R = _jacobian(self, d)
        return J.astype(self.dtype), _jdot_qdot(self, d, J, R).astype(self.dtype)

    def jdot_qdot(self, q: Array, qd: Array) -> Array:
        """``J̇ q̇`` from :meth:`jacobian_and_jdot_qdot`."""
        return self.jacobian_and_jdot_qdot(q, qd)[1]

    def rnea(self, q: Array, qd: Array, qdd: Array, g: bool = True) -> Array:
        """``M q̈ + h``, with the model's gravity set to zero where ``g`` is false."""
        arm = self
        if not g:
            opt = arm.model.opt
            arm = arm.replace(model=arm.model.replace(opt=opt.replace(gravity=jnp.zeros_like(opt.gravity))))
        return arm.mass_matrix(q) @ jnp.asarray(qdd, arm.dtype) + arm.bias(q, qd)

    def mass_matrix(self, q: Array) -> Array:
        """MuJoCo's ``mj_fullM`` after the position stages and ``crb``."""
        return _mass(self, _positions(self, q)).astype(self.dtype)

    def bias(self, q: Array, qd: Array) -> Array:
        """MuJoCo's ``qfrc_bias`` after the position stages, ``com_vel`` and ``rne``."""
        return _bias(self, mjx.com_vel(self.model, _positions(self, q, qd))).astype(self.dtype)

    def gravity(self, q: Array) -> Array:
        """``g(q)``: :meth:`bias` at ``q̇ = 0``."""
        return self.bias(q, jnp.zeros(self.n, self.dtype))

    def dynamics_terms(self, q: Array, qd: Array) -> tuple[Array, Array, Array, Array]:
        """``J``, ``J̇ q̇``, ``M`` and ``h`` from one pass of MJX's stages."""
        d = _positions(self, q, qd)
        M = _mass(self, d)
        d = mjx.com_vel(self.model, d)
        J, R = _jacobian(self, d)
        out = (J, _jdot_qdot(self, d, J, R), M, _bias(self, d))
        return tuple(x.astype(self.dtype) for x in out)  # type: ignore[return-value]


def from_model(
    m_arm: mujoco.MjModel,
    tau_max: Sequence[float] | np.ndarray,
    dtype: Any = None,
    q_rest: Sequence[float] | np.ndarray | None = None,
) -> MjcfArm:
    """The controller's model of one arm from a model of the arm alone
    (:func:`objimp_jax.mjcf_model.arm_alone`).

    Args:
        m_arm: the arm alone, with one site named ``"tool"``.
        tau_max: (n,) joint torque limits (N m).
        dtype: floating dtype of all arrays; JAX's default float if ``None``.
        q_rest: (n,) rest posture of the self-motion (rad); the model's ``qpos0`` if ``None``.

    Returns:
        The ``MjcfArm``.

    Raises:
        ObjimpError: if the model is not one serial arm with a ``"tool"`` site, or
            ``tau_max`` or ``q_rest`` has the wrong length or bad numbers.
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
    rest = np.asarray(m_arm.qpos0 if q_rest is None else q_rest, dtype=float).reshape(-1)
    if rest.shape != (n,) or not np.all(np.isfinite(rest)):
        raise ObjimpError(f"q_rest must be {n} finite joint positions, got {rest.tolist()}")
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
        q_rest=jnp.asarray(rest, dtype),
        tool_site=int(tool),
        link_bodies=tuple(int(m_arm.jnt_bodyid[j]) for j in joints),
    )


# ----------------------------------------------------------------------------------------
# MJX stages (one arm, one instant)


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
