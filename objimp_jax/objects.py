"""Rigid-object dynamics at the centre of mass ``O`` and at the contact point ``C`` (eq. 7–9).

All quantities are body quantities: twists ``V = [v; ω]`` and wrenches ``F = [f; τ]`` in
the axes of the object frame. The frame ``C`` sits at ``r`` (object frame) from ``O`` with
the object's orientation (``R_pc = R_po``), so ``g_oc = (I, r)`` and
``V_po = Ad_{g_oc} V_pc = [v_pc + r̂ ω; ω]``. ``r`` is an ordinary (traced) argument of
every function, not part of the object's parameters: the contact point may move on-line.

Gravity (digest §6.3) enters in the body frame: ``g_body = R_poᵀ g_world``.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from objimp_jax import se3
from objimp_jax._pytree import pytree_dataclass


@pytree_dataclass
class ObjectParams:
    """Mass properties of one rigid object.

    Attributes:
      mass: () kg.
      inertia: (3, 3) kg·m², about the centre of mass, object axes.
    """

    mass: Array
    inertia: Array


def gravity_body(R_world_obj: Array, g_world: Array) -> Array:
    """Gravity acceleration in the object's axes (3,)."""
    return R_world_obj.T @ g_world


def offset_adjoint(r: Array) -> Array:
    """``Ad_{g_oc}`` (6, 6) for ``g_oc = (I, r)``: maps ``V_pc`` to ``V_po``."""
    return se3.adjoint(jnp.eye(3, dtype=r.dtype), r)


def twist_at_contact(r: Array, V_po: Array) -> Array:
    """``V_pc = Ad_{g_oc}⁻¹ V_po = [v_po − r̂ ω; ω]`` (6,)."""
    return se3.adjoint_inv(jnp.eye(3, dtype=r.dtype), r) @ V_po


def inertia_at_com(mass: Array, inertia: Array) -> Array:
    """``Ĩ_O = diag(m I_3, I)`` (6, 6), eq. 7."""
    z = jnp.zeros((3, 3), inertia.dtype)
    return jnp.block([[mass * jnp.eye(3, dtype=inertia.dtype), z], [z, inertia]])


def bias_at_com(mass: Array, inertia: Array, V_po: Array, g_body: Array) -> Array:
    """``Q̃_O = [−m g + ω × m v; ω × I ω]`` (6,), eq. 7."""
    v, w = V_po[:3], V_po[3:]
    return jnp.concatenate([-mass * g_body + jnp.cross(w, mass * v), jnp.cross(w, inertia @ w)])


def inertia_at_contact(p: ObjectParams, r: Array) -> Array:
    """``I_O = [[m I_3, m r̂], [0, I]]`` (6, 6), eq. 8 (``= Ĩ_O Ad_{g_oc}``)."""
    return inertia_at_com(p.mass, p.inertia) @ offset_adjoint(r)


def bias_at_contact(p: ObjectParams, r: Array, V_pc: Array, g_body: Array) -> Array:
    """``Q_O = [−m g + ω × m v − m ω × (ω × r); ω × I ω]`` (6,), eq. 9, with ``v = v_pc``."""
    v, w, m = V_pc[:3], V_pc[3:], p.mass
    f = -m * g_body + jnp.cross(w, m * v) - m * jnp.cross(w, jnp.cross(w, r))
    return jnp.concatenate([f, jnp.cross(w, p.inertia @ w)])


def acceleration_at_com(p: ObjectParams, V_po: Array, g_body: Array, F_total: Array) -> Array:
    """Forward dynamics at O: ``V̇_po = Ĩ_O⁻¹ (F_total − Q̃_O)`` (6,), ``F_total = F + F_ext``."""
    return jnp.linalg.solve(inertia_at_com(p.mass, p.inertia), F_total - bias_at_com(p.mass, p.inertia, V_po, g_body))
