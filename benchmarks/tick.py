"""The controller alone (``controller_tick``): one world's object module and arm module on the
CPU, per jitted call (dispatch included) and inside a ``lax.scan`` of ticks (compute alone),
beside the paper's periods."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import controller, plant
from objimp_jax.backends import cpu_model
from objimp_jax.bench.common import Setup, median, now, time_runs, tree_to
from objimp_jax.plant import sense

PAPER_OBJECT_PERIOD_S = 2.2e-3
PAPER_ARM_PERIOD_S = 1.7e-3


class TickBench:
    """One world's object and arm module on the CPU: per jitted call (dispatch included)
    and inside a ``lax.scan`` of ticks (compute alone)."""

    def __init__(self, setup: Setup, n_calls: int, n_scan: int, repeats: int, cpu: Any):
        self.setup, self.n_calls, self.n_scan, self.repeats, self.cpu = setup, n_calls, n_scan, repeats, cpu

    def prepare(self) -> None:
        setup, cpu, n_scan = self.setup, self.cpu, self.n_scan
        with jax.default_device(cpu):
            ctrl, task = tree_to(setup.ctrl, cpu), tree_to(setup.task, cpu)
            d = plant.home_data(setup.scene)
            s = sense(setup.scene, *(jnp.asarray(x, setup.dtype) for x in (d.qpos, d.qvel, d.sensordata)))
            cs = jax.jit(controller.prime)(ctrl, task, s)  # eager, it would compile op by op
            t0 = jnp.zeros((), setup.dtype)
            self.obj_args, self.arm_args = (ctrl, task, cs, s, t0), (ctrl, cs, s)
            # Plain jitted calls (what a user calling the controller from Python gets); they
            # share their compilation with c_loop.run_c's.
            self.obj_j, self.arm_j = jax.jit(controller.object_tick), jax.jit(controller.arm_tick)
            t = now()
            jax.block_until_ready(self.obj_j(*self.obj_args))
            jax.block_until_ready(self.arm_j(*self.arm_args))
            self.call_compile_s = now() - t

            # Every tick of the scan reads slightly different joint angles, so that nothing
            # of the module can be hoisted out of the loop.
            self.k = k = s.q.shape[0]
            dq = jnp.asarray(1e-6 * np.sin(np.arange(n_scan * k * 6)).reshape(n_scan, k, 6), setup.dtype)
            ts = jnp.asarray(np.arange(n_scan) * setup.timing.object_every * setup.scene.dt, setup.dtype)

            def obj_scan(ctrl, task, cs, s, dq, ts):
                def body(c, x):
                    e, t = x
                    return controller.object_tick(ctrl, task, c, s.replace(q=s.q + e), t), None

                return jax.lax.scan(body, cs, (dq, ts))[0]

            def arm_scan(ctrl, cs, s, dq):
                def body(c, e):
                    return controller.arm_tick(ctrl, c, s.replace(q=s.q + e)), None

                return jax.lax.scan(body, cs, dq)[0]

            self.obj_scan_args, self.arm_scan_args = (ctrl, task, cs, s, dq, ts), (ctrl, cs, s, dq)
            self.obj_scan = jax.jit(obj_scan).lower(*self.obj_scan_args).compile()
            self.arm_scan = jax.jit(arm_scan).lower(*self.arm_scan_args).compile()

    def measure(self) -> dict[str, Any]:
        with jax.default_device(self.cpu):  # as in prepare: the jit caches are keyed on it
            return self._measure()

    def _measure(self) -> dict[str, Any]:
        def per_call(f, args):
            jax.block_until_ready(f(*args))
            ts = []
            for _ in range(self.n_calls):
                t = now()
                jax.block_until_ready(f(*args))
                ts.append(now() - t)
            return median(ts)

        obj_call, arm_call = per_call(self.obj_j, self.obj_args), per_call(self.arm_j, self.arm_args)
        o_runs, _ = time_runs(self.obj_scan, self.obj_scan_args, self.repeats)
        a_runs, _ = time_runs(self.arm_scan, self.arm_scan_args, self.repeats)
        obj_s, arm_s = median(o_runs) / self.n_scan, median(a_runs) / self.n_scan
        return {
            "device": cpu_model(),
            "object_module_us": obj_s * 1e6,
            "arm_module_us": arm_s * 1e6,
            "arm_module_per_arm_us": arm_s * 1e6 / self.k,
            "object_module_call_us": obj_call * 1e6,
            "arm_module_call_us": arm_call * 1e6,
            "call_compile_s": self.call_compile_s,
            "scan_ticks": self.n_scan,
            "paper_object_period_us": PAPER_OBJECT_PERIOD_S * 1e6,
            "paper_arm_period_us": PAPER_ARM_PERIOD_S * 1e6,
            "n_arms": self.k,
            "note": "module_us: inside a lax.scan of ticks (compute, all arms for the arm module);"
            " module_call_us: one jitted call from Python, dispatch included",
        }
