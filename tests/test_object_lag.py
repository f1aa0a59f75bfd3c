"""The object board's latency (``Timing.object_lag``): the arms act on the object output
of the ticks before their window, one arm window late; the C engine refuses it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from objimp_jax import c_loop, controller, mjx_loop
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene

pytestmark = pytest.mark.slow

DTYPE = jnp.float64
N_WINDOWS = 12  # 20 ms of a figure-4 start: enough object ticks to see the lag


def _run(lag):
    exp = paper.get("fig4")
    scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    timing = controller.Timing(22, 17, object_lag=lag)
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=DTYPE), timing, DTYPE)
    task = paper.build_task(exp, scene, DTYPE)
    mx, d0 = mjx_loop.mjx_home(scene, DTYPE)
    return jax.jit(mjx_loop.make_mjx_rollout(scene, timing, N_WINDOWS))(mx, d0, ctrl, task), scene, ctrl, task


def test_the_object_lag_delays_what_the_arms_act_on_and_is_mjx_only():
    (now, scene, ctrl, task), (late, _, _, _) = _run(0), _run(1)
    tau_now, tau_late = np.asarray(now.records.tau), np.asarray(late.records.tau)
    assert not np.array_equal(tau_now, tau_late)  # the arms see other outputs
    # The hold at home changes little (measured: 7 µm apart after 20 ms).
    dp = np.abs(np.asarray(now.records.obj_pos) - np.asarray(late.records.obj_pos)).max()
    assert dp < 5e-5 and not bool(late.diverged)
    with pytest.raises(ValueError, match="MJX loop only"):
        c_loop.run_c(scene, ctrl, task, controller.Timing(22, 17, object_lag=1), N_WINDOWS)
    with pytest.raises(ValueError, match="0 or 1"):
        controller.Timing(22, 17, object_lag=2)
