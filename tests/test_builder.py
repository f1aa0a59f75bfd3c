"""objimp_jax.scenes.builder: scenes of k arms holding one object, and what it refuses."""

from __future__ import annotations

import dataclasses
import re

import mujoco
import numpy as np
import pytest

from objimp_jax import grasp
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import load_scene_file
from objimp_jax.scenes import build_aloha, builder, scene_path

VX300S = scene_path("vx300s")
VX300S_XML = VX300S.read_text()


def _arm_file(tmp_path, name: str, edit) -> str:
    """A copy of vx300s.xml changed by ``edit`` (text -> text)."""
    path = tmp_path / f"{name}.xml"
    path.write_text(edit(VX300S_XML))
    return str(path)


def _five_joints(xml: str) -> str:
    """vx300s.xml without its wrist-rotate joint and motor (5 joints)."""
    xml = re.sub(r'\s*<joint name="wrist_rotate"[^>]*/>', "", xml)
    return re.sub(r'\s*<motor name="wrist_rotate"[^>]*/>', "", xml)


def _aloha(**arm_changes):
    """The aloha_bar arms and bar, the left arm changed by ``arm_changes``."""
    left, right = build_aloha.arms()
    return [dataclasses.replace(left, **arm_changes), right], build_aloha.bar()


def _refused(arms, obj, match: str, **kwargs) -> str:
    with pytest.raises(ObjimpError, match=match) as e:
        builder.build_scene(arms, obj, **kwargs)
    assert "\n" not in str(e.value)
    return str(e.value)


def test_a_rigid_grasp_needs_six_joints(tmp_path):
    arms, obj = _aloha(mjcf=_arm_file(tmp_path, "five", _five_joints))
    _refused(arms, obj, r"arm 'left' has 5 joints; a rigid grasp needs at least 6")


def test_a_grasp_site_the_object_lacks_is_refused():
    arms, obj = _aloha(grasp_site="middle")
    _refused(arms, obj, r"arm 'left': grasp site 'middle' is not a site of the object \(known: left, right\)")


def test_a_sensor_site_the_arm_lacks_is_refused():
    arms, obj = _aloha(sensor_site="flange")
    _refused(arms, obj, r"arm 'left': vx300s.xml has no site 'flange' for its sensor")


def test_a_base_too_far_from_its_grasp_is_refused():
    arms, obj = _aloha(base_pos=(-1.5, 0.5, 0.0))
    _refused(arms, obj, r"arm 'left' cannot reach grasp site 'left' from its base at \[-1.5, 0.5, 0.0\]")


def test_a_joint_without_a_motor_is_refused(tmp_path):
    path = _arm_file(tmp_path, "no_motor", lambda x: re.sub(r'\s*<motor name="elbow"[^>]*/>', "", x))
    arms, obj = _aloha(mjcf=path)
    _refused(arms, obj, r"arm 'left': joint 'elbow' needs one named motor")


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (dict(grasp="glued"), r"grasp must be one of rigid, point, frictionless"),
        (dict(name="right"), r"arm names must differ"),
        (dict(name="left arm"), r"arm name must be letters"),
        (dict(base_quat=(1.0, 1.0, 0.0, 0.0)), r"base_quat must be a unit quaternion"),
        (dict(mjcf="no_such_arm.xml"), r"arm 'left': cannot load 'no_such_arm.xml'"),
        (dict(q_init=(0.0, 1.0)), r"arm 'left' q_init \(one per joint\) must be 6 finite numbers, got \[0.0, 1.0\]"),
    ],
)
def test_bad_arm_input_is_refused(change, match):
    arms, obj = _aloha(**change)
    _refused(arms, obj, match)


def test_bad_object_input_is_refused():
    arms, obj = _aloha()
    _refused(arms, dataclasses.replace(obj, inertia=(1.0, 1.0, 3.0)), r"break the triangle inequality")
    _refused(arms, dataclasses.replace(obj, mass=-1.0), r"mass and principal moments must be positive")
    _refused(arms, dataclasses.replace(obj, shape="blob"), r"unknown object shape 'blob'")
    _refused(arms[:1], obj, r"at least 2 arms")


