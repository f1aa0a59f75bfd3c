"""The controller's arm model as a property of the scene: ``load_scene(..., arm_model=)``
("auto", "dh", "mjcf") and what is refused. (The closed loop with either model of the
PUMA: tests/test_arm_mjcf.py.)"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import arm_dh, arm_mjcf, perturb, xla_options
from objimp_jax.errors import ObjimpError
from objimp_jax.plant import load_scene, load_scene_file
from objimp_jax.scenes import scene_path

pytestmark = pytest.mark.usefixtures("_x64")  # conftest.py


@pytest.mark.parametrize(
    ("name", "kind"),
    [("dual_bar", "dh"), ("triple_frictionless", "dh"), ("aloha_bar", "mjcf"), ("aloha_scale", "mjcf")],
)
def test_auto_takes_the_dh_model_where_it_is_the_arm(name, kind):
    scene = load_scene(name)
    assert scene.arm_model == kind
    assert isinstance(scene.nominal.arms, arm_dh.ArmParams if kind == "dh" else arm_mjcf.MjcfArm)


def test_the_puma_scenes_load_with_mjcf_models_too():
    scene = load_scene("triple_mixed", arm_model="mjcf")
    assert scene.arm_model == "mjcf" and scene.nominal.arms.tau_max.shape == (3, 6)
    np.testing.assert_array_equal(np.asarray(scene.nominal.arms.tau_max[0]), arm_dh.PUMA560_TAU_MAX)


def test_a_bad_choice_or_file_is_refused(tmp_path):
    with pytest.raises(ObjimpError, match=r"arm_model must be one of auto, dh, mjcf, got 'urdf'"):
        load_scene("dual_bar", arm_model="urdf")
    with pytest.raises(ObjimpError, match=r"cannot load scene '.*nowhere.xml'"):
        load_scene_file(tmp_path / "nowhere.xml")


def test_a_joint_out_of_the_chains_order_is_refused(tmp_path):
    """A 7th joint on the left hand, named left_j7 but placed before left_j6: the joints
    j1..j7 must be the chain from the base to the sensor, in order."""
    xml = scene_path("aloha_bar").read_text()
    seventh = '<joint name="left_j7" axis="0 0 1" range="-1 1"/>\n'
    xml = xml.replace('<joint name="left_j6"', seventh + '<joint name="left_j6"', 1)
    path = tmp_path / "seven.xml"
    path.write_text(xml)
    with pytest.raises(ObjimpError, match=r"joints left_j1..j7 must be the chain from left_base to left_ft, in order"):
        load_scene_file(path)


@pytest.mark.slow
def test_the_held_start_of_a_moved_grasp_is_the_same_with_either_model():
    """perturb.held_home solves the arms' kinematics with the controller's model type."""
    scenes = [load_scene("dual_bar", arm_model=k) for k in ("dh", "mjcf")]
    p = perturb.nominal(scenes[0], jnp.float64).replace(
        grasp_pos=jnp.array([[0.004, 0.0, -0.003], [0.0, -0.002, 0.003]]),
        grasp_rot=jnp.array([[0.003, 0.0, 0.0], [0.0, 0.0, -0.004]]),
    )
    opts = [xla_options.compiler_options(s.nominal.arms) for s in scenes]  # XLA's level for the MJCF model only
    q = [
        np.asarray(jax.jit(lambda p, s=s: perturb.held_home(s, jnp.asarray(s.home_qpos), p), compiler_options=o)(p))
        for s, o in zip(scenes, opts, strict=True)
    ]
    assert np.abs(q[0] - scenes[0].home_qpos).max() > 1e-3
    np.testing.assert_allclose(q[1], q[0], atol=1e-10)
