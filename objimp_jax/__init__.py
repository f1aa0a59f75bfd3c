"""objimp-jax: object-impedance coordination of several robot arms, in JAX and MJX.

Modules: ``se3`` (frames), ``grasp`` (grasp types and maps), ``objects`` (object
dynamics), ``params`` (gains), ``law`` (object and arm modules), ``arm`` (the controller's
PUMA 560 model), ``commands``/``tasks`` (what the object is told to do), ``plant`` (MuJoCo
scenes and sensing), ``rollout`` (the closed loop), ``metrics`` (the paper's bounds),
``cli``. Importing the package imports no JAX, so the CLI can configure it first.
"""

__version__ = "0.1.0"
