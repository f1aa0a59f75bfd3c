"""Rigid-body maths on SE(3): the one convention used everywhere in the project.

Conventions (written once here, used by every other module):

* A pose ``g_ab = (R_ab, p_ab)`` is frame ``b`` seen from frame ``a``: a point with
  coordinates ``x_b`` in ``b`` has coordinates ``R_ab @ x_b + p_ab`` in ``a``.
* Twists are ``V = [v; ω]`` (linear part first) and are **body** twists: the velocity of the
  moving frame, expressed in the moving frame itself (Murray, Li and Sastry, ch. 2).
* Wrenches are ``F = [f; τ]``, expressed in a frame and taken about its origin.
* ``Ad_g = [[R, p̂ R], [0, R]]`` maps a body twist at frame ``b`` to the same rigid motion
  described at frame ``a`` (``V_a = Ad_{g_ab} V_b``); wrenches map with the transpose
  in the other direction (``F_b = Ad_{g_ab}ᵀ F_a``), so ``V_aᵀ F_a = V_bᵀ F_b``:
  power is the same in every frame.

Every function is written for one pose and broadcasts nowhere; batch with ``jax.vmap``.
Functions with a square root or division at reachable zeros (``so3_log``, ``vee`` based
errors) use the double-``where`` trick so that values *and* gradients are finite there.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def hat(w: Array) -> Array:
    """Skew matrix of a 3-vector: ``hat(w) @ x == cross(w, x)``. (3,) -> (3, 3)."""
    z = jnp.zeros_like(w[0])
    return jnp.stack(
        [
            jnp.stack([z, -w[2], w[1]]),
            jnp.stack([w[2], z, -w[0]]),
            jnp.stack([-w[1], w[0], z]),
        ]
    )


def vee(W: Array) -> Array:
    """Inverse of ``hat`` on the skew part: (3, 3) -> (3,) = ``[W32, W13, W21]``."""
    return jnp.stack([W[2, 1], W[0, 2], W[1, 0]])


def inverse(R: Array, p: Array) -> tuple[Array, Array]:
    """Inverse pose: ``g_ab -> g_ba = (Rᵀ, -Rᵀ p)``."""
    return R.T, -R.T @ p


def compose(R_ab: Array, p_ab: Array, R_bc: Array, p_bc: Array) -> tuple[Array, Array]:
    """``g_ac = g_ab g_bc``."""
    return R_ab @ R_bc, R_ab @ p_bc + p_ab


def adjoint(R: Array, p: Array) -> Array:
    """``Ad_g = [[R, p̂ R], [0, R]]`` (6, 6): body twist at ``b`` -> twist at ``a``."""
    z = jnp.zeros_like(R)
    return jnp.block([[R, hat(p) @ R], [z, R]])


def adjoint_inv(R: Array, p: Array) -> Array:
    """``Ad_g⁻¹ = Ad_{g⁻¹} = [[Rᵀ, -Rᵀ p̂], [0, Rᵀ]]`` (6, 6), without a matrix inverse."""
    z = jnp.zeros_like(R)
    return jnp.block([[R.T, -R.T @ hat(p)], [z, R.T]])


def ad(V: Array) -> Array:
    """Lie bracket matrix ``ad_V = [[ω̂, v̂], [0, ω̂]]`` (6, 6), ``ad_V U = [V, U]``.

    With ``g(t)`` having body twist ``V``, ``d/dt Ad_g = Ad_g ad_V``.
    """
    v, w = V[:3], V[3:]
    z = jnp.zeros((3, 3), V.dtype)
    return jnp.block([[hat(w), hat(v)], [z, hat(w)]])


def block_diag_rot(R: Array) -> Array:
    """``diag(R, R)`` (6, 6): re-expresses a twist or wrench in rotated axes, same point."""
    z = jnp.zeros_like(R)
    return jnp.block([[R, z], [z, R]])


def _safe_norm(x: Array) -> tuple[Array, Array]:
    """Norm with a finite gradient at zero; returns ``(norm, is_small)``."""
    sq = jnp.sum(x * x)
    small = sq < jnp.finfo(x.dtype).eps ** 2
    return jnp.sqrt(jnp.where(small, 1.0, sq)) * jnp.where(small, 0.0, 1.0), small


def so3_exp(w: Array) -> Array:
    """Rodrigues: rotation ``exp(ŵ)`` of the rotation vector ``w`` (3,) -> (3, 3)."""
    sq = jnp.sum(w * w)
    small = sq < 1e-8 if w.dtype == jnp.float64 else sq < 1e-4
    safe_sq = jnp.where(small, 1.0, sq)
    th = jnp.sqrt(safe_sq)
    a = jnp.where(small, 1.0 - sq / 6.0 + sq * sq / 120.0, jnp.sin(th) / th)
    b = jnp.where(small, 0.5 - sq / 24.0 + sq * sq / 720.0, (1.0 - jnp.cos(th)) / safe_sq)
    W = hat(w)
    return jnp.eye(3, dtype=w.dtype) + a * W + b * (W @ W)


def so3_log(R: Array) -> Array:
    """Rotation vector of ``R`` (3, 3) -> (3,), for rotation angles below π.

    Gradient-safe at the identity (Taylor branch); not meant for angles near π.
    """
    s = 0.5 * vee(R - R.T)  # sin(θ) · axis
    c = 0.5 * (jnp.trace(R) - 1.0)  # cos(θ)
    sin_th, small = _safe_norm(s)
    th = jnp.arctan2(sin_th, c)
    safe_sin = jnp.where(small, 1.0, sin_th)
    # θ / sin θ, with its Taylor expansion 1 + θ²/6 at the identity.
    factor = jnp.where(small, 1.0 + (1.0 - c) / 3.0, th / safe_sin)
    return factor * s


def orientation_error(R: Array, R_d: Array) -> Array:
    """Small-angle orientation error of eq. 13a, in the body frame of ``R`` (3,).

    With ``R = [n o a]`` and ``R_d = [n_d o_d a_d]``,
    ``ωθ = ½ [o_d·a − a_d·o, a_d·n − n_d·a, n_d·o − o_d·n]``, which equals
    ``vee(skew(Rᵀ R_d)) = sin(θ)·axis`` of the rotation that takes ``R`` to ``R_d``: it
    matches ``so3_log(Rᵀ R_d)`` to second order and is smooth everywhere (no root).
    """
    M = R.T @ R_d
    return 0.5 * vee(M - M.T)


def pose_error(R: Array, p: Array, R_d: Array, p_d: Array) -> Array:
    """Pose error ``δ = [vθ; ωθ]`` of eq. 13 (6,), desired minus actual, body frame.

    ``vθ = Rᵀ (p_d − p)`` (13b) and ``ωθ`` from :func:`orientation_error` (13a). Both are
    expressed in the axes of the *actual* frame ``(R, p)``, like the body twist.
    """
    return jnp.concatenate([R.T @ (p_d - p), orientation_error(R, R_d)])


def rot_x(a: Array) -> Array:
    """Rotation by angle ``a`` about x."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rot_y(a: Array) -> Array:
    """Rotation by angle ``a`` about y."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rot_z(a: Array) -> Array:
    """Rotation by angle ``a`` about z."""
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def euler_oat(angles: Array) -> Array:
    """Orientation command from Euler angles ``(O, A, T)`` (3,) -> ``R_d`` (3, 3).

    The paper commands orientation as Unimation's O, A, T angles; we take them as the
    z–y–z sequence ``R_d = Rz(O) Ry(A) Rz(T)`` (intrinsic). The body angular velocity of
    a command is derived from ``R_d(t)`` itself (``vee(R_dᵀ Ṙ_d)``, see
    ``objimp_jax.commands``), so the representation singularity at ``A = 0`` never enters
    the control law.
    """
    return rot_z(angles[0]) @ rot_y(angles[1]) @ rot_z(angles[2])


def quat_to_rot(q: Array) -> Array:
    """Unit quaternion ``(w, x, y, z)`` (4,) -> rotation matrix (3, 3)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)]),
            jnp.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)]),
            jnp.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]),
        ]
    )


