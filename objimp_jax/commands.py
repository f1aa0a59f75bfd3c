"""Commanded object motion: smooth pose profiles and the body twist and acceleration they imply.

A profile is a pure function of time ``t -> (R_d(t), p_d(t))`` for the frame C. Its body
twist ``V_d = [R_dᵀ ṗ_d; vee(R_dᵀ Ṙ_d)]`` and acceleration ``V̇_d`` are obtained by
forward-mode differentiation of the profile itself, so they are exact and consistent with
the pose for any profile a user writes.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax import se3
from objimp_jax._pytree import pytree_dataclass

PoseFn = Callable[[Array], tuple[Array, Array]]


def quintic(s: Array) -> Array:
    """Minimum-jerk blend ``10s³ − 15s⁴ + 6s⁵`` of ``s`` clipped to [0, 1]: zero velocity and
    acceleration at both ends."""
    s = jnp.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


@pytree_dataclass
class PoseProfile:
    """A move from a start pose: a translation plus a rotation about a fixed world axis.

    Between ``t0`` and ``t0 + duration`` the blend ``s`` goes 0 -> 1 along :func:`quintic`;
    ``R_d = exp(s θ â) R0`` and ``p_d = pivot + exp(s θ â) (p0 − pivot) + s Δp``.

    Attributes:
      R0: (3, 3) start orientation (world).
      p0: (3,) start position of C (world), m.
      dp: (3,) total translation, m.
      axis: (3,) unit rotation axis (world).
      angle: () total rotation, rad.
      pivot: (3,) a point on the rotation axis (world), m.
      t0: () start time, s.
      duration: () s.
    """

    R0: Array
    p0: Array
    dp: Array
    axis: Array
    angle: Array
    pivot: Array
    t0: Array
    duration: Array

    def __call__(self, t: Array) -> tuple[Array, Array]:
        s = quintic((t - self.t0) / self.duration)
        R_rot = se3.so3_exp(s * self.angle * self.axis)
        return R_rot @ self.R0, self.pivot + R_rot @ (self.p0 - self.pivot) + s * self.dp


def body_twist_of(pose_fn: PoseFn, t: Array) -> tuple[Array, Array, Array]:
    """``(R, p, V)`` of a pose trajectory at ``t``: ``V = [Rᵀ ṗ; vee(Rᵀ Ṙ)]`` (6,)."""
    (R, p), (Rdot, pdot) = jax.jvp(pose_fn, (t,), (jnp.ones_like(t),))
    return R, p, jnp.concatenate([R.T @ pdot, se3.vee(R.T @ Rdot)])


def pose_twist_accel(pose_fn: PoseFn, t: Array) -> tuple[Array, Array, Array, Array]:
    """``(R_d, p_d, V_d, V̇_d)`` of a pose trajectory at ``t``, body frame of C."""

    def twist(tt):
        return body_twist_of(pose_fn, tt)[2]

    R, p, _ = body_twist_of(pose_fn, t)
    V, A = jax.jvp(twist, (t,), (jnp.ones_like(t),))
    return R, p, V, A
