"""The object board's latency (``Timing.object_lag``): the arms act on the object output
of the ticks before their window, one arm window late; the C engine refuses it."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shared

from objimp_jax import c_loop, controller, mjx_loop
from objimp_jax.experiments import paper
from objimp_jax.plant import load_scene

# Beside the short figure 4 of tests/shared.py, whose single-world program runs the loop
# without the lag (the README example's): only the lagged program is compiled here.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("dual_bar")]

DTYPE = jnp.float64
N_WINDOWS = 12  # 20 ms of the short figure 4's hold at home: enough object ticks to see the lag


def _lagged():
    exp = shared.experiment("fig4")
    scene = load_scene(exp.scene, coulomb_scale=exp.coulomb_scale)
    timing = controller.Timing(22, 17, object_lag=1)
    ctrl = controller.nominal_controller(scene, paper.make_gains(exp, scene, dtype=DTYPE), timing, DTYPE)
    task = paper.build_task(exp, scene, DTYPE)
    mx, d0 = mjx_loop.mjx_home(scene, DTYPE)
    return jax.jit(mjx_loop.make_mjx_rollout(scene, timing, N_WINDOWS))(mx, d0, ctrl, task), scene, ctrl, task


def test_the_object_lag_delays_what_the_arms_act_on_and_is_mjx_only():
    now = shared.run("fig4", "mjx")["rollout"]
    late, scene, ctrl, task = _lagged()
    assert shared.experiment("fig4").move["t0"] >= N_WINDOWS * 17 * scene.dt  # both hold the bar at home
    tau_now, tau_late = np.asarray(now.records.tau)[:N_WINDOWS], np.asarray(late.records.tau)
    assert not np.array_equal(tau_now, tau_late)  # the arms see other outputs
    # The hold at home changes little (measured: 7 µm apart after 20 ms).
    dp = np.abs(np.asarray(now.records.obj_pos)[:N_WINDOWS] - np.asarray(late.records.obj_pos)).max()
    assert dp < 5e-5 and not bool(late.diverged)
    with pytest.raises(ValueError, match="MJX loop only"):
        c_loop.run_c(scene, ctrl, task, controller.Timing(22, 17, object_lag=1), N_WINDOWS)
    with pytest.raises(ValueError, match="0 or 1"):
        controller.Timing(22, 17, object_lag=2)
