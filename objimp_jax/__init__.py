"""objimp-jax: object-impedance coordination of several robot arms, in JAX and MJX.

Layers, imported one way (a test enforces it): the core (``objimp_jax.*``: the law, the
arm models, scenes, the closed loop, the batched engine), the experiments
(``objimp_jax.experiments``), the jobs (``objimp_jax.tuning``, ``objimp_jax.bench``) and
the interfaces (``api``, whose names are attributes of this package, and ``cli``, the
``objimp`` command). README's "Architecture" names every module's job.

Importing the package imports no JAX, so :func:`configure_jax` can set JAX up first; the
API's other names import on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# The API's names, attributes of this package (the API's __all__), each imported on first access.
API_NAMES = (
    "configure_jax",
    "experiment",
    "experiment_names",
    "load_gains",
    "load_scene",
    "make_gains",
    "paper_metrics",
    "render_run",
    "run",
    "run_batch",
)
_LAZY = {n: "objimp_jax.runtime" if n == "configure_jax" else "objimp_jax.api" for n in API_NAMES}

__all__ = ["__version__", *API_NAMES]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'objimp_jax' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
