"""The paper's bounds, measured from the simulator's true wrenches along a whole run.

All functions take the records of one world (leading axis T) and are pure JAX, so they
vmap over a batch of worlds.

Internal wrench. The hands' true wrenches ``F_i`` (world axes, about grasp point ``p_i``)
are moved to the centre of mass, ``F = W f`` with ``W = [[I, 0], [(p_i − p_o)^, I]]``
blocks; the internal part is the part of ``f`` that does not reach ``F``,
``f_int = (I − W⁺ W) f`` (Moore–Penrose, the same for every arm): for two arms squeezing
a bar it is ``±`` half the difference of their pulls.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax import se3
from objimp_jax.rollout import Record

# Bounds of the paper (experiment 1, figure 4; experiment 2, figure 5), SI units.
POS_ERR_BOUND = 1.0e-3  # m, every axis
INT_FORCE_BOUND = 1.0  # N, every axis
INT_MOMENT_BOUND = 1.0  # N·m, every axis
FORCE_CMD = 10.0  # N
FORCE_TOL = 0.5  # N
SETTLE_AFTER_CONTACT = 1.0  # s
HOLD_AFTER_CONTACT = 2.0  # s
CONTACT_THRESHOLD = 0.2  # N on the scale: first physical contact


def internal_wrenches(grasp_pos_w: Array, grasp_wrench_w: Array, obj_pos: Array) -> Array:
    """(k, 6) internal part of the hands' wrenches at one instant, world axes, about each
    grasp point."""
    k = grasp_pos_w.shape[0]
    eye, z = jnp.eye(3, dtype=obj_pos.dtype), jnp.zeros((3, 3), obj_pos.dtype)
    W = jnp.concatenate([jnp.block([[eye, z], [se3.hat(grasp_pos_w[i] - obj_pos), eye]]) for i in range(k)], axis=1)
    f = grasp_wrench_w.reshape(-1)
    f_int = f - jnp.linalg.pinv(W) @ (W @ f)
    return f_int.reshape(k, 6)


def _internal_series(rec: Record) -> Array:
    return jax.vmap(internal_wrenches)(rec.grasp_pos_w, rec.grasp_wrench_w, rec.obj_pos)  # (T, k, 6)


def orientation_error_series(rec: Record) -> Array:
    """(T,) angle between the measured and commanded orientation, rad."""

    def one(q, q_cmd):
        return jnp.linalg.norm(se3.so3_log(se3.quat_to_rot(q).T @ se3.quat_to_rot(q_cmd)))

    return jax.vmap(one)(rec.obj_quat, rec.obj_quat_cmd)


def free_motion_metrics(rec: Record, start: float = 0.0) -> dict[str, Array]:
    """Figure 4 bounds over the run from ``start`` on (the whole run by default).

    Returns peak position error per axis (m), peak internal force and moment per axis
    (over arms), the peak internal force along world Y, the peak orientation error, and
    the pass flags.
    """
    mask = (rec.t >= start)[:, None]
    pos_err = jnp.max(jnp.where(mask, jnp.abs(rec.obj_pos - rec.obj_pos_cmd), 0.0), axis=0)
    f_int = jnp.abs(_internal_series(rec))  # (T, k, 6)
    f_int = jnp.where(mask[:, :, None], f_int, 0.0)
    int_force = jnp.max(f_int[..., :3], axis=(0, 1))
    int_moment = jnp.max(f_int[..., 3:], axis=(0, 1))
    rot_err = jnp.max(jnp.where(mask[:, 0], orientation_error_series(rec), 0.0))
    out = {
        "pos_err_max_m": pos_err,
        "int_force_max_N": int_force,
        "int_moment_max_Nm": int_moment,
        "int_force_y_max_N": int_force[1],
        "rot_err_max_rad": rot_err,
    }
    out["pass_pos_err"] = jnp.all(pos_err < POS_ERR_BOUND)
    out["pass_int_force"] = jnp.all(int_force < INT_FORCE_BOUND)
    out["pass_int_moment"] = jnp.all(int_moment < INT_MOMENT_BOUND)
    return out


def contact_metrics(rec: Record) -> dict[str, Array]:
    """Figure 5 bounds: from 1 s after first contact, |contact force| within 10 ± 0.5 N and
    internal force below 1 N, and the run goes on at least 2 s after contact."""
    touching = rec.scale > CONTACT_THRESHOLD
    t_first = jnp.min(jnp.where(touching, rec.t, jnp.inf))
    window = rec.t >= t_first + SETTLE_AFTER_CONTACT
    force = jnp.abs(rec.env_wrench_w[:, 2])
    f_err = jnp.max(jnp.where(window, jnp.abs(force - FORCE_CMD), 0.0))
    f_int = jnp.abs(_internal_series(rec))
    int_force = jnp.max(jnp.where(window[:, None, None], f_int[..., :3], 0.0), axis=(0, 1))
    force_mean = jnp.sum(jnp.where(window, force, 0.0)) / jnp.maximum(jnp.sum(window), 1)
    held = rec.t[-1] - t_first
    return {
        "t_first_contact_s": t_first,
        "contact_force_err_max_N": f_err,
        "contact_force_mean_N": force_mean,
        "int_force_max_N": int_force,
        "held_after_contact_s": held,
        "pass_contact_force": jnp.isfinite(t_first) & (f_err < FORCE_TOL),
        "pass_int_force": jnp.isfinite(t_first) & jnp.all(int_force < INT_FORCE_BOUND),
        "pass_hold": held >= HOLD_AFTER_CONTACT,
    }


def overall_pass(metrics: dict[str, Array], diverged: Array) -> Array:
    """All ``pass_*`` flags, and not diverged."""
    flags = [v for k, v in metrics.items() if k.startswith("pass_")]
    return jnp.all(jnp.stack(flags)) & ~diverged
