"""Scenes of k arms holding one object, written as MJCF that :mod:`objimp_jax.plant` loads.

Give the arms (an MJCF file of each arm alone, its base pose, the site on its last link
where the wrist force/torque sensor sits, and its grasp: a site of the object and a grasp
type), the object (mass, principal inertia, shape, home pose, grasp sites) and optionally
a spring scale under it; :func:`build_scene` returns the scene's MJCF text, following the
conventions of ``scenes/README.md``:

- arm ``<name>``: bodies ``<name>_base``, ``<name>_link1..n`` (the chain from the base to
  the sensor site), joints ``<name>_j1..n``, motors ``<name>_m1..n`` (the arm file's
  actuators on those joints, renamed), the sensor body ``<name>_ft_sensor`` (massless, a
  child of the last link at the sensor site) with site ``<name>_ft`` and sensors
  ``<name>_ft_force`` and ``<name>_ft_torque``; the arm file's other bodies keep their
  names, prefixed ``<name>_``;
- the object: body ``bar`` (frame at its centre of mass, along its principal axes) on the
  free joint ``bar_free``, grasp sites ``grasp_<name>`` and ``bar_centre``;
- grasps: rigid, a weld of ``<name>_ft_sensor`` to ``bar`` (body semantics, ``relpose``
  the grasp site's pose); point contact with friction, a connect of site ``<name>_ft`` to
  ``grasp_<name>``; frictionless point contact, a connect to a slider ``contact_<name>`` on
  the object that slides along the grasp site's x and y axes (the hand pushes along its z);
- the home keyframe ``home``: each arm's joints solved by damped least squares so that its
  sensor frame lies on its grasp frame (refused where that does not converge).

Bad input is refused with one-line ``ObjimpError`` messages. The arm files must hold one
arm each: a fixed base body with the chain of hinge or slide joints to the sensor site and
a motor on every joint (``scenes/vx300s.xml`` is an example).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

from objimp_jax.errors import ObjimpError
from objimp_jax.mjcf_model import TOOL_SITE, arm_alone, chain_joints

__all__ = [
    "GRASP_TYPES",
    "ArmSpec",
    "ObjectSpec",
    "ScaleSpec",
    "build_scene",
    "solve_home",
    "write_scene",
]

GRASP_TYPES = ("rigid", "point", "frictionless")
# Joints an arm needs for each grasp type: the directions its hand must move in.
MIN_JOINTS = {"rigid": 6, "point": 3, "frictionless": 1}
# Equalities of the grasps: 2 ms time constant, critically damped (20 steps of 0.1 ms).
EQ_SOLREF = (0.002, 1.0)
EQ_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
TIMESTEP = 1e-4
GRAVITY = (0.0, 0.0, -9.81)
IK_TOL = 1e-12  # m and rad, on the sensor frame's pose error
IK_ACCEPT = 1e-9  # a home pose farther than this from its grasp is refused
IK_ITERATIONS = 300
IK_DAMPING = 1e-3  # λ of the damped least squares (m, rad)
IK_MAX_STEP = 0.2  # rad (or m) per iteration


@dataclasses.dataclass(frozen=True)
class ArmSpec:
    """One arm of the scene.

    Attributes:
      name: the arm's prefix in the scene (``"left"`` gives ``left_j1``, ...).
      mjcf: path of an MJCF file of the arm alone.
      sensor_site: site of the arm file where the wrist force/torque sensor is mounted
        (on its last link); the sensor frame is this site's frame.
      grasp_site: name of the object's site this arm holds (a key of ``ObjectSpec.sites``).
      grasp: grasp type, one of :data:`GRASP_TYPES`.
      base_pos: (3,) position of the arm's base in the world (m).
      base_quat: (4,) orientation of the base in the world (w, x, y, z).
      q_init: (n,) joint positions from which the home pose is solved; by default the
        middle of each joint's range.
    """

    name: str
    mjcf: str | os.PathLike
    sensor_site: str
    grasp_site: str
    grasp: str = "rigid"
    base_pos: Sequence[float] = (0.0, 0.0, 0.0)
    base_quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0)
    q_init: Sequence[float] | None = None


@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    """The object the arms hold (the plant's body ``bar``).

    Attributes:
      mass: kg.
      inertia: (3,) principal moments about the centre of mass, along the body axes (kg m²).
      pos: (3,) home position of the centre of mass in the world (m).
      quat: (4,) home orientation in the world (w, x, y, z).
      shape: MuJoCo geom type of its looks and contact shape ("capsule", "box", ...).
      size: MuJoCo geom size of that shape (m).
      shape_quat: (4,) orientation of the geom in the object frame (a capsule's axis is
        its z).
      sites: grasp sites, name -> ((3,) position, (4,) orientation) in the object frame.
    """

    mass: float
    inertia: Sequence[float]
    pos: Sequence[float]
    shape: str
    size: Sequence[float]
    sites: Mapping[str, tuple[Sequence[float], Sequence[float]]]
    quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0)
    shape_quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class ScaleSpec:
    """A spring scale under the object (``scenes/dual_bar_scale.xml``'s design).

    A platform on the vertical slide ``scale_slide`` with a spring that rests at slide 0
    under gravity, a massless pad ``scale_pad`` on it whose box is the only geom the
    object can touch, and the force sensor ``scale_force`` (site ``scale_site``, on the
    pad's top, world axes): a load of N newtons reads (0, 0, +N).

    Attributes:
      top: (3,) centre of the pad's top face at rest (m).
      pad_half: (3,) half sizes of the pad box (m).
      stiffness: spring, N/m.
      damping: N s/m.
      platform_mass: kg.
    """

    top: Sequence[float]
    pad_half: Sequence[float] = (0.10, 0.02, 0.005)
    stiffness: float = 2000.0
    damping: float = 40.0
    platform_mass: float = 0.2


# ----------------------------------------------------------------------------------------
# Checks and the arm files


SLIDER_ARMATURE = 0.05  # kg, a frictionless contact's slides (triple_frictionless.xml's)


def _vec(name: str, x: Sequence[float], n: int) -> np.ndarray:
    try:
        v = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ObjimpError(f"{name} must be {n} finite numbers, got {x!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ObjimpError(f"{name} must be {n} finite numbers, got {v.tolist()}")
    return v


def _unit_quat(name: str, x: Sequence[float]) -> np.ndarray:
    q = _vec(name, x, 4)
    if abs(np.linalg.norm(q) - 1.0) > 1e-6:
        raise ObjimpError(f"{name} must be a unit quaternion (w, x, y, z), got {q.tolist()}")
    return q / np.linalg.norm(q)


def _pose(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat)
    T[:3, :3], T[:3, 3] = R.reshape(3, 3), pos
    return T


def _inertial(body, mass: float, inertia) -> None:
    """An explicit inertial at the body's origin, along its axes (all of it must be set for
    MuJoCo to write it out)."""
    body.mass, body.ipos, body.iquat, body.inertia = mass, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], list(inertia)
    body.explicitinertial = True


def _quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).reshape(-1))
    return q


@dataclasses.dataclass(frozen=True)
class _Arm:
    """An arm file read and checked: its spec, compiled model and chain."""

    spec: ArmSpec
    mj: mujoco.MjSpec
    model: mujoco.MjModel
    base: str  # root body's name in the file
    chain_bodies: tuple[str, ...]  # body of each joint
    joints: tuple[str, ...]
    actuators: tuple[str, ...]  # the motor of each joint
    site: int  # sensor site id in ``model``


def _read_arm(a: ArmSpec) -> _Arm:
    if not a.name or not a.name.replace("_", "").isalnum():
        raise ObjimpError(f"arm name must be letters, digits and underscores, got {a.name!r}")
    if a.grasp not in GRASP_TYPES:
        raise ObjimpError(f"arm {a.name!r}: grasp must be one of {', '.join(GRASP_TYPES)}, got {a.grasp!r}")
    path = pathlib.Path(a.mjcf)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
        model = spec.compile()
    except ValueError as e:
        raise ObjimpError(f"arm {a.name!r}: cannot load {str(path)!r}: {str(e).splitlines()[0]}") from None
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, a.sensor_site)
    if site < 0:
        raise ObjimpError(f"arm {a.name!r}: {path.name} has no site {a.sensor_site!r} for its sensor")
    roots = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    if len(roots) != 1:
        raise ObjimpError(f"arm {a.name!r}: {path.name} must hold one arm (one body in its worldbody)")
    try:
        joints = chain_joints(model, roots[0], site)
    except ObjimpError as e:
        raise ObjimpError(f"arm {a.name!r}: {e}") from None
    need = MIN_JOINTS[a.grasp]
    if len(joints) < need:
        raise ObjimpError(f"arm {a.name!r} has {len(joints)} joints; a {a.grasp} grasp needs at least {need}")
    name = lambda kind, i: mujoco.mj_id2name(model, kind, i)  # noqa: E731
    acts = []
    for j in joints:
        mine = [
            u
            for u in range(model.nu)
            if model.actuator_trntype[u] == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[u, 0] == j
        ]
        if len(mine) != 1 or not name(mujoco.mjtObj.mjOBJ_ACTUATOR, mine[0]):
            raise ObjimpError(
                f"arm {a.name!r}: joint {name(mujoco.mjtObj.mjOBJ_JOINT, j)!r} needs one named motor in {path.name}"
            )
        acts.append(name(mujoco.mjtObj.mjOBJ_ACTUATOR, mine[0]))
    if a.q_init is not None:
        _vec(f"arm {a.name!r} q_init (one per joint)", a.q_init, len(joints))
    bodies = [int(model.jnt_bodyid[j]) for j in joints]
    if len(set(bodies)) != len(bodies):
        raise ObjimpError(f"arm {a.name!r}: each link of {path.name} must have one joint")
    missing = [b for b in (roots[0], *bodies) if not name(mujoco.mjtObj.mjOBJ_BODY, b)]
    if missing or any(not name(mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints):
        raise ObjimpError(f"arm {a.name!r}: the base, links and joints of {path.name} must be named")
    return _Arm(
        spec=a,
        mj=spec,
        model=model,
        base=name(mujoco.mjtObj.mjOBJ_BODY, roots[0]),
        chain_bodies=tuple(name(mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies),
        joints=tuple(name(mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints),
        actuators=tuple(acts),
        site=int(site),
    )


# ----------------------------------------------------------------------------------------
# Home pose by inverse kinematics


def solve_home(
    model: mujoco.MjModel, site: int, T_target: np.ndarray, q_init: Sequence[float], position_only: bool = False
) -> tuple[np.ndarray, float]:
    """Joint positions that put a site of one arm on a target pose (damped least squares).

    Joint limits are respected (each step is projected into the ranges).

    Args:
      model: the arm alone (:func:`objimp_jax.mjcf_model.arm_alone`; qpos = its joints,
        base outwards).
      site: the site to place (the sensor frame).
      T_target: (4, 4) target pose of the site in the model's world frame.
      q_init: (n,) start.
      position_only: match the position only (arms with fewer than 6 joints).

    Returns:
      ``(q, residual)``: the last iterate and the norm of its pose error (m and rad,
      ``[Rᵀ Δp; log(Rᵀ R_target)]`` in the site frame).
    """
    d = mujoco.MjData(model)
    lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.inf)
    hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.inf)
    q = np.clip(np.asarray(q_init, dtype=float), lo, hi)
    q_target = _quat(T_target[:3, :3])
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    rows = 3 if position_only else 6

    def error(q):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        R = d.site_xmat[site].reshape(3, 3)
        e_rot = np.zeros(3)
        mujoco.mju_subQuat(e_rot, q_target, _quat(R))
        return np.concatenate([R.T @ (T_target[:3, 3] - d.site_xpos[site]), e_rot])[:rows], R

    e, R = error(q)
    for _ in range(IK_ITERATIONS):
        if np.linalg.norm(e) < IK_TOL:
            break
        mujoco.mj_jacSite(model, d, jacp, jacr, site)
        J = np.concatenate([R.T @ jacp, R.T @ jacr])[:rows]
        dq = J.T @ np.linalg.solve(J @ J.T + IK_DAMPING**2 * np.eye(rows), e)
        step = np.linalg.norm(dq)
        q = np.clip(q + dq * min(1.0, IK_MAX_STEP / max(step, 1e-300)), lo, hi)
        e, R = error(q)
    return q, float(np.linalg.norm(e))


# ----------------------------------------------------------------------------------------
# The scene


def _rename_arm(arm: _Arm) -> tuple[str, ...]:
    """Give the arm file's spec the scene's names (before the prefix); returns the motor
    names in joint order."""
    mj = arm.mj
    mj.body(arm.base).name = "base"
    for i, (b, j, u) in enumerate(zip(arm.chain_bodies, arm.joints, arm.actuators, strict=True), start=1):
        mj.body(b).name = f"link{i}"
        mj.joint(j).name = f"j{i}"
        act = mj.actuator(u)
        act.name, act.target = f"m{i}", f"j{i}"
    return tuple(f"m{i}" for i in range(1, len(arm.joints) + 1))


def _add_sensor(arm: _Arm) -> None:
    """The massless sensor body at the arm's sensor site, with site ``ft`` and its sensors."""
    mj = arm.mj
    site = mj.site(arm.spec.sensor_site)
    body = site.parent.add_body(name="ft_sensor", pos=site.pos, quat=site.quat)
    body.add_site(name="ft", size=[0.012, 0.0, 0.0])


def build_scene(
    arms: Sequence[ArmSpec],
    obj: ObjectSpec,
    scale: ScaleSpec | None = None,
    name: str = "scene",
    comment: str = "",
) -> str:
    """The MJCF text of a scene of ``arms`` holding ``obj`` (module docstring).

    Args:
      arms: the arms, at least two, in scene order.
      obj: the object.
      scale: an optional spring scale under the object.
      name: the MJCF model name.
      comment: text of an XML comment put at the top of the file (how it was made).

    Returns:
      The MJCF text; save it and load it with :func:`objimp_jax.plant.load_scene_file`.

    Raises:
      ObjimpError: bad input (module docstring), in one line.
    """
    if len(arms) < 2:
        raise ObjimpError(f"a scene needs at least 2 arms, got {len(arms)}")
    names = [a.name for a in arms]
    if len(set(names)) != len(names):
        raise ObjimpError(f"arm names must differ, got {names}")
    mass = float(obj.mass)
    inertia = _vec("object inertia", obj.inertia, 3)
    if not (np.isfinite(mass) and mass > 0) or np.any(inertia <= 0):
        raise ObjimpError("the object's mass and principal moments must be positive")
    if np.any(inertia.sum() - 2 * inertia < -1e-12 * inertia.sum()):
        raise ObjimpError(f"the object's principal moments {inertia.tolist()} break the triangle inequality")
    T_w_obj = _pose(_vec("object pos", obj.pos, 3), _unit_quat("object quat", obj.quat))
    sites = {
        s: _pose(_vec(f"site {s!r} pos", p, 3), _unit_quat(f"site {s!r} quat", q)) for s, (p, q) in obj.sites.items()
    }
    read = [_read_arm(a) for a in arms]
    for a in arms:
        if a.grasp_site not in sites:
            known = ", ".join(sites) or "none"
            raise ObjimpError(
                f"arm {a.name!r}: grasp site {a.grasp_site!r} is not a site of the object (known: {known})"
            )
    if len({a.grasp_site for a in arms}) != len(arms):
        raise ObjimpError("each arm needs its own grasp site")

    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = GRAVITY
    world = spec.worldbody
    world.add_light(name="top", pos=[0, 0, 3], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[2, 2, 0.05],
        contype=0,
        conaffinity=0,
        rgba=[0.9, 0.9, 0.9, 1],
    )
    for arm in read:
        _rename_arm(arm)
        _add_sensor(arm)
        arm.mj.option.timestep = TIMESTEP  # attach keeps the parent's options: no conflict to report
        arm.mj.option.integrator = spec.option.integrator
        arm.mj.option.gravity = GRAVITY
        a = arm.spec
        pos, quat = (
            _vec(f"arm {a.name!r} base_pos", a.base_pos, 3),
            _unit_quat(f"arm {a.name!r} base_quat", a.base_quat),
        )
        frame = world.add_frame(name=f"{a.name}_mount", pos=pos, quat=quat)
        frame.attach_body(arm.mj.body("base"), f"{a.name}_", "")

    body = world.add_body(name="bar", pos=T_w_obj[:3, 3], quat=_quat(T_w_obj[:3, :3]))
    body.add_freejoint(name="bar_free")
    _inertial(body, mass, inertia)
    try:
        shape = getattr(mujoco.mjtGeom, f"mjGEOM_{obj.shape.upper()}")
    except AttributeError:
        raise ObjimpError(f"unknown object shape {obj.shape!r}") from None
    body.add_geom(
        name="bar_geom",
        type=shape,
        size=list(obj.size) + [0.0] * (3 - len(obj.size)),
        quat=_unit_quat("shape_quat", obj.shape_quat),
        contype=2,
        conaffinity=0,
        condim=1,
        friction=[0.8, 0.005, 0.0001],
        solref=[0.002, 1.0],
        solimp=[0.95, 0.99, 0.001, 0.5, 2.0],
        rgba=[0.2, 0.4, 0.8, 1],
        density=0.0,
    )
    body.add_site(name="bar_centre", size=[0.01, 0, 0])
    for a in arms:
        T = sites[a.grasp_site]
        body.add_site(name=f"grasp_{a.name}", pos=T[:3, 3], quat=_quat(T[:3, :3]), size=[0.012, 0, 0])
        if a.grasp == "frictionless":
            slider = body.add_body(name=f"contact_{a.name}", pos=T[:3, 3], quat=_quat(T[:3, :3]))
            # The slides' armature (sliding inertia only) keeps MuJoCo's regularisation of the
            # connect small against its mobility, as in triple_frictionless.xml
            # (scenes/README.md: a bare 0.01 g slider is regularised 460 times its mobility).
            for axis, tag in (([1, 0, 0], "x"), ([0, 1, 0], "y")):
                slider.add_joint(
                    name=f"contact_{a.name}_{tag}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                    armature=SLIDER_ARMATURE,
                )  # fmt: skip
            _inertial(slider, 1e-5, [1e-11] * 3)
            slider.add_site(name=f"contact_{a.name}_site", size=[0.008, 0, 0])

    eq = dict(solref=list(EQ_SOLREF), solimp=list(EQ_SOLIMP))
    for a in arms:
        T = sites[a.grasp_site]
        if a.grasp == "rigid":
            spec.add_equality(
                name=f"weld_{a.name}",
                type=mujoco.mjtEq.mjEQ_WELD,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                name1="bar",
                name2=f"{a.name}_ft_sensor",
                data=np.concatenate([np.zeros(3), T[:3, 3], _quat(T[:3, :3]), [1.0, 0.0]]),
                **eq,
            )
        else:
            site1 = f"grasp_{a.name}" if a.grasp == "point" else f"contact_{a.name}_site"
            spec.add_equality(
                name=f"connect_{a.name}",
                type=mujoco.mjtEq.mjEQ_CONNECT,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                name1=site1,
                name2=f"{a.name}_ft",
                **eq,
            )
    for a in arms:
        spec.add_sensor(
            name=f"{a.name}_ft_force",
            type=mujoco.mjtSensor.mjSENS_FORCE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"{a.name}_ft",
        )
        spec.add_sensor(
            name=f"{a.name}_ft_torque",
            type=mujoco.mjtSensor.mjSENS_TORQUE,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"{a.name}_ft",
        )
    if scale is not None:
        _add_scale(spec, scale)

    xml = spec.to_xml()
    # The home pose is solved on the model as written (MuJoCo writes 6 significant
    # digits), so that the keyframe, written in full precision, satisfies its grasps.
    model = mujoco.MjModel.from_xml_string(xml)
    qpos = model.qpos0.copy()
    for arm in read:
        for i, qi in enumerate(_home(model, arm), start=1):
            qpos[model.jnt_qposadr[model.joint(f"{arm.spec.name}_j{i}").id]] = qi
    key = " ".join(repr(float(x)) for x in qpos)
    xml = xml.replace("</mujoco>", f'  <keyframe>\n    <key name="home" qpos="{key}"/>\n  </keyframe>\n</mujoco>')
    if comment:
        xml = "<!--\n" + comment.replace("--", "- -").strip("\n") + "\n-->\n" + xml
    return xml


def _home(model: mujoco.MjModel, arm: _Arm) -> np.ndarray:
    """The joint positions of ``arm`` in the scene ``model`` (object at its home pose,
    ``qpos0``) that put its sensor frame on its grasp frame.

    Raises:
      ObjimpError: where inverse kinematics does not converge from the arm's ``q_init``.
    """
    a = arm.spec
    base = model.body(f"{a.name}_base").id
    alone = arm_alone(model, base, model.site(f"{a.name}_ft").id)
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    g = model.site(f"grasp_{a.name}").id
    target = _pose(d.site_xpos[g], _quat(d.site_xmat[g].reshape(3, 3)))
    n = alone.nq
    lo, hi = alone.jnt_range[:, 0], alone.jnt_range[:, 1]
    q0 = np.where(alone.jnt_limited, 0.5 * (lo + hi), 0.0) if a.q_init is None else _vec("q_init", a.q_init, n)
    q, res = solve_home(alone, alone.site(TOOL_SITE).id, target, q0, position_only=n < 6)
    if res > IK_ACCEPT:
        raise ObjimpError(
            f"arm {a.name!r} cannot reach grasp site {a.grasp_site!r} from its base at "
            f"{np.round(d.xpos[base], 4).tolist()}: inverse kinematics stops {res:.3g} (m, rad) away"
        )
    return q


def _add_scale(spec: mujoco.MjSpec, scale: ScaleSpec) -> None:
    """The spring scale of :class:`ScaleSpec` in ``spec``."""
    top = _vec("scale top", scale.top, 3)
    half = _vec("scale pad_half", scale.pad_half, 3)
    if np.any(half <= 0) or scale.stiffness <= 0 or scale.damping < 0 or scale.platform_mass <= 0:
        raise ObjimpError("the scale's pad, stiffness and platform mass must be positive, its damping non-negative")
    pad_mass = 1e-6
    platform_z = top[2] - 2 * half[2]
    spec.worldbody.add_geom(
        name="scale_housing",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[top[0], top[1], 0.5 * (platform_z - 0.005)],
        size=[half[0] + 0.02, half[1] + 0.02, 0.5 * (platform_z - 0.005)],
        contype=0,
        conaffinity=0,
        rgba=[0.35, 0.35, 0.35, 1],
    )
    platform = spec.worldbody.add_body(name="scale_platform", pos=[top[0], top[1], platform_z])
    m = scale.platform_mass
    platform.add_joint(
        name="scale_slide",
        type=mujoco.mjtJoint.mjJNT_SLIDE,
        axis=[0, 0, 1],
        stiffness=scale.stiffness,
        damping=scale.damping,
        springref=(m + pad_mass) * -GRAVITY[2] / scale.stiffness,
    )
    _inertial(platform, m, [m * 0.01, m * 0.01, m * 0.02])
    pad = platform.add_body(name="scale_pad")
    _inertial(pad, pad_mass, [1e-10] * 3)
    pad.add_geom(
        name="scale_pad_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0, 0, half[2]],
        size=half,
        contype=0,
        conaffinity=2,
        condim=1,
        friction=[0.8, 0.005, 0.0001],
        solref=[0.002, 1.0],
        solimp=[0.95, 0.99, 0.001, 0.5, 2.0],
        rgba=[0.8, 0.3, 0.2, 1],
    )
    pad.add_site(name="scale_site", pos=[0, 0, 2 * half[2]], size=[0.01, 0, 0])
    spec.add_sensor(
        name="scale_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="scale_site"
    )


def write_scene(path: str | os.PathLike, *args, **kwargs) -> pathlib.Path:
    """:func:`build_scene` written to ``path`` (same arguments after it); returns the path."""
    path = pathlib.Path(path)
    path.write_text(build_scene(*args, **kwargs))
    return path
