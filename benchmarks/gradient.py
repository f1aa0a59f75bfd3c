"""The gradient of a tuning objective (``gradient``, ``gradient_reverse``): value and gradient with
respect to the log-scales of four gains through a short batched rollout, in forward mode
(``jax.jvp`` per gain) or reverse mode (``jax.value_and_grad``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from objimp_jax import metrics, mjx_loop
from objimp_jax.bench.common import Setup, median, memory_analysis, time_runs, world_scales
from objimp_jax.bench.mjx import Compiler

GRAD_GAINS = ("kp", "kv", "int_kp", "int_ki")


def objective(setup: Setup, n_windows: int) -> Callable:
    """``(theta, mx, d0, ctrl, task, scales) -> J``: mean over worlds and arm ticks of the squared
    position error and internal force, over the paper's bounds; ``theta`` (4,) are the
    log-scales of ``GRAD_GAINS``."""
    run = mjx_loop.make_mjx_rollout(setup.scene, setup.timing, n_windows)

    def one(theta, mx, d0, ctrl, task, s):
        g = ctrl.gains
        e = jnp.exp(theta)
        g = g.replace(kp=g.kp * s * e[0], kv=g.kv * s * e[1], int_kp=g.int_kp * e[2], int_ki=g.int_ki * e[3])
        rec = run(mx, d0, ctrl.replace(gains=g), task).records
        pos = (rec.obj_pos - rec.obj_pos_cmd) / metrics.POS_ERR_BOUND
        f_int = jax.vmap(metrics.internal_wrenches)(rec.grasp_pos_w, rec.grasp_wrench_w, rec.obj_pos)
        return jnp.mean(pos**2) + jnp.mean((f_int[..., :3] / metrics.INT_FORCE_BOUND) ** 2)

    def batched(theta, mx, d0, ctrl, task, s):
        return jnp.mean(jax.vmap(one, in_axes=(None, None, None, None, None, 0))(theta, mx, d0, ctrl, task, s))

    return batched


def value_and_jacfwd(f: Callable) -> Callable:
    """``(theta, *rest) -> (f, df/dtheta)`` in forward mode: one ``jax.jvp`` per parameter,
    vmapped; the primal is computed once."""

    def vg(theta, *rest):
        basis = jnp.eye(theta.shape[0], dtype=theta.dtype)
        val, tangents = jax.vmap(lambda v: jax.jvp(lambda th: f(th, *rest), (theta,), (v,)), out_axes=(None, 0))(basis)
        return val, tangents

    return vg


class GradientBench:
    """Value and gradient of the tuning objective through a short batched rollout."""

    def __init__(self, setup: Setup, compiler: Compiler, batch: int, n_windows: int, mode: str):
        self.setup, self.batch, self.n_windows, self.mode = setup, batch, n_windows, mode
        f = objective(setup, n_windows)
        vg = value_and_jacfwd(f) if mode == "forward" else jax.value_and_grad(f)
        theta = jnp.zeros(len(GRAD_GAINS), setup.dtype)
        args = (theta, setup.mx, setup.d0, setup.ctrl, setup.task, world_scales(batch, setup.dtype))
        self.prog = compiler.add(f"gradient ({mode}) batch {batch}", vg, args, batch=batch, n_windows=n_windows)

    def measure(self, repeats: int, per_batch: list[dict[str, Any]]) -> dict[str, Any]:
        p = self.prog
        runs, (val, grad) = time_runs(p.compiled, p.args, repeats)
        run_s = median(runs)
        n_steps = self.n_windows * self.setup.timing.arm_every
        out = {
            "mode": self.mode,
            "method": "jax.jvp per gain, vmapped (jacfwd)" if self.mode == "forward" else "jax.value_and_grad",
            "params": [f"log_scale_{g}" for g in GRAD_GAINS],
            "batch": self.batch,
            "physics_steps": n_steps,
            "lower_s": p.lower_s,
            "compile_s": p.compile_s,
            "run_s": run_s,
            "runs_s": runs,
            "per_world_s": run_s / self.batch,
            "objective": float(val),
            "grad": [float(x) for x in np.asarray(grad)],
            "finite": bool(np.all(np.isfinite(np.asarray(grad))) and np.isfinite(float(val))),
            "memory": memory_analysis(p.compiled),
        }
        same = [r for r in per_batch if r["batch"] == self.batch]
        if same:
            fwd_s = self.batch * n_steps / same[0]["env_steps_per_s"]
            out["vs_forward_rollout"] = run_s / fwd_s
            out["vs_forward_note"] = "over a forward rollout of the same batch and horizon, at the per_batch rate"
        p.compiled = None
        return out
