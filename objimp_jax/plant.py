"""The simulated plant: a MuJoCo scene turned into static ids, the controller's nominal
models, and sensing that works on MJX and C-engine data alike.

Scene conventions (see ``scenes/README.md``): each arm ``<prefix>`` has joints
``<prefix>j1..j6`` (the chain from its base to its sensor, in order), motors
``<prefix>m1..m6``, bodies ``<prefix>base`` and ``<prefix>link1..link6``, a wrist
force/torque site ``<prefix>ft`` with sensors ``<prefix>ft_force`` and ``<prefix>ft_torque``;
the object is the one body on a free joint (any name; the shipped scenes call it ``bar``,
the plate too), with a site ``grasp_<name>`` per arm; a weld equality between the object and the arm makes a rigid
grasp, a connect equality a point contact with friction, and a connect equality between
the arm and a slider (a body on the object with two slide joints, free in the contact
plane) a frictionless point contact (equalities by body or by site). An optional scale
carries a force sensor ``scale_force``.

All ids are resolved here, once, as Python ints and numpy arrays.

The controller's nominal arm models (``Scene.nominal.arms``) are either the PUMA 560's DH
model written by hand (:func:`objimp_jax.arm_dh.puma560`) or MJX models of each arm alone
copied from the scene (:mod:`objimp_jax.arm_mjcf`); ``arm_model`` chooses ("auto": the DH
model where it reproduces the scene's arm, the MJCF one elsewhere).
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax import Array

from objimp_jax import arm as arm_model
from objimp_jax import arm_dh, arm_mjcf, grasp, mjcf_model, se3
from objimp_jax._pytree import pytree_dataclass
from objimp_jax.errors import ObjimpError
from objimp_jax.objects import ObjectParams

SCALE_SENSOR = "scale_force"
N_ARM_JOINTS = 6  # the fewest joints an arm may have (more: the arm module's null-space term, law.null_space_torque)
ARM_MODELS = ("auto", "dh", "mjcf")


@dataclasses.dataclass(frozen=True)
class ArmIds:
    """Static addresses of one arm in the MuJoCo model."""

    prefix: str
    qpos_adr: np.ndarray  # (6,)
    dof_adr: np.ndarray  # (6,)
    actuators: np.ndarray  # (6,)
    force_adr: int
    torque_adr: int
    ft_site: int
    grasp_site: int
    grasp_kind: str


@pytree_dataclass
class NominalModels:
    """The controller's nominal models of a scene, built in JAX's default float of the
    moment the scene was loaded; :func:`objimp_jax.controller.nominal_controller` casts them.

    Attributes:
      grasps: the nominal grasp set (grasp frames from the ``grasp_*`` sites).
      obj: nominal object mass and inertia (from the model).
      arms: nominal arm models, stacked over arms (leading axis k): ``arm_dh.ArmParams``
        (the PUMA 560's DH model) or ``arm_mjcf.MjcfArm``.
      g_world: (3,) gravity.
    """

    grasps: grasp.GraspSet
    obj: ObjectParams
    arms: arm_model.ArmModel
    g_world: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """A scene resolved once: its static layout (ids, addresses, the home state) and the
    controller's nominal models.

    A scene is hashed and compared by its content, the name, the arm-model kind and the
    MjModel's bytes, from which every other field is resolved, so it can be a static
    argument of ``jax.jit``; a function that takes it so reads its layout and the static
    fields of ``nominal.grasps`` only, and takes ``nominal``'s arrays as traced arguments.

    Attributes:
      name: scene name.
      model: the MuJoCo model (C engine).
      arms: per-arm addresses, in order.
      obj_qpos_adr, obj_dof_adr: addresses of the object's free joint.
      obj_body: body id of the object.
      home_qpos, home_qvel: the home keyframe.
      scale_adr: sensordata address of the scale's force sensor, or -1.
      dt: physics time step, s.
      nominal: the controller's nominal models (a pytree).
      arm_model: which controller arm model ``nominal.arms`` holds, "dh" or "mjcf".
    """

    name: str
    model: mujoco.MjModel
    arms: tuple[ArmIds, ...]
    obj_qpos_adr: int
    obj_dof_adr: int
    obj_body: int
    home_qpos: np.ndarray
    home_qvel: np.ndarray
    scale_adr: int
    dt: float
    nominal: NominalModels
    arm_model: str = "dh"
    key: tuple = dataclasses.field(init=False, repr=False)

    def __post_init__(self) -> None:
        buf = np.zeros(mujoco.mj_sizeModel(self.model), np.uint8)
        mujoco.mj_saveModel(self.model, None, buf)
        object.__setattr__(self, "key", (self.name, self.arm_model, hashlib.sha256(buf).hexdigest()))

    def __hash__(self) -> int:
        return hash(self.key)

    def __eq__(self, other: object) -> bool:
        return self is other or (isinstance(other, Scene) and self.key == other.key)

    @property
    def k(self) -> int:
        return len(self.arms)

    @property
    def n_joints(self) -> int:
        """Joints per arm (the same on every arm: :func:`scene_from_model` checks)."""
        return len(self.arms[0].qpos_adr)


def _id(m: mujoco.MjModel, kind: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(m, kind, name)
    if i < 0:
        raise ObjimpError(f"scene lacks {kind.name.lower().removeprefix('mjobj_')} {name!r}")
    return i


def _pose(xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = xmat.reshape(3, 3), xpos
    return T


def _arm_prefixes(m: mujoco.MjModel) -> list[str]:
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) or "" for i in range(m.nsite)]
    return [n[:-2] for n in names if n == "ft" or n.endswith("_ft")]


def _eq_bodies(m: mujoco.MjModel, e: int) -> tuple[int, int]:
    """The two bodies an equality joins (site semantics: the sites' bodies)."""
    a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
    if m.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
        return int(m.site_bodyid[a]), int(m.site_bodyid[b])
    return a, b


def _joints_to(m: mujoco.MjModel, body: int, ancestor: int) -> list[int] | None:
    """The joints between ``ancestor`` and its descendant ``body``, or None if not one."""
    joints = []
    while body != ancestor:
        if body <= 0:
            return None
        adr, n = int(m.body_jntadr[body]), int(m.body_jntnum[body])
        joints += list(range(adr, adr + n))
        body = int(m.body_parentid[body])
    return joints


# A frictionless contact's connect may be regularised by at most this fraction of its
# mobility along the normal (MuJoCo's R against A = J M⁻¹ Jᵀ there): the normal is then at
# least 1 / (1 + 0.25) = 80 % as stiff as the equality's solref asks. A bare slider of
# 0.01 g gives 460, a spring of a few hertz (see _check_slider_stiffness).
SLIDER_SOFTNESS_MAX = 0.25


def _eq_anchors(m: mujoco.MjModel, d: mujoco.MjData, e: int) -> tuple[tuple[int, np.ndarray], tuple[int, np.ndarray]]:
    """The two points a connect equality holds together: (body id, world position) each."""
    a, b = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
    if m.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
        return (int(m.site_bodyid[a]), d.site_xpos[a].copy()), (int(m.site_bodyid[b]), d.site_xpos[b].copy())
    return tuple(
        (body, d.xpos[body] + d.xmat[body].reshape(3, 3) @ m.eq_data[e][off : off + 3])
        for body, off in ((a, 0), (b, 3))
    )


def _check_slider_stiffness(m: mujoco.MjModel, d: mujoco.MjData, e: int, n_world: np.ndarray, name: str) -> None:
    """Refuse a frictionless contact whose connect MuJoCo makes soft along the normal.

    MuJoCo regularises an equality by ``R = (1 − d)/d · (invweight0(body1) +
    invweight0(body2))``, the bodies' mean inverse inertia at ``qpos0``, not by the
    constraint's own mobility. A nearly massless slider has a huge inverse inertia along its
    slides, so ``R`` dwarfs the mobility along the normal ``A = n̂ᵀ J M⁻¹ Jᵀ n̂`` and the
    connect becomes a soft, barely damped spring along it (``scenes/README.md`` gives the
    shipped slider's numbers). An armature on the slide joints gives the sliding motion an
    inertia (and nothing else), which brings ``R`` down.
    Checked at the home keyframe (``d``, after ``mj_forward``).
    """
    (b1, p1), (b2, p2) = _eq_anchors(m, d, e)
    jac1, jac2 = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jac(m, d, jac1, None, p1, b1)
    mujoco.mj_jac(m, d, jac2, None, p2, b2)
    J_n = n_world @ (jac1 - jac2)
    Minv_J = np.zeros(m.nv)
    mujoco.mj_solveM(m, d, Minv_J.reshape(1, -1), J_n.reshape(1, -1))
    A_n = float(J_n @ Minv_J)
    rows = (d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (d.efc_id == e)
    R_n = float(n_world**2 @ d.efc_R[rows])  # the connect's rows are world x, y, z
    if R_n > SLIDER_SOFTNESS_MAX * A_n:
        raise ObjimpError(
            f"body {name!r}: MuJoCo regularises the connect of this frictionless contact by {R_n:.3g} against a "
            f"mobility of {A_n:.3g} along its normal ({R_n / A_n:.3g} of it, above {SLIDER_SOFTNESS_MAX}): the "
            "slider's own inverse inertia sets it, and the contact is a soft spring along the normal; give the "
            "slide joints an armature (scenes/README.md)"
        )


def _grasp_kind(m: mujoco.MjModel, obj_body: int, arm_root: int, T_w_obj: np.ndarray, d: mujoco.MjData):
    """The grasp type of one arm, from the equality joining it to the object.

    * a weld between the object and the arm: rigid;
    * a connect between the object and the arm: point contact with friction;
    * a connect between the arm and a *slider*, a body on the object that moves relative to
      it by exactly two slide joints: frictionless point contact, transmitting only the
      force along the normal of the plane the two axes span. The normal is oriented from
      the slider towards the object's centre of mass (the direction the hand pushes in).
      A slider whose connect MuJoCo would make soft along the normal is refused
      (:func:`_check_slider_stiffness`).

    Returns:
      ``(kind, normal)``: the normal (3,) in the object frame for a frictionless contact,
      else None.
    """

    def in_arm(b: int) -> bool:
        while b > 0:
            if b == arm_root:
                return True
            b = int(m.body_parentid[b])
        return False

    for e in range(m.neq):
        a, b = _eq_bodies(m, e)
        if in_arm(a) == in_arm(b):
            continue
        other = b if in_arm(a) else a
        joints = _joints_to(m, other, obj_body)
        if joints is None:
            continue
        eq_type = m.eq_type[e]
        if not joints:
            if eq_type == mujoco.mjtEq.mjEQ_WELD:
                return grasp.RIGID, None
            if eq_type == mujoco.mjtEq.mjEQ_CONNECT:
                return grasp.POINT, None
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, other)
        slides = [j for j in joints if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE]
        if eq_type != mujoco.mjtEq.mjEQ_CONNECT or len(joints) != 2 or len(slides) != 2:
            raise ObjimpError(
                f"body {name!r} joins an arm to the object: a frictionless contact needs a connect "
                "equality to a body on the object with exactly two slide joints"
            )
        # Joint axes in the world at home, then in the object frame.
        axes = [T_w_obj[:3, :3].T @ d.xaxis[j] for j in slides]
        n = np.cross(*axes)
        if np.linalg.norm(n) < 1e-6:
            raise ObjimpError(f"body {name!r}: the two slide joints of a frictionless contact are parallel")
        n /= np.linalg.norm(n)
        to_com = -(np.linalg.inv(T_w_obj) @ np.append(d.xpos[other], 1.0))[:3]
        n = n if n @ to_com >= 0 else -n
        _check_slider_stiffness(m, d, e, T_w_obj[:3, :3] @ n, name)
        return grasp.FRICTIONLESS, n
    raise ObjimpError("scene has an arm with no weld or connect equality to the object")


def load_scene(name: str, coulomb_scale: float = 0.0, arm_model: str = "auto") -> Scene:
    """Load a shipped scene by name and resolve everything static about it.

    ``coulomb_scale`` scales the arms' Coulomb friction (MuJoCo ``frictionloss``) of the
    plant, and with it the controller's nominal friction model: 0 (the default, as every
    experiment of ``objimp_jax.experiments.paper`` runs) leaves viscous friction only, 1
    keeps the toolbox's values. ``arm_model`` chooses the controller's arm
    model: "dh" (the PUMA 560's hand-written DH model; refused for other arms), "mjcf"
    (MJX on a copy of each arm from the scene) or "auto" (DH where it reproduces the arm).

    Raises:
      ObjimpError: unknown scene, missing names, or a grasp set that cannot control the
        object (the rank message of :func:`objimp_jax.grasp.make_grasp_set`).
    """
    from objimp_jax.scenes import scene_path

    return load_scene_file(scene_path(name), coulomb_scale=coulomb_scale, arm_model=arm_model, name=name)


def load_scene_file(
    path: str | os.PathLike, coulomb_scale: float = 0.0, arm_model: str = "auto", name: str | None = None
) -> Scene:
    """:func:`load_scene` for an MJCF file of one's own (e.g. one written by
    :func:`objimp_jax.scenes.builder.write_scene`), by path; ``name`` defaults to its stem.

    Raises:
      ObjimpError: a file MuJoCo cannot load, and everything :func:`load_scene` refuses.
    """
    if not (np.isfinite(coulomb_scale) and coulomb_scale >= 0):
        raise ObjimpError(f"coulomb_scale must be a non-negative number, got {coulomb_scale}")
    path = pathlib.Path(path)
    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as e:
        raise ObjimpError(f"cannot load scene {str(path)!r}: {str(e).splitlines()[0]}") from None
    m.dof_frictionloss[:] *= coulomb_scale
    return scene_from_model(path.stem if name is None else name, m, arm_model=arm_model)


def _tau_max(m: mujoco.MjModel, actuators: list[int]) -> np.ndarray:
    """(n,) joint torque limits of the motors: |gear| times the control (and force) range."""
    out = []
    for a in actuators:
        lim = np.inf
        if m.actuator_ctrllimited[a]:
            lim = np.abs(m.actuator_ctrlrange[a]).max()
        if m.actuator_forcelimited[a]:
            lim = min(lim, np.abs(m.actuator_forcerange[a]).max())
        out.append(abs(m.actuator_gear[a, 0]) * lim)
    return np.asarray(out)


def _puma560_model(m: mujoco.MjModel, d_home: mujoco.MjData, prefix: str) -> arm_dh.ArmParams | None:
    """The PUMA 560 DH model of arm ``prefix`` placed as in the scene (base and sensor
    frames from ``d_home``), or None where the arm is not the PUMA 560: its links' masses,
    or its sensor frame at two joint states, differ from the DH model's."""
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{prefix}{b}") for b in ("base", "link6")]
    links = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{prefix}link{j}") for j in range(1, 7)]
    ft = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{prefix}ft")
    if min(*ids, *links, ft) < 0:
        return None
    T_w_base, T_w_l6 = (_pose(d_home.xpos[b], d_home.xmat[b]) for b in ids)
    T_w_ft = _pose(d_home.site_xpos[ft], d_home.site_xmat[ft])
    dh = arm_dh.puma560(T_world_base=T_w_base, T_link6_tool=np.linalg.inv(T_w_l6) @ T_w_ft)
    if not np.allclose(m.body_mass[links[1:]], np.asarray(dh.m[1:]), rtol=1e-6) or m.body_mass[links[0]] > 1e-2:
        return None
    qadr = [m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}j{j}")] for j in range(1, 7)]
    d = mujoco.MjData(m)
    for q in (np.zeros(6), np.array([0.3, -0.4, 0.5, -0.6, 0.7, -0.8])):
        d.qpos[qadr] = q
        mujoco.mj_kinematics(m, d)
        R, p = (np.asarray(x) for x in dh.fk(jnp.asarray(q)))
        # An identity check (float32 where x64 is off), not a precision one.
        if np.abs(R - d.site_xmat[ft].reshape(3, 3)).max() > 1e-5 or np.abs(p - d.site_xpos[ft]).max() > 1e-5:
            return None
    return dh


def _nominal_arms(
    m: mujoco.MjModel, d_home: mujoco.MjData, arms: list[ArmIds], which: str
) -> tuple[arm_model.ArmModel, str]:
    """The controller's nominal arm models, stacked over arms, and their kind ("dh" or
    "mjcf"), for ``which`` in :data:`ARM_MODELS`."""
    if which not in ARM_MODELS:
        raise ObjimpError(f"arm_model must be one of {', '.join(ARM_MODELS)}, got {which!r}")
    dh = [_puma560_model(m, d_home, a.prefix) for a in arms] if which != "mjcf" else []
    use_dh = which == "dh" or (which == "auto" and all(x is not None for x in dh))
    params = []
    for i, a in enumerate(arms):
        if use_dh:
            if dh[i] is None:
                name = a.prefix.rstrip("_") or "arm"
                raise ObjimpError(f"arm {name!r} is not a PUMA 560, which has no DH model here: use arm_model='mjcf'")
            # The controller's friction model is the scene's (MuJoCo's Coulomb friction is
            # symmetric, its viscous damping is the joint damping).
            fl = jnp.asarray(m.dof_frictionloss[a.dof_adr])
            visc = jnp.asarray(m.dof_damping[a.dof_adr])
            params.append(dh[i].replace(viscous=visc, coulomb_pos=fl, coulomb_neg=-fl))
        else:
            base = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{a.prefix}base")
            m_arm = mjcf_model.arm_alone(m, base, a.ft_site)
            rest = d_home.qpos[a.qpos_adr]  # the home posture: where a redundant arm's self-motion rests
            params.append(arm_mjcf.from_model(m_arm, _tau_max(m, list(a.actuators)), q_rest=rest))
    if len({jax.tree_util.tree_structure(p) for p in params}) > 1:
        raise ObjimpError("the scene's arms differ in structure: the controller's arm models must stack over arms")
    return jax.tree_util.tree_map(lambda *x: jnp.stack(x), *params), "dh" if use_dh else "mjcf"


def _object_joint(name: str, m: mujoco.MjModel) -> int:
    """The id of the scene's one free joint: the object's (the arms are fixed to the world)."""
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise ObjimpError(f"scene {name!r} has {len(free)} free joints; it needs exactly one, the object's")
    return free[0]


def scene_from_model(name: str, m: mujoco.MjModel, arm_model: str = "auto") -> Scene:
    """Resolve a scene from a MuJoCo model (see the module docstring for the names;
    ``arm_model`` as in :func:`load_scene`)."""
    prefixes = _arm_prefixes(m)
    if len(prefixes) < 2:
        raise ObjimpError(f"scene {name!r} has {len(prefixes)} arm(s); the coordination law needs at least 2")
    obj_jnt = _object_joint(name, m)
    obj_body = int(m.jnt_bodyid[obj_jnt])
    obj_name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, obj_body)
    if np.abs(m.body_ipos[obj_body]).max() > 1e-9 or np.abs(m.body_iquat[obj_body] - [1, 0, 0, 0]).max() > 1e-9:
        raise ObjimpError("the object's body frame must be at its centre of mass, along its principal axes")
    key = _id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, key)
    mujoco.mj_forward(m, d)
    T_w_obj = _pose(d.xpos[obj_body], d.xmat[obj_body])

    arms, kinds, normals, R_og, p_og = [], [], [], [], []
    for prefix in prefixes:
        ft = _id(m, mujoco.mjtObj.mjOBJ_SITE, f"{prefix}ft")
        base = _id(m, mujoco.mjtObj.mjOBJ_BODY, f"{prefix}base")
        chain = mjcf_model.chain_joints(m, base, ft)
        n = len(chain)
        if n < N_ARM_JOINTS or (arms and n != len(arms[0].qpos_adr)):
            raise ObjimpError(
                f"arm {prefix.rstrip('_') or 'arm'!r} has {n} joints; the arm module drives {N_ARM_JOINTS} or more, "
                "the same number on every arm"
            )
        jids = [_id(m, mujoco.mjtObj.mjOBJ_JOINT, f"{prefix}j{j}") for j in range(1, n + 1)]
        if chain != jids:
            raise ObjimpError(f"joints {prefix}j1..j{n} must be the chain from {prefix}base to {prefix}ft, in order")
        acts = [_id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{prefix}m{j}") for j in range(1, n + 1)]
        gname = f"grasp_{prefix.rstrip('_')}" if prefix else "grasp"
        gsite = _id(m, mujoco.mjtObj.mjOBJ_SITE, gname)
        if int(m.site_bodyid[gsite]) != obj_body:
            raise ObjimpError(f"site {gname!r} must be on the object body {obj_name!r}")
        fs = _id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{prefix}ft_force")
        ts = _id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{prefix}ft_torque")
        kind, normal_obj = _grasp_kind(m, obj_body, base, T_w_obj, d)
        arms.append(
            ArmIds(
                prefix=prefix,
                qpos_adr=np.array([m.jnt_qposadr[j] for j in jids]),
                dof_adr=np.array([m.jnt_dofadr[j] for j in jids]),
                actuators=np.array(acts),
                force_adr=int(m.sensor_adr[fs]),
                torque_adr=int(m.sensor_adr[ts]),
                ft_site=ft,
                grasp_site=gsite,
                grasp_kind=kind,
            )
        )
        T_o_g = np.linalg.inv(T_w_obj) @ _pose(d.site_xpos[gsite], d.site_xmat[gsite])
        kinds.append(kind)
        # grasp.selection_matrix wants the normal in the grasp frame.
        normals.append(None if normal_obj is None else tuple(T_o_g[:3, :3].T @ normal_obj))
        R_og.append(T_o_g[:3, :3])
        p_og.append(T_o_g[:3, 3])
    grasps = grasp.make_grasp_set(kinds, np.stack(R_og), np.stack(p_og), normals)
    arm_params, arm_kind = _nominal_arms(m, d, arms, arm_model)
    obj = ObjectParams(
        mass=jnp.asarray(float(m.body_mass[obj_body])), inertia=jnp.asarray(np.diag(m.body_inertia[obj_body]))
    )
    scale_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, SCALE_SENSOR)
    return Scene(
        name=name,
        model=m,
        arms=tuple(arms),
        obj_qpos_adr=int(m.jnt_qposadr[obj_jnt]),
        obj_dof_adr=int(m.jnt_dofadr[obj_jnt]),
        obj_body=obj_body,
        home_qpos=d.qpos.copy(),
        home_qvel=d.qvel.copy(),
        scale_adr=int(m.sensor_adr[scale_id]) if scale_id >= 0 else -1,
        dt=float(m.opt.timestep),
        nominal=NominalModels(
            grasps=grasps, obj=obj, arms=arm_params, g_world=np.asarray(m.opt.gravity, dtype=float).copy()
        ),
        arm_model=arm_kind,
    )


