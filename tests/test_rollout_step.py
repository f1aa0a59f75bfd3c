"""The closed loop's physics step: ``mjx_loop.step`` computes the sensors only where they are
read, and is otherwise ``mjx.step`` field for field."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

from objimp_jax import mjx_loop, solvers
from objimp_jax.plant import load_scene

pytestmark = pytest.mark.slow  # mjx.step and mjx_loop.step compiled


@pytest.fixture(scope="module")
def held_bar():
    """The dual-arm bar scene, one step into a held start with torques that move it."""
    scene = load_scene("dual_bar", coulomb_scale=0.0)
    mx, d0 = mjx_loop.mjx_home(scene, jnp.float64)
    rng = np.random.default_rng(0)
    d0 = d0.replace(ctrl=jnp.asarray(rng.normal(0.0, 5.0, scene.model.nu)), qvel=d0.qvel + 0.01)
    # In the dtypes a step gives (some index fields widen), as the closed loop carries it:
    # the step below and the tests' steps are then one compiled program.
    like = jax.eval_shape(mjx.forward, mx, d0)
    # Committed to the device, as the step's output is: the fixture's step and the tests'
    # on its output are then one compiled program, not two.
    d0 = jax.device_put(jax.tree_util.tree_map(lambda x, t: jnp.asarray(x, t.dtype), d0, like), jax.devices()[0])
    return scene, mx, jax.jit(mjx.step)(mx, d0)


def _fields(d) -> dict[str, np.ndarray]:
    return {jax.tree_util.keystr(p): np.asarray(x) for p, x in jax.tree_util.tree_flatten_with_path(d)[0]}


def test_step_with_sensors_is_mjx_step_field_for_field(held_bar):
    _scene, mx, d = held_bar
    quiet = solvers.apply_options(mx, {"disable": ["sensor"]})
    ref = _fields(jax.jit(mjx.step)(mx, d))
    new = _fields(jax.jit(mjx_loop.step)(mx, quiet, d, jnp.asarray(True)))
    assert ref.keys() == new.keys()
    for k in ref:
        np.testing.assert_allclose(new[k], ref[k], rtol=0, atol=1e-12, err_msg=k)
    assert np.any(np.abs(ref[".sensordata"]) > 1.0)  # wrist forces of the held bar are read


def test_step_without_sensors_keeps_the_last_readings_and_the_same_state(held_bar):
    _scene, mx, d = held_bar
    quiet = solvers.apply_options(mx, {"disable": ["sensor"]})
    ref = _fields(jax.jit(mjx.step)(mx, d))
    new = _fields(jax.jit(mjx_loop.step)(mx, quiet, d, jnp.asarray(False)))
    np.testing.assert_array_equal(new[".sensordata"], np.asarray(d.sensordata))
    assert not np.allclose(ref[".sensordata"], np.asarray(d.sensordata))  # the step did change them
    # The acceleration sensors' own by-products (body accelerations and interaction forces of
    # rne_postconstraint) are skipped with them; no other field differs.
    skipped = {".sensordata", "._impl.cacc", "._impl.cfrc_int", "._impl.cfrc_ext"}
    differs = {k for k in ref if not np.allclose(new[k], ref[k], rtol=0, atol=1e-12)}
    assert differs <= skipped and ".sensordata" in differs, differs


def test_skipping_sensors_is_a_branch_under_vmap(held_bar):
    """The flag is the same for every world: batched, the step must not compute the sensors
    of a skipped step (a select would), so its cost drops; checked on the lowered program."""
    _scene, mx, d = held_bar
    quiet = solvers.apply_options(mx, {"disable": ["sensor"]})
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), d)
    f = jax.vmap(mjx_loop.step, in_axes=(None, None, 0, None))
    text = jax.jit(f).lower(mx, quiet, batch, jnp.asarray(False)).as_text()
    assert "stablehlo.case" in text or "stablehlo.if" in text
