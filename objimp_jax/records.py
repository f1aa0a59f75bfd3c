"""What the closed loop records at every arm tick, and when a world counts as diverged."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import Array

from objimp_jax import se3
from objimp_jax._pytree import pytree_dataclass
from objimp_jax.controller import ControllerState, f_ext_world
from objimp_jax.grasp import FRICTIONLESS
from objimp_jax.plant import Scene, Sensed
from objimp_jax.tasks import Task, TaskObservation, com_command


@pytree_dataclass
class Record:
    """What is recorded at every arm tick (one world; a trajectory stacks these over time).

    All wrenches are *true* ones from the simulator, world axes, except
    ``grasp_wrench_cmd_w``, the command the true internal wrench is measured against:
    each hand's part ``S_i f_int_d,i`` of the task's commanded internal grasp components
    (grasp-frame axes, taken to world axes at the grasp frame's actual orientation), about
    its grasp point, (k, 6). Only its internal (null-space) part is a command
    (:func:`objimp_jax.metrics.internal_series`); zero where no internal force is
    commanded. ``weld_gap`` is the largest opening of any grasp, m (a frictionless
    contact's across its contact plane only). ``self_motion`` (k, 2) is each arm's
    self-motion speed (rad/s) and posture error (rad) at its last arm tick
    (:func:`objimp_jax.law.self_motion`; zero for 6-joint arms).
    """

    t: Array
    obj_pos: Array
    obj_quat: Array
    obj_pos_cmd: Array
    obj_quat_cmd: Array
    grasp_pos_w: Array
    grasp_wrench_w: Array
    grasp_wrench_cmd_w: Array
    env_wrench_w: Array
    scale: Array
    q: Array
    tau: Array
    f_ext_hat_w: Array
    weld_gap: Array
    in_contact: Array
    self_motion: Array


def _site_pose(site_xpos: Array, site_xmat: Array, i: int) -> tuple[Array, Array]:
    return site_xmat[i].reshape(3, 3), site_xpos[i]


def _grasp_gap(scene: Scene, i: int, R_world_grasp: Array, d_w: Array) -> Array:
    """How far grasp ``i`` has opened, m: the distance of the hand's ``ft`` point from its
    grasp point (``d_w``, world axes), or for a frictionless contact only its part along
    the normal (the hand may slide along the contact plane)."""
    if scene.nominal.grasps.kinds[i] != FRICTIONLESS:
        return jnp.linalg.norm(d_w)
    n_w = R_world_grasp @ jnp.asarray(scene.nominal.grasps.S_blocks[i][:3, 0], d_w.dtype)
    return jnp.abs(n_w @ d_w)


def commanded_grasp_wrenches(scene: Scene, f_int_d: Array, site_xmat: Array) -> Array:
    """(k, 6) the commanded internal grasp components ``f_int_d`` (d,) as hand wrenches:
    ``S_i f_int_d,i`` in grasp-frame axes, turned to world axes by each grasp site's
    orientation, about its grasp point (see :class:`Record`)."""
    gs = scene.nominal.grasps
    out = []
    for a, S_i, end, d_i in zip(scene.arms, gs.S_blocks, np.cumsum(gs.dims), gs.dims, strict=True):
        R_g = site_xmat[a.grasp_site].reshape(3, 3)
        F_g = jnp.asarray(S_i, R_g.dtype) @ f_int_d[end - d_i : end].astype(R_g.dtype)
        out.append(jnp.concatenate([R_g @ F_g[:3], R_g @ F_g[3:]]))
    return jnp.stack(out)


def record(
    scene: Scene, task: Task, cs: ControllerState, s: Sensed, site_xpos: Array, site_xmat: Array, t: Array
) -> Record:
    """Build one record from the plant's arrays (MJX or C).

    The commanded pose is the task's command at the record's own time ``t`` (not the one
    the object module holds since its last tick), so the recorded position error is the
    error against the commanded trajectory itself.
    """
    g_pos, g_wr, gaps = [], [], []
    for i, a in enumerate(scene.arms):
        R_ft, p_ft = _site_pose(site_xpos, site_xmat, a.ft_site)
        R_g, p_g = _site_pose(site_xpos, site_xmat, a.grasp_site)
        f_w, tau_w = R_ft @ s.F_wrist[i, :3], R_ft @ s.F_wrist[i, 3:]
        g_pos.append(p_g)
        g_wr.append(jnp.concatenate([f_w, tau_w + jnp.cross(p_ft - p_g, f_w)]))  # about the grasp point
        gaps.append(_grasp_gap(scene, i, R_g, p_ft - p_g))
    grasp_wrench = jnp.stack(g_wr)
    # The environment's wrench on the object (about its centre): what the scale's load
    # cell measures, pushing up; zero in scenes without one.
    env = jnp.zeros(6, s.scale.dtype).at[2].set(s.scale)
    obs = TaskObservation(R_world_obj=s.R_world_obj, p_world_obj=s.p_world_obj, F_ext_world=f_ext_world(s, cs.obj_out))
    cmd = task.command(cs.task_state, t, obs)[0]
    R_cmd, p_cmd = com_command(cmd)
    return Record(
        t=t,
        obj_pos=s.p_world_obj,
        obj_quat=se3.rot_to_quat(s.R_world_obj),
        obj_pos_cmd=p_cmd,
        obj_quat_cmd=se3.rot_to_quat(R_cmd),
        grasp_pos_w=jnp.stack(g_pos),
        grasp_wrench_w=grasp_wrench,
        grasp_wrench_cmd_w=commanded_grasp_wrenches(scene, cmd.f_int_d, site_xmat),
        env_wrench_w=env,
        scale=s.scale,
        q=s.q,
        tau=cs.tau,
        f_ext_hat_w=f_ext_world(s, cs.obj_out),
        weld_gap=jnp.max(jnp.stack(gaps)),
        in_contact=jnp.asarray(task.in_contact(cs.task_state)),
        self_motion=cs.self_motion,
    )


@pytree_dataclass
class Rollout:
    """A closed-loop run: records stacked over time (leading axis T, after any batch axes),
    and flags over the whole run."""

    records: Record
    diverged: Array
    near_singular: Array
    saturated: Array


# A NaN or infinity in the state, a grasp that opens by more than DIVERGED_GAP (a
# frictionless contact: off its contact plane; sliding along it is its freedom), or an
# object farther than DIVERGED_ERR from its command marks a world as diverged.
DIVERGED_GAP = 0.01  # m
DIVERGED_ERR = 0.1  # m


def diverged(qpos: Array, qvel: Array, rec: Record) -> Array:
    """() bool: the state is not finite, a grasp has opened or the object has run away."""
    finite = jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel)) & jnp.all(jnp.isfinite(rec.obj_pos))
    far = jnp.linalg.norm(rec.obj_pos - rec.obj_pos_cmd) > DIVERGED_ERR
    return ~finite | (rec.weld_gap > DIVERGED_GAP) | far