@pytree_dataclass
class Sensed:
    """What the sensors give at one instant (one world).

    Attributes:
      R_world_obj: (3, 3); p_world_obj: (3,); V_obj: (6,) body twist at the centre of mass.
      q, qd: (k, 6) joint positions and velocities.
      F_wrist: (k, 6) wrist force/torque readings: wrench of each hand on the object, in
        the sensor frame, about its origin.
      scale: () the scale's reading (force on the scale along its axis), N; 0 if none.
    """

    R_world_obj: Array
    p_world_obj: Array
    V_obj: Array
    q: Array
    qd: Array
    F_wrist: Array
    scale: Array


# The sensor body is a (nearly massless) child of the flange, welded to the object: its
# force/torque sensors read the wrench the arm passes through it to the object, in the
# sensor frame (checked in tests/test_scene_dual.py: each reads half the bar's weight).
SENSOR_SIGN = 1.0


def sense(scene: Scene, qpos: Array, qvel: Array, sensordata: Array) -> Sensed:
    """Read the plant's state and sensors from raw MuJoCo arrays (MJX or C engine)."""
    a, v = scene.obj_qpos_adr, scene.obj_dof_adr
    R = se3.quat_to_rot(qpos[a + 3 : a + 7])
    # Free joint: linear velocity in world axes, angular velocity in body axes.
    V_obj = jnp.concatenate([R.T @ qvel[v : v + 3], qvel[v + 3 : v + 6]])
    q = jnp.stack([qpos[arm.qpos_adr] for arm in scene.arms])
    qd = jnp.stack([qvel[arm.dof_adr] for arm in scene.arms])
    F = jnp.stack(
        [
            SENSOR_SIGN
            * jnp.concatenate(
                [sensordata[arm.force_adr : arm.force_adr + 3], sensordata[arm.torque_adr : arm.torque_adr + 3]]
            )
            for arm in scene.arms
        ]
    )
    scale = sensordata[scene.scale_adr + 2] if scene.scale_adr >= 0 else jnp.zeros((), qpos.dtype)
    return Sensed(R_world_obj=R, p_world_obj=qpos[a : a + 3], V_obj=V_obj, q=q, qd=qd, F_wrist=F, scale=scale)


