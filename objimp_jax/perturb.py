"""Plants that differ from the controller's nominal models: pure functions on the MJX model.

The controller (:class:`objimp_jax.controller.Controller`) keeps the scene's nominal object,
grasp and arm models; these functions return an MJX model whose *plant* differs: the
object's mass, inertia and centre of mass, where and how each hand holds the object, the
arm links' masses and inertias, the joints' viscous damping and Coulomb friction. Every
function is traced (no Python branching on values), so :func:`apply` vmaps over a batch of
:class:`PlantPerturbation` s, one plant per world. :func:`nominal` is the identity: the
model it gives is the scene's, bit for bit.

Moved grasps also move the plant's start: :func:`held_home` turns each arm's joints so
that the hands hold the object at its home pose *with the moved grasps* (the welds hold
at t = 0), as a real plant whose grasps differ from the model starts; the controller then
only misjudges where it holds the object. (Starting from the nominal home instead, the
violated welds would snap shut in the first milliseconds: a transient of the simulation
setup, not of the law.)

What stays nominal: MuJoCo's constant quantities derived from masses at compile time
(``body_invweight0``, ``dof_invweight0``, ``body_subtreemass``) set only the constraint
solver's regularisation (how soft each equality is, so a mass change of some per cent
changes it by as much; a nearly massless body makes it a soft spring, which is why the
frictionless contact's slider carries an armature, ``scenes/README.md``) and subtree
sensors, and are left as compiled.
A zero ``frictionloss`` (the reproductions run with ``coulomb_scale = 0``) stays zero
whatever its factor: MJX allocates friction constraint rows once, for the non-zero ones.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import Array

from objimp_jax import se3
from objimp_jax._pytree import pytree_dataclass
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import Scene, scale_object


@pytree_dataclass
class PlantPerturbation:
    """How one world's plant differs from the scene (k arms).

    Attributes:
      object_mass_scale: () factor on the object's mass and inertia.
      object_com: (3,) m, the object's centre of mass moved, in the object's body frame.
      grasp_pos: (k, 3) m, each grasp point moved on the object, object frame.
      grasp_rot: (k, 3) rad, each rigid grasp's orientation turned by this rotation vector,
        object frame (ignored for point-contact grasps, which carry no orientation).
      link_mass_scale: (k, n) factor on the mass and inertia of each arm's links 1–n
        (n joints per arm, ``Scene.n_joints``).
      damping_scale: (k, n) factor on each arm joint's viscous damping.
      frictionloss_scale: (k, n) factor on each arm joint's Coulomb friction.
    """

    object_mass_scale: Array
    object_com: Array
    grasp_pos: Array
    grasp_rot: Array
    link_mass_scale: Array
    damping_scale: Array
    frictionloss_scale: Array


def nominal(scene: Scene, dtype: Any = jnp.float32) -> PlantPerturbation:
    """The identity perturbation: the plant is the scene."""
    k, n = scene.k, scene.n_joints
    z, one = lambda *s: jnp.zeros(s, dtype), lambda *s: jnp.ones(s, dtype)
    return PlantPerturbation(
        object_mass_scale=one(), object_com=z(3), grasp_pos=z(k, 3), grasp_rot=z(k, 3),
        link_mass_scale=one(k, n), damping_scale=one(k, n), frictionloss_scale=one(k, n),
    )  # fmt: skip


@dataclasses.dataclass(frozen=True)
class _GraspEq:
    """Where one arm's grasp lives in ``eq_data``: the object-side point and, for a weld,
    the relative orientation (both in the object's frame)."""

    eq: int
    pos: slice
    quat: slice | None


def _grasp_eqs(scene: Scene) -> tuple[_GraspEq | None, ...]:
    """The equality of each arm with the object, in arm order (static, from the C model).

    MuJoCo's weld keeps ``relpose`` (data[3:10]: position and orientation of body2 in
    body1's frame) with the object as body1 in the shipped scenes; a connect keeps an
    anchor in each body's frame (data[0:3] in body1's, data[3:6] in body2's). An arm held by
    another kind of equality (site semantics, a weld with the object as body2, a contact
    through a slider body) has no entry (None): its grasp offsets are not applied.
    """
    m = scene.model
    out = []
    for arm in scene.arms:
        root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{arm.prefix}base")
        found = None
        for e in range(m.neq):
            if m.eq_objtype[e] != mujoco.mjtObj.mjOBJ_BODY:
                continue
            a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
            if scene.obj_body not in (a, b):
                continue
            other = b if a == scene.obj_body else a
            while other > 0 and other != root:
                other = int(m.body_parentid[other])
            if other == root:
                found = (e, a == scene.obj_body)
                break
        if found is None:
            out.append(None)
            continue
        e, obj_first = found
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_WELD:
            out.append(_GraspEq(e, slice(3, 6), slice(6, 10)) if obj_first else None)
        elif m.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT:
            out.append(_GraspEq(e, slice(0, 3) if obj_first else slice(3, 6), None))
        else:
            out.append(None)
    return tuple(out)


def _link_bodies(scene: Scene) -> np.ndarray:
    """(k, n) body ids of each arm's links 1–n."""
    m, n = scene.model, scene.n_joints
    ids = [
        [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a.prefix}link{j}") for j in range(1, n + 1)]
        for a in scene.arms
    ]
    ids = np.asarray(ids)
    if np.any(ids < 0):
        raise ObjimpError(f"scene {scene.name!r}: every arm needs bodies <prefix>link1..link{n}")
    return ids


def quat_exp(w: Array) -> Array:
    """(4,) unit quaternion (w, x, y, z) of the rotation vector ``w``; exactly (1, 0, 0, 0)
    at zero (so the identity perturbation leaves a model unchanged)."""
    th2 = jnp.sum(w * w)
    safe = jnp.where(th2 > 0, th2, 1.0)
    th = jnp.sqrt(safe)
    s = jnp.where(th2 > 0, jnp.sin(th / 2) / th, 0.5)
    return jnp.concatenate([jnp.where(th2 > 0, jnp.cos(th / 2), 1.0)[None], s * w])


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product ``a ⊗ b`` of (w, x, y, z) quaternions."""
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return jnp.concatenate([(w1 * w2 - v1 @ v2)[None], w1 * v2 + w2 * v1 + jnp.cross(v1, v2)])


def shift_com(mx: Any, scene: Scene, offset: Array) -> Any:
    """The object's centre of mass moved by ``offset`` (object frame). The controller still
    takes the body frame for the centre of mass, so gravity and inertial forces act about a
    point it does not know."""
    b = scene.obj_body
    return mx.replace(body_ipos=mx.body_ipos.at[b].add(offset.astype(mx.body_ipos.dtype)))


def offset_grasps(mx: Any, scene: Scene, dpos: Array, drot: Array) -> Any:
    """Each hand holds the object ``dpos[i]`` away from, and (rigid grasps) turned by the
    rotation vector ``drot[i]`` from, the nominal grasp (object frame). The plant starts at
    the scene's home pose, so the equality first pulls object and hands to the new pose.
    Arms held by an equality :func:`_grasp_eqs` does not place are left as they are."""
    data = mx.eq_data
    for i, g in enumerate(_grasp_eqs(scene)):
        if g is None:
            continue
        row = data[g.eq]
        row = row.at[g.pos].add(dpos[i].astype(row.dtype))
        if g.quat is not None:
            row = row.at[g.quat].set(quat_mul(quat_exp(drot[i]).astype(row.dtype), row[g.quat]))
        data = data.at[g.eq].set(row)
    return mx.replace(eq_data=data)


def scale_links(mx: Any, scene: Scene, factor: Array) -> Any:
    """The arms' links 1–n with ``factor[i, j]`` times their mass and inertia (the
    controller's arm models keep the nominal ones)."""
    ids = _link_bodies(scene).reshape(-1)
    f = factor.reshape(-1).astype(mx.body_mass.dtype)
    return mx.replace(
        body_mass=mx.body_mass.at[ids].multiply(f), body_inertia=mx.body_inertia.at[ids].multiply(f[:, None])
    )


def scale_friction(mx: Any, scene: Scene, damping: Array, frictionloss: Array) -> Any:
    """The arm joints' viscous damping and Coulomb friction scaled per joint, (k, n) each."""
    dofs = np.concatenate([a.dof_adr for a in scene.arms])
    dtype = mx.dof_damping.dtype
    return mx.replace(
        dof_damping=mx.dof_damping.at[dofs].multiply(damping.reshape(-1).astype(dtype)),
        dof_frictionloss=mx.dof_frictionloss.at[dofs].multiply(frictionloss.reshape(-1).astype(dtype)),
    )


@dataclasses.dataclass(frozen=True)
class _HomeFrames:
    """Static frames of the home pose: the object, and per arm the welded hand body's
    origin and the tool (wrist sensor) frame."""

    R_obj: np.ndarray
    hand_origin: np.ndarray  # (k, 3)
    q0: np.ndarray  # (k, n)
    qpos_adr: np.ndarray  # (k, n)


def _home_frames(scene: Scene) -> _HomeFrames:
    m = scene.model
    d = mujoco.MjData(m)
    d.qpos[:] = scene.home_qpos
    mujoco.mj_kinematics(m, d)
    hands = []
    for g in _grasp_eqs(scene):
        if g is None:
            hands.append(np.zeros(3))
            continue
        a, b = int(m.eq_obj1id[g.eq]), int(m.eq_obj2id[g.eq])
        hands.append(d.xpos[b if a == scene.obj_body else a].copy())
    qadr = np.stack([a.qpos_adr for a in scene.arms])
    return _HomeFrames(d.xmat[scene.obj_body].reshape(3, 3).copy(), np.stack(hands), scene.home_qpos[qadr], qadr)


NEWTON_STEPS = 3


def held_home(scene: Scene, qpos: Array, p: PlantPerturbation) -> Array:
    """The home ``qpos`` with every arm's joints turned so that its hand holds the object
    (at its home pose) through the moved grasp of ``p``: ``NEWTON_STEPS`` Newton steps on
    the tool pose (minimum-norm ones for an arm of more than 6 joints) with the arm's
    kinematics (the plant's, which no perturbation changes). Without grasp offsets it
    returns ``qpos`` itself."""
    h = _home_frames(scene)
    dtype = qpos.dtype
    R_obj = jnp.asarray(h.R_obj, dtype)
    eqs = _grasp_eqs(scene)
    for i in range(scene.k):
        if eqs[i] is None:
            continue
        params = jax.tree_util.tree_map(
            lambda x, i=i: jnp.asarray(x[i], dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x[i],
            scene.nominal.arms,
        )
        q0 = jnp.asarray(h.q0[i], dtype)
        R0, p0 = params.fk(q0)
        c = jnp.asarray(h.hand_origin[i], dtype)
        dR = se3.so3_exp(R_obj @ p.grasp_rot[i].astype(dtype))
        p_d = c + R_obj @ p.grasp_pos[i].astype(dtype) + dR @ (p0 - c)
        R_d = dR @ R0

        def newton(_, q, params=params, p_d=p_d, R_d=R_d):
            R, pos = params.fk(q)
            e = jnp.concatenate([R.T @ (p_d - pos), se3.so3_log(R.T @ R_d)])
            J = params.body_jacobian(q)
            # A redundant arm (n > 6): the minimum-norm step, which keeps it near its home.
            return q + (jnp.linalg.solve(J, e) if J.shape[1] == 6 else J.T @ jnp.linalg.solve(J @ J.T, e))

        # Traced once, unrolled in the program: a while loop costs the MJX scenes more to compile
        # and run than the straight line.
        q = jax.lax.fori_loop(0, NEWTON_STEPS, newton, q0, unroll=True)
        moved = jnp.any(p.grasp_pos[i] != 0) | jnp.any(p.grasp_rot[i] != 0)
        qpos = qpos.at[h.qpos_adr[i]].set(jnp.where(moved, q, qpos[h.qpos_adr[i]]))
    return qpos


def apply(mx: Any, scene: Scene, p: PlantPerturbation) -> Any:
    """The plant of one world: every perturbation of ``p`` applied to the MJX model ``mx``."""
    mx = scale_object(mx, scene, p.object_mass_scale)
    mx = shift_com(mx, scene, p.object_com)
    mx = offset_grasps(mx, scene, p.grasp_pos, p.grasp_rot)
    mx = scale_links(mx, scene, p.link_mass_scale)
    return scale_friction(mx, scene, p.damping_scale, p.frictionloss_scale)


__all__ = [
    "PlantPerturbation",
    "apply",
    "held_home",
    "nominal",
    "offset_grasps",
    "quat_exp",
    "quat_mul",
    "scale_friction",
    "scale_links",
    "shift_com",
]
