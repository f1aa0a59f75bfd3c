"""The object board's latency (``Timing.object_lag``): the arms act on the object output
of the ticks before their window, one arm window late; the C engine refuses it.

The window's controller ticks (``mjx_loop._Loop.ticks``, what every MJX program runs at a
window's start) are checked here on their own, against the object and arm modules called
by hand, on a reading of the C engine at the short figure 4's home: no MJX program is
compiled. The lag's closed loop on MJX runs in the tune's programs (``tune_fig4_gpu.toml``
has ``object_lag = 1``: tests/test_tune_gradient.py)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shared

from objimp_jax import c_loop, controller, mjx_loop, plant
from objimp_jax.experiments import paper

pytestmark = pytest.mark.usefixtures("_x64")  # conftest.py

DTYPE = jnp.float64


@pytest.fixture(scope="module")
def setup(_x64):
    """The short fig4's controller, task and the controller state held at home (``prime``),
    and a later reading with the bar 2 mm off its home, so that a new object tick's output
    differs from the held one."""
    exp = shared.experiment("fig4")
    scene = plant.load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    timing = paper.timing_for(exp)
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=DTYPE), timing, DTYPE)
    task = paper.build_task(exp, scene, DTYPE)
    d = plant.home_data(scene)
    s0 = plant.sense(scene, jnp.asarray(d.qpos), jnp.asarray(d.qvel), jnp.asarray(d.sensordata))
    held = controller.prime(ctrl, task, s0)
    s1 = s0.replace(p_world_obj=s0.p_world_obj + jnp.asarray([0.0, 0.0, 0.002]))
    return scene, timing, ctrl, task, held, s1


def _ticks(setup, lag: int, offset: int, priming: bool = False):
    """The window's ticks of the loop with ``object_lag = lag``: an object tick at the
    window's start where ``offset == 0``, none where ``offset == -1``."""
    scene, timing, ctrl, task, held, s1 = setup
    t = controller.Timing(timing.object_every, timing.arm_every, object_lag=lag)
    loop = mjx_loop._Loop(
        scene=scene, timing=t, act=None, latency=False, mx=None, mx_quiet=None, ctrl=ctrl, task=task,
        noise=None, key=None, cs_init=controller.init_controller_state(ctrl, task),
    )  # fmt: skip
    carry = mjx_loop.WindowCarry(
        d=None, cs=held, pending=s1, pending_t=jnp.zeros((), DTYPE), has_pending=jnp.zeros((), bool)
    )
    x = mjx_loop.WindowInputs(
        j=jnp.asarray(3, jnp.int32), offset=jnp.asarray(offset, jnp.int32), lag=jnp.asarray(0, jnp.int32),
        priming=jnp.asarray(priming),
    )  # fmt: skip
    t0 = jnp.asarray(3 * t.arm_every * scene.dt, DTYPE)
    return loop.ticks(carry, x, s1, t0), t0


def _same(a, b) -> bool:
    """Two pytrees of one structure, equal to the bit."""
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb, strict=True))


def test_with_the_lag_the_arms_act_on_the_object_output_of_the_window_before(setup):
    _, _, ctrl, task, held, s1 = setup
    now, t0 = _ticks(setup, 0, 0)
    late, _ = _ticks(setup, 1, 0)
    ticked = controller.object_tick(ctrl, task, held, s1, t0)  # the object module on this window's reading
    assert not np.allclose(np.asarray(ticked.obj_out.F_wrist_d), np.asarray(held.obj_out.F_wrist_d))
    # Both run the object tick and keep its output for the next window.
    assert _same(now.obj_out, ticked.obj_out) and _same(late.obj_out, ticked.obj_out)
    # Without the lag the arms act on it at once; with it, on the output held before.
    assert _same(now.tau, controller.arm_tick(ctrl, ticked, s1).tau)
    assert _same(late.tau, controller.arm_tick(ctrl, ticked.replace(obj_out=held.obj_out), s1).tau)
    assert not np.allclose(np.asarray(now.tau), np.asarray(late.tau))


def test_a_window_without_an_object_tick_acts_on_the_last_output_with_or_without_the_lag(setup):
    _, _, ctrl, _, held, s1 = setup
    now, _ = _ticks(setup, 0, -1)
    late, _ = _ticks(setup, 1, -1)
    want = controller.arm_tick(ctrl, held, s1)
    assert _same(now.obj_out, held.obj_out) and _same(late.obj_out, held.obj_out)
    assert _same(now.tau, want.tau) and _same(late.tau, want.tau)


def test_a_priming_pass_acts_on_its_own_output_whatever_the_lag(setup):
    """A priming pass (``controller.prime``) restarts the controller; no earlier output exists."""
    now, _ = _ticks(setup, 0, -1, priming=True)
    late, _ = _ticks(setup, 1, -1, priming=True)
    assert _same(now.obj_out, late.obj_out) and _same(now.tau, late.tau)


def test_the_c_engine_refuses_the_lag_and_the_lag_is_at_most_one_window(setup):
    scene, _, ctrl, task, _, _ = setup
    with pytest.raises(ValueError, match="MJX loop only"):
        c_loop.run_c(scene, ctrl, task, controller.Timing(22, 17, object_lag=1), 12)
    with pytest.raises(ValueError, match="0 or 1"):
        controller.Timing(22, 17, object_lag=2)
