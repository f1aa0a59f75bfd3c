"""Test settings shared by every test module.

* XLA's concurrency-optimised CPU scheduler can stall batched MJX on small CPUs; it is
  switched off before JAX starts.
* float64 is enabled so that gradient and golden-value checks can run in double
  precision; float32 paths are exercised explicitly with float32 inputs.
"""

import os

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_enable_concurrency_optimized_scheduler=false")

import jax

jax.config.update("jax_enable_x64", True)