def rot_to_quat(R: Array) -> Array:
    """Rotation matrix (3, 3) -> unit quaternion ``(w, x, y, z)`` with ``w ≥ 0`` (4,).

    Shepperd's method: the largest of the four candidate pivots is used, so no branch
    divides by a small number.
    """
    tr = jnp.trace(R)
    cands = jnp.stack([tr, R[0, 0], R[1, 1], R[2, 2]])
    i = jnp.argmax(cands)
    # Four candidate quaternions, each well conditioned when its pivot is the largest.
    r0 = jnp.sqrt(jnp.maximum(1.0 + tr, 1e-12))
    q0 = jnp.stack(
        [0.5 * r0, (R[2, 1] - R[1, 2]) / (2 * r0), (R[0, 2] - R[2, 0]) / (2 * r0), (R[1, 0] - R[0, 1]) / (2 * r0)]
    )
    r1 = jnp.sqrt(jnp.maximum(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 1e-12))
    q1 = jnp.stack(
        [(R[2, 1] - R[1, 2]) / (2 * r1), 0.5 * r1, (R[0, 1] + R[1, 0]) / (2 * r1), (R[0, 2] + R[2, 0]) / (2 * r1)]
    )
    r2 = jnp.sqrt(jnp.maximum(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 1e-12))
    q2 = jnp.stack(
        [(R[0, 2] - R[2, 0]) / (2 * r2), (R[0, 1] + R[1, 0]) / (2 * r2), 0.5 * r2, (R[1, 2] + R[2, 1]) / (2 * r2)]
    )
    r3 = jnp.sqrt(jnp.maximum(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 1e-12))
    q3 = jnp.stack(
        [(R[1, 0] - R[0, 1]) / (2 * r3), (R[0, 2] + R[2, 0]) / (2 * r3), (R[1, 2] + R[2, 1]) / (2 * r3), 0.5 * r3]
    )
    q = jnp.stack([q0, q1, q2, q3])[i]
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)
