"""Closed-loop throughput of the object-impedance law around MJX, against the MuJoCo C engine
(``objimp bench``; results and their reading in ``BENCHMARKS.md``).

Everything runs the figure-4 experiment (scene ``dual_bar``: two PUMA 560 arms holding a
bar, the paper's gains and descent) with the **full law in the loop**: the object module
every 22 physics steps, the arm modules every 17, physics at 0.1 ms. One env-step is one
physics step of one world.

Sections (each one a key of the JSON document):

* ``per_batch``: batched MJX rollouts, ``jax.vmap`` over worlds (each world with its own
  stiffness and damping, scaled by 0.9 ... 1.1) under one ``jax.jit``. Tracing
  (``lower``) and XLA compilation (``compile``) are timed apart from the runs; each run ends
  in ``jax.block_until_ready``; the median of ``repeats`` runs after one warm-up run.
  ``env_steps_per_s = batch * physics steps / run time``. Each world returns its figure-4
  metrics (peak position error, peak internal force) and its divergence flag, as a gain
  sweep would; the controller's priming before t = 0 is not counted as steps.
* ``c_engine``: the same closed loop on the MuJoCo C engine, ``mujoco.batch.Batch`` stepping
  the worlds between controller ticks on one thread and on all host threads, the law
  evaluated for all worlds at once by the same JAX code, jitted on the CPU; and the
  library's reference loop ``c_loop.run_c`` (one world, JAX calls at every tick), as its
  marginal cost per step.
* ``controller_tick``: one world's object module and arm module on the CPU, per call of the
  jitted function (dispatch included) and inside a ``lax.scan`` of many ticks (compute
  alone), beside the paper's periods of 2.2 ms and 1.7 ms.
* ``memory``: XLA's account of each batched program (arguments, outputs, temporaries), per
  world; the device's memory limit and peak use; the largest batch that fits.
* ``gradient``: the value and gradient of a tuning objective (mean squared position error
  and internal force, over the paper's bounds) with respect to the log-scales of four gains,
  through a short batched rollout: forward mode (``jax.jvp``, one tangent per gain) and,
  where asked, reverse mode (``jax.value_and_grad``).
* ``profile``: at one batch, the physics alone (torques held constant, no law, sensors
  computed) with the speed settings, MJX's default solver and four line-search steps, the
  physics without sensors, and the law alone, to say which part of a closed-loop step
  takes the time.
* ``fig4``: the whole figure-4 run at the bench's settings on this device, with its metrics.

``solver_check`` (``--solver-check``) instead compares the figure-4 metrics of MJX's default
solver with those of the speed settings (and of a control: the default solver with the
gains changed by one part in a million), in float64 and float32.

Modules, one a section (each reads on its own):

* :mod:`objimp_jax.bench.common`: the figure-4 setup, the speed solver settings, and the tools
  every section shares (timing, XLA's memory account, versions, device names, logging).
* :mod:`objimp_jax.bench.mjx`: ``per_batch`` and ``scaling``, and the :class:`Compiler` that
  traces and compiles every batched program.
* :mod:`objimp_jax.bench.c_engine`: ``c_engine``.
* :mod:`objimp_jax.bench.tick`: ``controller_tick``.
* :mod:`objimp_jax.bench.memory`: ``memory``.
* :mod:`objimp_jax.bench.gradient`: ``gradient`` and ``gradient_reverse``.
* :mod:`objimp_jax.bench.profile`: ``profile``.
* :mod:`objimp_jax.bench.solver_check`: ``fig4`` and ``--solver-check``.
* :mod:`objimp_jax.bench.report`: the JSON document, the targets and the printed table.
* :mod:`objimp_jax.bench.run`: the run (``run``) and ``main_from_args``, what ``objimp bench`` calls.
"""