@pytree_dataclass
class SensorNoise:
    """What the controller's sensors add to the truth (the records keep the truth).

    Attributes:
      wrench_std: (6,) standard deviation of white noise on each wrist reading, N and N·m.
      wrench_bias: (k, 6) constant bias of each wrist sensor, N and N·m.
      q_std: () standard deviation of white noise on the joint encoders, rad.
    """

    wrench_std: Array
    wrench_bias: Array
    q_std: Array

    @staticmethod
    def none(k: int, dtype: Any) -> SensorNoise:
        """No noise and no bias on ``k`` wrists: :func:`add_noise` returns the reading exactly (x + 0)."""
        return SensorNoise(wrench_std=jnp.zeros(6, dtype), wrench_bias=jnp.zeros((k, 6), dtype),
                           q_std=jnp.zeros((), dtype))  # fmt: skip


def add_noise(s: Sensed, noise: SensorNoise, key: Array) -> Sensed:
    """A noisy copy of a reading: bias and Gaussian noise on the wrist wrenches, noise on q.

    The unit normals are drawn in float32 whatever the reading's precision, so that a world
    (its key) hears the same noise in a float32 and a float64 run."""
    k_f, k_q = jax.random.split(key)
    unit = lambda k, x: jax.random.normal(k, x.shape, jnp.float32).astype(x.dtype)  # noqa: E731
    F = s.F_wrist + noise.wrench_bias + noise.wrench_std * unit(k_f, s.F_wrist)
    q = s.q + noise.q_std * unit(k_q, s.q)
    return s.replace(F_wrist=F, q=q)


def scale_object(mx: Any, scene: Scene, factor: Array) -> Any:
    """An MJX model whose object mass and inertia are ``factor`` times the scene's: a plant
    that differs from the controller's nominal model (traced, so it vmaps over worlds)."""
    b = scene.obj_body
    return mx.replace(
        body_mass=mx.body_mass.at[b].multiply(factor), body_inertia=mx.body_inertia.at[b].multiply(factor)
    )


def home_data(scene: Scene) -> mujoco.MjData:
    """C-engine data at the home keyframe with derived quantities (sensors) computed."""
    d = mujoco.MjData(scene.model)
    d.qpos[:], d.qvel[:] = scene.home_qpos, scene.home_qvel
    mujoco.mj_forward(scene.model, d)
    return d


def actuator_order(scene: Scene) -> np.ndarray:
    """(k*6,) actuator ids in arm-major order, to scatter torques into ``ctrl``."""
    return np.concatenate([arm.actuators for arm in scene.arms])
