"""Test settings shared by every test module.

* Compiled programs go to a cache folder of this session (``OBJIMP_CACHE_DIR``, a temporary
  folder removed at the end), unless the caller set ``OBJIMP_CACHE_DIR`` or ``OBJIMP_CACHE``:
  the tests never read a user's cache, and the command-line runs of subprocess tests find
  the programs the session compiled (:mod:`objimp_jax.programs`).
* XLA compiles with cheap settings (:data:`FAST_XLA_FLAGS`, from
  :data:`objimp_jax.programs.FAST_COMPILER_OPTIONS`: no backend optimisation, no
  expensive LLVM passes, XLA's older CPU emitters, which compile an MJX rollout in three
  quarters of the time), as ``objimp tune``'s ``compile = "fast"`` does: the tests' runs
  are short, their compiles are not (programs of MJCF arm models keep XLA's default
  level: :data:`objimp_jax.xla_options.COMPILER_OPTIONS`). The golden values of ``tests/golden.json`` were
  measured with them, and their tolerances cover the difference from XLA's defaults
  (``tests/README.md``). ``OBJIMP_TEST_XLA=default`` compiles with XLA's defaults instead.
* JAX is configured as the command line configures it (:func:`objimp_jax.runtime.configure_jax`:
  XLA's concurrency-optimised CPU scheduler off, x64 available, full-precision float32
  matrix products), so that a test calling ``cli.main`` changes no global setting (and no
  compiled program's cache key) for the tests after it.
* float64 is on so that gradient and golden-value checks run in double precision;
  float32 paths are exercised explicitly (``objimp_jax.runtime.precision``).
"""

import importlib.util
import os
import shutil
import tempfile

import pytest

if importlib.util.find_spec("objimp_jax.experiments") is None:  # pragma: no cover - a broken setup
    pytest.exit(
        "objimp_jax is imported from the source folder without its subpackages (experiments/, tuning/, ... map "
        "into it only when installed): install with `pip install -e '.[test]'`, or run `python -P -m pytest`",
        returncode=4,
    )

from objimp_jax.programs import FAST_COMPILER_OPTIONS, xla_flags  # imports no JAX

FAST_XLA_FLAGS = xla_flags(FAST_COMPILER_OPTIONS)

_SESSION_CACHE = None
if not os.environ.get("OBJIMP_CACHE_DIR") and not os.environ.get("OBJIMP_CACHE"):
    _SESSION_CACHE = tempfile.mkdtemp(prefix="objimp-test-cache-")
    os.environ["OBJIMP_CACHE_DIR"] = _SESSION_CACHE
if os.environ.get("OBJIMP_TEST_XLA", "fast") == "fast" and "xla_backend_optimization_level" not in os.environ.get(
    "XLA_FLAGS", ""
):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + FAST_XLA_FLAGS).strip()

from objimp_jax.runtime import configure_jax  # noqa: E402  (after the environment above)

configure_jax()


@pytest.fixture(scope="module")
def _x64():
    """float64 on for a whole module, and as it was after it (a float32 run of the command
    line turns x64 off for the process: ``objimp_jax.cli``)."""
    import jax

    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", previous)


def pytest_collection_modifyitems(config, items):
    """A test without an ``xdist_group`` joins its file's (``--dist loadgroup``): a module's
    fixtures (a compiled program, a benchmark run) are then computed on one worker, not
    once on each."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


def pytest_unconfigure(config):
    if _SESSION_CACHE is not None:
        shutil.rmtree(_SESSION_CACHE, ignore_errors=True)
