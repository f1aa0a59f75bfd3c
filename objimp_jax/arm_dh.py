"""The PUMA 560's model written out by hand from its standard DH parameters, in closed form.

One implementation of :class:`objimp_jax.arm.ArmModel` (its conventions hold here); the
other, :class:`objimp_jax.arm_mjcf.MjcfArm`, computes the same quantities by MJX for any
MJCF arm. The DH model stays as a check of it (``tests/test_arm_mjcf.py``).

- Standard Denavit–Hartenberg links as in Corke's ``DHLink``:
  ``T_{j-1,j} = Rz(θ_j) Tz(d_j) Tx(a_j) Rx(α_j)``, ``θ_j = q_j + offset_j``. Frame 0 is the
  arm's base frame, frame ``j`` is fixed to link ``j``, joint ``j`` turns about ``z_{j-1}``.
- World pose of the tool: ``T_world_tool = T_world_base · T_01 ⋯ T_56 · T_link6_tool``.
- ``M`` includes the rotor armature ``J_m G²``. Arrays follow the dtype of the
  ``ArmParams`` (float32 or float64).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax._pytree import pytree_dataclass
from objimp_jax.errors import ObjimpError

__all__ = ["N_JOINTS", "PUMA560_TAU_MAX", "ArmParams", "puma560"]

N_JOINTS = 6

# Joint torque limits (N m) of the Webots ``Puma560`` model; the toolbox gives none.
PUMA560_TAU_MAX = (97.6, 186.4, 89.4, 24.2, 20.1, 21.3)


@pytree_dataclass
class ArmParams:
    """Nominal parameters of one 6-joint arm in standard DH form, an :class:`~objimp_jax.arm.ArmModel`
    computed in closed form. All fields are arrays.

    Attributes:
        d: (6,) DH link offsets d_j (m).
        a: (6,) DH link lengths a_j (m).
        alpha: (6,) DH link twists α_j (rad).
        offset: (6,) joint offsets (rad), θ_j = q_j + offset_j (zero for the PUMA 560).
        m: (6,) link masses (kg).
        r: (6, 3) centre of mass of link j, in DH frame j (m).
        I: (6, 3, 3) inertia of link j about its centre of mass, in DH frame j (kg m²).
        armature: (6,) joint-side rotor inertia J_m G² (kg m²).
        viscous: (6,) joint-side viscous friction B G² (N m s/rad).
        coulomb_pos: (6,) joint-side Coulomb friction |G| T_c⁺ for q̇ > 0 (N m, ≥ 0).
        coulomb_neg: (6,) joint-side Coulomb friction |G| T_c⁻ for q̇ < 0 (N m, ≤ 0).
        q_min: (6,) lower joint limits (rad).
        q_max: (6,) upper joint limits (rad).
        tau_max: (6,) joint torque limits (N m), symmetric.
        T_world_base: (4, 4) pose of DH frame 0 in the world frame.
        T_link6_tool: (4, 4) pose of the tool (wrist sensor) frame in DH frame 6.
        g_world: (3,) gravitational acceleration in the world frame (m/s²).
    """

    d: jax.Array
    a: jax.Array
    alpha: jax.Array
    offset: jax.Array
    m: jax.Array
    r: jax.Array
    I: jax.Array
    armature: jax.Array
    viscous: jax.Array
    coulomb_pos: jax.Array
    coulomb_neg: jax.Array
    q_min: jax.Array
    q_max: jax.Array
    tau_max: jax.Array
    T_world_base: jax.Array
    T_link6_tool: jax.Array
    g_world: jax.Array

    @property
    def dtype(self) -> jnp.dtype:
        """Floating dtype of the parameters; every output follows it."""
        return self.d.dtype

    @property
    def n(self) -> int:
        """Number of joints."""
        return N_JOINTS

    def link_poses(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """World poses of the DH link frames 1..6 (entry j-1 is frame j)."""
        R, p = _frames_base(self, q)
        return _base_to_world(self, R[1:], p[1:])

    def fk(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Tool pose ``T_world_tool = T_world_base · T_01 ⋯ T_56 · T_link6_tool``."""
        R, p = _frames_base(self, q)
        R_bt, p_bt = _tool_in_base(self, R[-1], p[-1])
        return _base_to_world(self, R_bt, p_bt)

    def body_jacobian(self, q: jax.Array) -> jax.Array:
        """Body Jacobian of the tool frame from the joint axes ``z_{j-1}`` and origins
        ``o_{j-1}``: column j is ``[R_btᵀ (z × (p_tool - o)); R_btᵀ z]``. It does not depend
        on the base pose."""
        R, p = _frames_base(self, q)
        R_bt, p_bt = _tool_in_base(self, R[-1], p[-1])
        # Joint j turns about z_{j-1} through the origin of frame j-1 (base-frame vectors).
        z_base = R[:N_JOINTS, :, 2]
        v_base = jnp.cross(z_base, p_bt[None, :] - p[:N_JOINTS])
        J_v = (v_base @ R_bt).T  # R_btᵀ v for every column
        J_w = (z_base @ R_bt).T
        return jnp.concatenate([J_v, J_w], axis=0)

    def jacobian_and_jdot_qdot(self, q: jax.Array, qd: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``J`` and ``J̇ q̇``, the latter exactly by forward-mode differentiation of ``J`` along ``q̇``."""
        q = _as(self, q)
        qd = _as(self, qd)
        J, J_dot = jax.jvp(lambda q_: self.body_jacobian(q_), (q,), (qd,))
        return J, J_dot @ qd

    def jdot_qdot(self, q: jax.Array, qd: jax.Array) -> jax.Array:
        """``J̇ q̇`` from :meth:`jacobian_and_jdot_qdot`."""
        return self.jacobian_and_jdot_qdot(q, qd)[1]

    def rnea(self, q: jax.Array, qd: jax.Array, qdd: jax.Array, g: bool = True) -> jax.Array:
        """Inverse dynamics by recursive Newton–Euler, the armature as ``armature * q̈``.

        The recursion runs in the base frame, where the outward pass (velocities and
        accelerations) and the inward pass (forces and moments) become cumulative sums over
        links, so it is a handful of vectorised operations rather than a chain of small ones.
        """
        q, qd, qdd = _as(self, q), _as(self, qd), _as(self, qdd)
        z, o, c, I_c = _link_inertias_base(self, q)
        zero3 = jnp.zeros((1, 3), dtype=self.dtype)

        # Outward: link j turns at ω_j = Σ_{i≤j} z_i q̇_i; the axis z_j is fixed in link j-1.
        z_qd = z * qd[:, None]
        w = jnp.cumsum(z_qd, axis=0)
        w_parent = jnp.concatenate([zero3, w[:-1]], axis=0)
        dw = jnp.cumsum(z * qdd[:, None] + jnp.cross(w_parent, z_qd), axis=0)
        # Origin o_{j-1} lies on joint j's axis, so links j-1 and j share its acceleration.
        link = o[1:] - o[:-1]
        a0 = -(self.T_world_base[:3, :3].T @ self.g_world) if g else zero3[0]
        a_o = a0[None, :] + jnp.cumsum(jnp.cross(dw, link) + jnp.cross(w, jnp.cross(w, link)), axis=0)
        rc = c - o[1:]
        a_c = a_o + jnp.cross(dw, rc) + jnp.cross(w, jnp.cross(w, rc))

        # Inward: link j-1 exerts on link j the sum of all outboard inertial wrenches.
        F = self.m[:, None] * a_c
        N = jnp.einsum("jab,jb->ja", I_c, dw) + jnp.cross(w, jnp.einsum("jab,jb->ja", I_c, w))
        f = _reverse_cumsum(F)
        n = _reverse_cumsum(N + jnp.cross(c, F)) - jnp.cross(o[:-1], f)  # about o_{j-1}
        return jnp.sum(z * n, axis=-1) + self.armature * qdd

    def mass_matrix(self, q: jax.Array) -> jax.Array:
        """``M = Σ_j m_j J_{v,j}ᵀ J_{v,j} + J_{ω,j}ᵀ I_j J_{ω,j} + diag(armature)``, with
        ``J_{v,j}``, ``J_{ω,j}`` the base-frame Jacobians of link j's centre of mass."""
        z, o, c, I_c = _link_inertias_base(self, q)
        # outboard[j, i] = 1 where joint i moves link j (i ≤ j).
        outboard = jnp.tril(jnp.ones((N_JOINTS, N_JOINTS), dtype=self.dtype))
        z_ji = jnp.broadcast_to(z[None, :, :], (N_JOINTS, N_JOINTS, 3))
        lever = c[:, None, :] - o[None, :N_JOINTS, :]
        Jv = jnp.cross(z_ji, lever) * outboard[:, :, None]  # (link, joint, 3)
        Jw = z_ji * outboard[:, :, None]
        M = jnp.einsum("j,jia,jka->ik", self.m, Jv, Jv)
        M = M + jnp.einsum("jia,jab,jkb->ik", Jw, I_c, Jw)
        M = 0.5 * (M + M.T)
        return M + jnp.diag(self.armature)

    def bias(self, q: jax.Array, qd: jax.Array) -> jax.Array:
        """``h(q, q̇)``: :meth:`rnea` at ``q̈ = 0``."""
        return self.rnea(q, qd, jnp.zeros(N_JOINTS, dtype=self.dtype), g=True)

    def gravity(self, q: jax.Array) -> jax.Array:
        """``g(q)``: :meth:`rnea` at ``q̇ = q̈ = 0``."""
        zero = jnp.zeros(N_JOINTS, dtype=self.dtype)
        return self.rnea(q, zero, zero, g=True)

    def dynamics_terms(self, q: jax.Array, qd: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
        """``J``, ``J̇ q̇``, ``M``, ``h`` from :meth:`jacobian_and_jdot_qdot`, :meth:`mass_matrix`
        and :meth:`bias`."""
        J, jd = self.jacobian_and_jdot_qdot(q, qd)
        return J, jd, self.mass_matrix(q), self.bias(q, qd)


def _check_transform(name: str, T: np.ndarray) -> None:
    """Raise ``ObjimpError`` unless ``T`` is a (4, 4) rigid transform."""
    if T.shape != (4, 4):
        raise ObjimpError(f"{name} must have shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ObjimpError(f"{name} has non-finite entries")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
        raise ObjimpError(f"{name} has a rotation block that is not a proper rotation")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ObjimpError(f"{name} must have last row [0, 0, 0, 1], got {T[3].tolist()}")


def puma560(
    T_world_base: np.ndarray | jax.Array | None = None,
    T_link6_tool: np.ndarray | jax.Array | None = None,
    dtype: jnp.dtype | None = None,
) -> ArmParams:
    """Nominal PUMA 560 parameters (Corke's toolbox ``models.DH.Puma560``).

    Kinematics and dynamics follow ``shared/puma560/PARAMETERS.md``: standard DH with the
    pedestal in d_1 (0.67183 m), end frame at the wrist centre (d_6 = 0), link frames = DH
    frames, gravity [0, 0, -9.81] in the world frame. Armature J_m G², viscous B G² and
    Coulomb |G| T_c are referred to the joint side. Torque limits are those of the Webots
    ``Puma560`` model: 97.6, 186.4, 89.4, 24.2, 20.1, 21.3 N m.

    Args:
        T_world_base: (4, 4) pose of DH frame 0 in the world; identity if ``None``.
        T_link6_tool: (4, 4) pose of the tool frame in DH frame 6; identity if ``None``.
            (The flange lies about 0.056 m along z_6 from the wrist centre.)
        dtype: floating dtype of all arrays; JAX's default float if ``None``.

    Returns:
        The ``ArmParams``.

    Raises:
        ObjimpError: if a transform is not a (4, 4) rigid transform.
    """
    if dtype is None:
        dtype = jnp.asarray(0.0).dtype
    T_b = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=np.float64)
    T_t = np.eye(4) if T_link6_tool is None else np.asarray(T_link6_tool, dtype=np.float64)
    _check_transform("T_world_base", T_b)
    _check_transform("T_link6_tool", T_t)

    deg = math.pi / 180.0
    G = np.array([-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686])
    Jm = np.array([200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6])
    B = np.array([1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6])
    Tc_pos = np.array([0.395, 0.126, 0.132, 11.2e-3, 9.26e-3, 3.96e-3])
    Tc_neg = np.array([-0.435, -0.071, -0.105, -16.9e-3, -14.5e-3, -10.5e-3])
    I_diag = np.array(
        [
            [0.0, 0.35, 0.0],
            [0.13, 0.524, 0.539],
            [0.066, 0.086, 0.0125],
            [1.8e-3, 1.3e-3, 1.8e-3],
            [0.3e-3, 0.4e-3, 0.3e-3],
            [0.15e-3, 0.15e-3, 0.04e-3],
        ]
    )
    values = dict(
        d=np.array([0.67183, 0.0, 0.15005, 0.4318, 0.0, 0.0]),
        a=np.array([0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]),
        alpha=np.array([math.pi / 2, 0.0, -math.pi / 2, math.pi / 2, -math.pi / 2, 0.0]),
        offset=np.zeros(N_JOINTS),
        m=np.array([0.0, 17.4, 4.8, 0.82, 0.34, 0.09]),
        r=np.array(
            [
                [0.0, 0.0, 0.0],
                [-0.3638, 0.006, 0.2275],
                [-0.0203, -0.0141, 0.070],
                [0.0, 0.019, 0.0],
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 0.032],
            ]
        ),
        I=np.stack([np.diag(row) for row in I_diag]),
        armature=Jm * G**2,
        viscous=B * G**2,
        coulomb_pos=np.abs(G) * Tc_pos,
        coulomb_neg=np.abs(G) * Tc_neg,
        q_min=np.array([-160.0, -45.0, -225.0, -110.0, -100.0, -266.0]) * deg,
        q_max=np.array([160.0, 225.0, 45.0, 170.0, 100.0, 266.0]) * deg,
        tau_max=np.array(PUMA560_TAU_MAX),
        T_world_base=T_b,
        T_link6_tool=T_t,
        g_world=np.array([0.0, 0.0, -9.81]),
    )
    return ArmParams(**{k: jnp.asarray(v, dtype=dtype) for k, v in values.items()})


# ----------------------------------------------------------------------------------------
# Closed-form kinematics and dynamics (one arm, one instant)


def _as(params: ArmParams, x: jax.Array) -> jax.Array:
    """``x`` as an array of the parameters' dtype."""
    return jnp.asarray(x, dtype=params.dtype)


def _dh_transforms(params: ArmParams, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Link-to-link DH transforms ``T_{j-1,j}`` for all joints.

    Args:
        params: the arm.
        q: (6,) joint angles (rad).

    Returns:
        ``R_prev_link`` (6, 3, 3) and ``p_prev_link`` (6, 3): pose of frame j in frame j-1.
    """
    theta = _as(params, q) + params.offset
    ct, st = jnp.cos(theta), jnp.sin(theta)
    ca, sa = jnp.cos(params.alpha), jnp.sin(params.alpha)
    zero, one = jnp.zeros_like(ct), jnp.ones_like(ct)
    R = jnp.stack(
        [
            jnp.stack([ct, -st * ca, st * sa], axis=-1),
            jnp.stack([st, ct * ca, -ct * sa], axis=-1),
            jnp.stack([zero, sa * one, ca * one], axis=-1),
        ],
        axis=-2,
    )
    p = jnp.stack([params.a * ct, params.a * st, params.d * one], axis=-1)
    return R, p


def _frames_base(params: ArmParams, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Poses of DH frames 0..6 in the base frame (frame 0).

    Returns:
        ``R_base_frame`` (7, 3, 3) and ``p_base_frame`` (7, 3).
    """
    R_rel, p_rel = _dh_transforms(params, q)
    R = jnp.eye(3, dtype=params.dtype)
    p = jnp.zeros(3, dtype=params.dtype)
    Rs, ps = [R], [p]
    for j in range(N_JOINTS):
        p = p + R @ p_rel[j]
        R = R @ R_rel[j]
        Rs.append(R)
        ps.append(p)
    return jnp.stack(Rs), jnp.stack(ps)


def _tool_in_base(params: ArmParams, R_base_6: jax.Array, p_base_6: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Pose of the tool frame in the base frame from the pose of DH frame 6."""
    R_6_tool = params.T_link6_tool[:3, :3]
    p_6_tool = params.T_link6_tool[:3, 3]
    return R_base_6 @ R_6_tool, p_base_6 + R_base_6 @ p_6_tool


def _base_to_world(params: ArmParams, R: jax.Array, p: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Map poses (..., 3, 3), (..., 3) in the base frame to the world frame."""
    R_wb = params.T_world_base[:3, :3]
    p_wb = params.T_world_base[:3, 3].reshape((1,) * (p.ndim - 1) + (3,))
    return jnp.einsum("ab,...bc->...ac", R_wb, R), p_wb + p @ R_wb.T


def _link_inertias_base(params: ArmParams, q: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Joint axes and link inertial data, all in the base frame.

    Returns:
        ``z`` (6, 3): unit axis of joint j (z of frame j-1), ``o`` (7, 3): origins of DH
        frames 0..6, ``c`` (6, 3): centre of mass of link j, ``I_c`` (6, 3, 3): inertia of
        link j about its centre of mass, in base axes.
    """
    R, o = _frames_base(params, q)
    R_link = R[1:]
    z = R[:N_JOINTS, :, 2]
    c = o[1:] + jnp.einsum("jab,jb->ja", R_link, params.r)
    I_c = jnp.einsum("jab,jbc,jdc->jad", R_link, params.I, R_link)
    return z, o, c, I_c


def _reverse_cumsum(x: jax.Array) -> jax.Array:
    """Sum over links j..6 for every j (axis 0)."""
    return jnp.cumsum(x[::-1], axis=0)[::-1]
