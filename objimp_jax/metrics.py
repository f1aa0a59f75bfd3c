"""The paper's bounds, measured from the simulator's true wrenches along a whole run.

All functions take the records of one world (leading axis T) and are pure JAX, so they
vmap over a batch of worlds.

Internal wrench. The hands' true wrenches ``F_i`` (world axes, about grasp point ``p_i``)
are moved to the centre of mass, ``F = W f`` with ``W = [[I, 0], [(p_i − p_o)^, I]]``
blocks; the internal part is the part of ``f`` that does not reach ``F``,
``f_int = (I − W⁺ W) f`` (Moore–Penrose, the same for every arm): for two arms squeezing
a bar it is ``±`` half the difference of their pulls.

Non-rigid grasps. Where a grasp transmits less than a full wrench (a point contact: no
moment; a frictionless contact: the normal force only), the six-axis split above would
count as internal the load a hand cannot carry (e.g. the weight the frictionless hand
cannot hold). Given the grasp set, the split is made over the transmitted components
instead: each hand's wrench is taken to its grasp frame, ``Sᵀ`` keeps what the grasp
transmits, the internal part is ``(I − W_S⁺ W_S) f_S`` with ``W_S`` at the actual pose, and
it is reported back in world axes. For rigid grasps both splits are the same.

Commanded internal force. The bound is on the error from the command: the split is
applied to the true wrenches minus the commanded ones (``Record.grasp_wrench_cmd_w``,
the task's ``f_int_d`` as hand wrenches), so only the commanded wrenches' internal part
counts, the part the law acts on (its null-space projection). The split is linear, so this
is the true internal part minus the commanded internal part, for every grasp type. Where
nothing is commanded (``f_int_d = 0``, every experiment but ``tri-frictionless-push``) the
commanded wrenches are zero and the metrics are those of the true wrenches, bit for bit.

Self-motion. Arms of more than 6 joints can move without moving their wrists; the arm
module records that motion at every tick (``Record.self_motion``:
:func:`objimp_jax.law.self_motion`), and the metrics report its peak speed and posture
error, judged where the bounds set them (``Bounds.self_motion_speed``, ``posture_err``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import Array

from objimp_jax import se3
from objimp_jax.grasp import GraspSet
from objimp_jax.records import Record, Rollout


@dataclasses.dataclass(frozen=True)
class Bounds:
    """The bounds an experiment is held to, SI units (static: hashable, part of a program).

    Attributes:
      pos_err: m, peak position error of the centre of mass, every axis (free motion).
      int_force: N, peak internal force, every axis (error from the commanded one).
      int_moment: N·m, peak internal moment, every axis (free motion).
      force_cmd: N, the commanded contact force the scale must read (contact).
      force_tol: N, the allowed |scale − force_cmd| from ``settle_after_contact`` on.
      settle_after_contact: s after the first contact before the force is judged.
      hold_after_contact: s the run must go on after the first contact.
      contact_threshold: N on the scale that counts as the first physical contact.
      self_motion_speed: rad/s, peak self-motion speed of every redundant arm (n > 6 joints),
        or ``None``: not judged (the paper's arms have no self-motion).
      posture_err: rad, peak posture error of that self-motion, or ``None`` (the same).
    """

    pos_err: float = 1.0e-3
    int_force: float = 1.0
    int_moment: float = 1.0
    force_cmd: float = 10.0
    force_tol: float = 0.5
    settle_after_contact: float = 1.0
    hold_after_contact: float = 2.0
    contact_threshold: float = 0.2
    self_motion_speed: float | None = None
    posture_err: float | None = None

    @property
    def self_motion_limits(self) -> tuple[float | None, float | None]:
        """The bounds of ``Record.self_motion``'s two columns (:data:`SELF_MOTION_METRICS`),
        in order; ``None``: not judged."""
        return (self.self_motion_speed, self.posture_err)

    @property
    def judges_self_motion(self) -> bool:
        """Whether these bounds hold a redundant arm's self-motion to a bound."""
        return any(b is not None for b in self.self_motion_limits)


# The peaks of Record.self_motion's columns (speed, posture error), as the metrics name them.
SELF_MOTION_METRICS = ("self_motion_speed_max_rad_s", "posture_err_max_rad")


# Bounds of the paper (experiment 1, figure 4; experiment 2, figure 5).
PAPER_BOUNDS = Bounds()
POS_ERR_BOUND = PAPER_BOUNDS.pos_err  # m, every axis
INT_FORCE_BOUND = PAPER_BOUNDS.int_force  # N, every axis
INT_MOMENT_BOUND = PAPER_BOUNDS.int_moment  # N·m, every axis
FORCE_CMD = PAPER_BOUNDS.force_cmd  # N
FORCE_TOL = PAPER_BOUNDS.force_tol  # N
SETTLE_AFTER_CONTACT = PAPER_BOUNDS.settle_after_contact  # s
HOLD_AFTER_CONTACT = PAPER_BOUNDS.hold_after_contact  # s
CONTACT_THRESHOLD = PAPER_BOUNDS.contact_threshold  # N on the scale: first physical contact


def _to_com(grasp_pos_w: Array, obj_pos: Array) -> list[Array]:
    """Per grasp the (6, 6) map of a wrench about its grasp point to the centre of mass,
    world axes: ``[[I, 0], [(p_i − p_o)^, I]]``."""
    eye, z = jnp.eye(3, dtype=obj_pos.dtype), jnp.zeros((3, 3), obj_pos.dtype)
    return [jnp.block([[eye, z], [se3.hat(p - obj_pos), eye]]) for p in grasp_pos_w]


def internal_wrenches(grasp_pos_w: Array, grasp_wrench_w: Array, obj_pos: Array) -> Array:
    """(k, 6) internal part of the hands' wrenches at one instant, world axes, about each
    grasp point."""
    k = grasp_pos_w.shape[0]
    W = jnp.concatenate(_to_com(grasp_pos_w, obj_pos), axis=1)
    f = grasp_wrench_w.reshape(-1)
    f_int = f - jnp.linalg.pinv(W) @ (W @ f)
    return f_int.reshape(k, 6)


def internal_wrenches_transmitted(
    grasp_pos_w: Array, grasp_wrench_w: Array, obj_pos: Array, R_world_grasp: Array, S: Array
) -> Array:
    """(k, 6) internal part of the hands' *transmitted* wrench components at one instant,
    world axes, about each grasp point (see the module docstring).

    Args:
      grasp_pos_w, grasp_wrench_w, obj_pos: as :func:`internal_wrenches`.
      R_world_grasp: (k, 3, 3) orientation of each grasp frame in the world.
      S: (6k, d) the grasp set's selection matrix (eq. 1).
    """
    k, dtype = grasp_pos_w.shape[0], obj_pos.dtype
    z = jnp.zeros((3, 3), dtype)
    T = [jnp.block([[R, z], [z, R]]) for R in R_world_grasp]  # grasp axes -> world axes
    W = jnp.concatenate([A @ Ti for A, Ti in zip(_to_com(grasp_pos_w, obj_pos), T, strict=True)], axis=1)
    S = jnp.asarray(S, dtype)
    W_S = W @ S  # (6, d)
    f = S.T @ jnp.concatenate([T[i].T @ grasp_wrench_w[i] for i in range(k)])  # transmitted components
    f_int = S @ (f - jnp.linalg.pinv(W_S) @ (W_S @ f))  # (6k,), grasp axes
    return jnp.stack([T[i] @ f_int[6 * i : 6 * i + 6] for i in range(k)])


def _split_series(rec: Record, F: Array, grasps: GraspSet | None) -> Array:
    """(T, k, 6) internal part of hand wrenches ``F`` (T, k, 6) recorded along ``rec``."""
    if grasps is None or all(kd == "rigid" for kd in grasps.kinds):
        return jax.vmap(internal_wrenches)(rec.grasp_pos_w, F, rec.obj_pos)

    def one(p, F, p_o, q_o):
        R_wg = jnp.einsum("ij,kjl->kil", se3.quat_to_rot(q_o), jnp.asarray(grasps.R_obj_grasp, p_o.dtype))
        return internal_wrenches_transmitted(p, F, p_o, R_wg, grasps.S)

    return jax.vmap(one)(rec.grasp_pos_w, F, rec.obj_pos, rec.obj_quat)


def internal_series(rec: Record, grasps: GraspSet | None = None, error: bool = True) -> Array:
    """(T, k, 6), world axes: the internal wrench's error from the commanded one (or with
    ``error=False`` the true internal wrench itself). The six-axis split, or for a grasp
    set with non-rigid grasps the split of the transmitted components."""
    F = rec.grasp_wrench_w - rec.grasp_wrench_cmd_w if error else rec.grasp_wrench_w
    return _split_series(rec, F, grasps)


def commanded_internal_series(rec: Record, grasps: GraspSet | None = None) -> Array:
    """(T, k, 6), world axes: the commanded internal wrench, the internal part of
    ``rec.grasp_wrench_cmd_w`` (split as :func:`internal_series`)."""
    return _split_series(rec, rec.grasp_wrench_cmd_w, grasps)


def grasp_line_axes(grasp_pos_w: Array, obj_pos: Array) -> Array:
    """(k, 3) per grasp, world axes, the unit vector of the line the hands squeeze along at
    one instant: for two grasps the line joining them (the same for both), for more the
    line from the object's centre to each grasp. Grasps are apart and off the centre, so
    no length is zero."""
    d = grasp_pos_w - obj_pos if grasp_pos_w.shape[0] != 2 else jnp.stack([grasp_pos_w[1] - grasp_pos_w[0]] * 2)
    return d / jnp.linalg.norm(d, axis=-1, keepdims=True)


def grasp_line_series(rec: Record, f_int: Array) -> Array:
    """(T, k) the internal forces ``f_int`` (T, k, ≥3) along :func:`grasp_line_axes`."""
    u = jax.vmap(grasp_line_axes)(rec.grasp_pos_w, rec.obj_pos)
    return jnp.einsum("tki,tki->tk", f_int[..., :3], u)


def orientation_error_series(rec: Record) -> Array:
    """(T,) angle between the measured and commanded orientation, rad."""

    def one(q, q_cmd):
        return jnp.linalg.norm(se3.so3_log(se3.quat_to_rot(q).T @ se3.quat_to_rot(q_cmd)))

    return jax.vmap(one)(rec.obj_quat, rec.obj_quat_cmd)


def free_motion_metrics(
    rec: Record, start: float = 0.0, grasps: GraspSet | None = None, bounds: Bounds = PAPER_BOUNDS
) -> dict[str, Array]:
    """Figure 4 bounds (``bounds``: the paper's by default) over the run from ``start`` on
    (the whole run by default); with ``grasps`` of non-rigid types the internal wrench
    counts only transmitted components.

    Returns peak position error per axis (m), peak internal force and moment per axis
    (over arms; their error from the commanded internal wrench, :func:`internal_series`),
    the peak internal force along world Y and along the line joining the grasps
    (:func:`grasp_line_axes`), the peak orientation error, and the pass flags.
    """
    mask = (rec.t >= start)[:, None]
    pos_err = jnp.max(jnp.where(mask, jnp.abs(rec.obj_pos - rec.obj_pos_cmd), 0.0), axis=0)
    f_signed = internal_series(rec, grasps)  # (T, k, 6)
    line = jnp.max(jnp.where(mask, jnp.abs(grasp_line_series(rec, f_signed)), 0.0))
    f_int = jnp.where(mask[:, :, None], jnp.abs(f_signed), 0.0)
    int_force = jnp.max(f_int[..., :3], axis=(0, 1))
    int_moment = jnp.max(f_int[..., 3:], axis=(0, 1))
    rot_err = jnp.max(jnp.where(mask[:, 0], orientation_error_series(rec), 0.0))
    out = {
        "pos_err_max_m": pos_err,
        "int_force_max_N": int_force,
        "int_moment_max_Nm": int_moment,
        "int_force_y_max_N": int_force[1],
        "int_force_grasp_line_max_N": line,
        "rot_err_max_rad": rot_err,
    }
    out["pass_pos_err"] = jnp.all(pos_err < bounds.pos_err)
    out["pass_int_force"] = jnp.all(int_force < bounds.int_force)
    out["pass_int_moment"] = jnp.all(int_moment < bounds.int_moment)
    return out


def contact_metrics(rec: Record, grasps: GraspSet | None = None, bounds: Bounds = PAPER_BOUNDS) -> dict[str, Array]:
    """Figure 5 bounds (``bounds``: the paper's by default): from ``settle_after_contact``
    (1 s) after first contact, |contact force| within ``force_cmd ± force_tol`` (10 ± 0.5 N);
    over the whole run, the impact on the scale included, the internal force (its error from
    the command) below ``int_force`` (1 N; the paper: it "behaves as in experiment 1"); and
    the run goes on at least ``hold_after_contact`` (2 s) after contact (``grasps``: as
    :func:`free_motion_metrics`).

    ``int_force_max_N`` is the whole run's peak per axis, the one the pass flag reads;
    ``int_force_settled_max_N`` is the peak in the contact-force window only, a second
    figure that leaves the impact out.
    """
    touching = rec.scale > bounds.contact_threshold
    t_first = jnp.min(jnp.where(touching, rec.t, jnp.inf))
    window = rec.t >= t_first + bounds.settle_after_contact
    force = jnp.abs(rec.env_wrench_w[:, 2])
    f_err = jnp.max(jnp.where(window, jnp.abs(force - bounds.force_cmd), 0.0))
    f_int = jnp.abs(internal_series(rec, grasps))[..., :3]
    int_force = jnp.max(f_int, axis=(0, 1))
    int_settled = jnp.max(jnp.where(window[:, None, None], f_int, 0.0), axis=(0, 1))
    force_mean = jnp.sum(jnp.where(window, force, 0.0)) / jnp.maximum(jnp.sum(window), 1)
    held = rec.t[-1] - t_first
    return {
        "t_first_contact_s": t_first,
        "contact_force_err_max_N": f_err,
        "contact_force_mean_N": force_mean,
        "int_force_max_N": int_force,
        "int_force_settled_max_N": int_settled,
        "held_after_contact_s": held,
        "pass_contact_force": jnp.isfinite(t_first) & (f_err < bounds.force_tol),
        "pass_int_force": jnp.isfinite(t_first) & jnp.all(int_force < bounds.int_force),
        "pass_hold": held >= bounds.hold_after_contact,
    }


def redundant(rec: Record) -> bool:
    """(static) whether the recorded arms have more than 6 joints, hence a self-motion."""
    return rec.q.shape[-1] > 6


def self_motion_metrics(rec: Record, bounds: Bounds = PAPER_BOUNDS) -> dict[str, Array]:
    """A redundant arm's self-motion over the whole run (:func:`objimp_jax.law.self_motion`,
    recorded at every arm tick): the peak speed ``‖(I − J̄ J) q̇‖`` and the peak posture error
    ``‖(I − J̄ J)(q − q_rest)‖`` over arms, and ``pass_self_motion`` where ``bounds`` judges
    them (both below their bounds)."""
    peaks = [jnp.max(rec.self_motion[..., i]) for i in range(len(SELF_MOTION_METRICS))]
    out = dict(zip(SELF_MOTION_METRICS, peaks, strict=True))
    if bounds.judges_self_motion:
        ok = jnp.ones((), bool)
        for peak, bound in zip(peaks, bounds.self_motion_limits, strict=True):
            if bound is not None:
                ok &= peak < bound
        out["pass_self_motion"] = ok
    return out


def rollout_metrics(
    kind: str, out: Rollout, grasps: GraspSet | None = None, bounds: Bounds = PAPER_BOUNDS
) -> dict[str, Array]:
    """The metrics of one run (traced) of an experiment of ``kind`` (``"free"``: figure 4,
    else figure 5) against ``bounds`` (the paper's by default), with ``pass`` and the run's
    flags; ``grasps``: the scene's grasp set, read where it has non-rigid grasps (the
    internal wrench of transmitted components). Arms of more than 6 joints add
    :func:`self_motion_metrics`."""
    if kind == "free":
        m = free_motion_metrics(out.records, grasps=grasps, bounds=bounds)
    else:
        m = contact_metrics(out.records, grasps, bounds)
    if redundant(out.records):
        m.update(self_motion_metrics(out.records, bounds))
    m["pass"] = overall_pass(m, out.diverged)
    m["diverged"] = out.diverged
    m["near_singular"] = out.near_singular
    m["torque_saturated"] = out.saturated
    return m


def overall_pass(metrics: dict[str, Array], diverged: Array) -> Array:
    """All ``pass_*`` flags, and not diverged."""
    flags = [v for k, v in metrics.items() if k.startswith("pass_")]
    return jnp.all(jnp.stack(flags)) & ~diverged
