"""Operations on compiled MuJoCo models of arms: the serial chain of an arm in a scene, and
a model of one arm alone copied from it.

The scene builder (:mod:`objimp_jax.scenes.builder`) places arms with them, the plant
(:mod:`objimp_jax.plant`) checks a scene's arms and builds the controller's MJCF arm models
(:func:`objimp_jax.arm_mjcf.from_model`) from the copies. Everything here works on
``mujoco.MjModel`` and numpy only, without JAX.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from objimp_jax.errors import ObjimpError

__all__ = ["TOOL_SITE", "arm_alone", "chain_joints"]

TOOL_SITE = "tool"  # the tool (wrist sensor) site of a model made by arm_alone


def _subtree(m: mujoco.MjModel, root: int) -> list[int]:
    """Bodies of the subtree under ``root`` (itself first), in MuJoCo's order."""
    out = [root]
    for b in range(root + 1, m.nbody):
        if int(m.body_parentid[b]) in out:
            out.append(b)
    return out


def _name(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


def chain_joints(m: mujoco.MjModel, root: int, tool_site: int) -> list[int]:
    """Joint ids of the serial chain from body ``root`` to the body of ``tool_site``.

    Args:
        m: a compiled MuJoCo model.
        root: body id of the arm's base (fixed: no joint on it or above it).
        tool_site: site id of the tool frame, on a body of the subtree under ``root``.

    Returns:
        Joint ids, base outwards.

    Raises:
        ObjimpError: if the site is not under ``root``, the base can move, a joint of the
            chain is not a hinge or a slide, or a joint of the subtree lies off the chain.
    """
    b = int(m.site_bodyid[tool_site])
    path = []
    while b != root:
        if b <= 0:
            raise ObjimpError(
                f"site {_name(m, mujoco.mjtObj.mjOBJ_SITE, tool_site)!r} is not on the arm under body "
                f"{_name(m, mujoco.mjtObj.mjOBJ_BODY, root)!r}"
            )
        path.append(b)
        b = int(m.body_parentid[b])
    b = root
    while b > 0:
        if m.body_jntnum[b]:
            raise ObjimpError(f"the arm's base {_name(m, mujoco.mjtObj.mjOBJ_BODY, root)!r} is not fixed in the world")
        b = int(m.body_parentid[b])
    on_path = set(path)
    joints = []
    for body in _subtree(m, root):
        for j in range(int(m.body_jntadr[body]), int(m.body_jntadr[body] + m.body_jntnum[body])):
            name = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
            if body not in on_path:
                raise ObjimpError(f"joint {name!r} of the arm is not on the chain to its sensor site")
            if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ObjimpError(f"joint {name!r} of the arm is neither a hinge nor a slide")
            joints.append(j)
    return joints


def arm_alone(m: mujoco.MjModel, root: int, tool_site: int, T_world_base: np.ndarray | None = None) -> mujoco.MjModel:
    """A MuJoCo model of one arm alone, copied from a scene.

    The copy holds the subtree under ``root`` with its masses, inertias, joints (axis,
    anchor, reference, range, armature, damping, frictionloss) and the fixed tendons
    among its joints (their armature adds to M), and one site ``"tool"`` where
    ``tool_site`` is. It has no geoms, actuators, sensors or equalities: only what the
    controller's model needs. Gravity is the scene's. Static bodies (no joint) are fused
    into the bodies that carry them (MuJoCo's ``fusestatic``: the same dynamics; MJX's
    kinematics of jointless bodies compiles to code tens of times slower on the CPU).
    Bodies carry no names and joints the names ``q0``, ``q1``, ..., so that copies of like
    arms have like structure (they stack over arms).

    Args:
        m: the scene's compiled model.
        root: body id of the arm's base.
        tool_site: site id of the tool (wrist sensor) frame.
        T_world_base: (4, 4) pose of the base in the world; by default the base's pose in
            ``m`` at ``qpos0`` (the base is fixed, so at every state).

    Returns:
        The compiled model; qpos ``i`` is the i-th joint of :func:`chain_joints`.
    """
    joints = chain_joints(m, root, tool_site)
    if T_world_base is None:
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        pos, quat = d.xpos[root].copy(), d.xquat[root].copy()
    else:
        pos, quat = np.asarray(T_world_base[:3, 3], float), np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.asarray(T_world_base[:3, :3], float).reshape(-1))
    spec = mujoco.MjSpec()
    spec.compiler.degree = False  # the compiled model's angles (ranges, refs) are radians
    spec.compiler.fusestatic = True
    spec.option.gravity = m.opt.gravity.copy()
    made: dict[int, Any] = {}
    for b in _subtree(m, root):
        parent = spec.worldbody if b == root else made[int(m.body_parentid[b])]
        body_pos, body_quat = (pos, quat) if b == root else (m.body_pos[b], m.body_quat[b])
        made[b] = parent.add_body(
            pos=body_pos,
            quat=body_quat,
            mass=m.body_mass[b],
            ipos=m.body_ipos[b],
            iquat=m.body_iquat[b],
            inertia=m.body_inertia[b],
            explicitinertial=True,
        )
    names = {}
    for i, j in enumerate(joints):
        dof = int(m.jnt_dofadr[j])
        names[j] = f"q{i}"
        made[int(m.jnt_bodyid[j])].add_joint(
            name=names[j],
            type=mujoco.mjtJoint(m.jnt_type[j]),
            axis=m.jnt_axis[j],
            pos=m.jnt_pos[j],
            ref=m.qpos0[m.jnt_qposadr[j]],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE if m.jnt_limited[j] else mujoco.mjtLimited.mjLIMITED_FALSE,
            range=m.jnt_range[j],
            armature=m.dof_armature[dof],
            damping=m.dof_damping[dof],
            frictionloss=m.dof_frictionloss[dof],
        )
    made[int(m.site_bodyid[tool_site])].add_site(name=TOOL_SITE, pos=m.site_pos[tool_site], quat=m.site_quat[tool_site])
    for t in range(m.ntendon):
        wraps = range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t]))
        joint_wraps = (int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT) for w in wraps)
        if all(joint_wraps) and all(int(m.wrap_objid[w]) in names for w in wraps):
            tendon = spec.add_tendon(armature=m.tendon_armature[t])
            for w in wraps:
                tendon.wrap_joint(names[int(m.wrap_objid[w])], m.wrap_prm[w])
    return spec.compile()