def _build_and_load(tmp_path, kinds, **arm_changes):
    """A scene with the aloha arms holding the bar by grasps ``kinds`` (left, right)."""
    left, right = build_aloha.arms()
    arms = [dataclasses.replace(left, grasp=kinds[0], **arm_changes), dataclasses.replace(right, grasp=kinds[1])]
    path = builder.write_scene(tmp_path / "scene.xml", arms, build_aloha.bar(), name="test")
    return path, load_scene_file(path)


@pytest.mark.parametrize("kinds", [("rigid", "point"), ("rigid", "frictionless")])
def test_point_and_frictionless_grasps_load_with_their_types(tmp_path, kinds):
    _path, scene = _build_and_load(tmp_path, kinds)
    assert scene.name == "scene" and scene.nominal.grasps.kinds == kinds
    assert scene.arm_model == "mjcf"
    m = scene.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    assert d.nefc > 0 and np.abs(d.efc_pos[d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]).max() < 1e-12
    if kinds[1] == "frictionless":
        # The hand pushes along the grasp frame's z: the slider's plane normal.
        S = np.asarray(scene.nominal.grasps.S)[6:, -1]
        np.testing.assert_allclose(np.abs(S), [0, 0, 1, 0, 0, 0], atol=1e-12)
        assert m.body("contact_right").parentid == m.body("bar").id
    else:
        assert m.equality("connect_right").type == mujoco.mjtEq.mjEQ_CONNECT


def test_a_five_joint_arm_builds_for_a_point_contact_but_the_law_refuses_it(tmp_path):
    five = _arm_file(tmp_path, "five", _five_joints)
    with pytest.raises(ObjimpError, match=r"arm 'left' has 5 joints; the arm module drives 6"):
        _build_and_load(tmp_path, ("point", "rigid"), mjcf=five, q_init=build_aloha.Q_INIT[:5])


def test_the_written_scene_follows_the_conventions(tmp_path):
    _path, scene = _build_and_load(tmp_path, ("rigid", "rigid"))
    m = scene.model
    for side in ("left", "right"):
        for name in ("base", *(f"link{i}" for i in range(1, 7)), "ft_sensor"):
            m.body(f"{side}_{name}")
        assert [m.actuator(f"{side}_m{i}").trnid[0] for i in range(1, 7)] == [
            m.joint(f"{side}_j{i}").id for i in range(1, 7)
        ]
        assert m.site(f"{side}_ft").bodyid == m.body(f"{side}_ft_sensor").id
        assert m.body(f"{side}_ft_sensor").parentid == m.body(f"{side}_link6").id
        assert m.body_mass[m.body(f"{side}_ft_sensor").id] == 0.0
        # The arm file's other bodies keep their names, prefixed.
        m.body(f"{side}_gripper_prop_link")
    assert m.equality("weld_left").obj1id == m.body("bar").id
    assert scene.nominal.grasps.kinds == (grasp.RIGID, grasp.RIGID)


def test_solve_home_reaches_a_pose_and_reports_what_it_cannot():
    m = mujoco.MjModel.from_xml_path(str(VX300S))
    site = m.site("ft_mount").id
    d = mujoco.MjData(m)
    q_goal = np.array([0.3, -0.2, 0.4, 0.2, 1.2, -0.3])
    d.qpos[:] = q_goal
    mujoco.mj_kinematics(m, d)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = d.site_xmat[site].reshape(3, 3), d.site_xpos[site]
    q, res = builder.solve_home(m, site, T, q_goal + 0.1)
    assert res < 1e-12
    np.testing.assert_allclose(q, q_goal, atol=1e-9)
    T_far = T.copy()
    T_far[:3, 3] += [2.0, 0.0, 0.0]
    assert builder.solve_home(m, site, T_far, q_goal)[1] > 1.0
    assert builder.solve_home(m, site, T_far, q_goal, position_only=True)[1] > 1.0
    # Position only: the orientation is left free.
    T_pos = T.copy()
    T_pos[:3, :3] = np.eye(3)
    q, res = builder.solve_home(m, site, T_pos, q_goal + 0.1, position_only=True)
    assert res < 1e-12
