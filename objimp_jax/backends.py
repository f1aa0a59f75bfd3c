"""MJX, imported quietly, and a one-line account of the backends a run uses.

MJX's package init tries its optional Warp backends and, where they are not installed,
prints ``Failed to import warp: No module named 'warp'`` and the same for
``mujoco_warp`` on stdout (``mujoco/mjx/warp/__init__.py``). This module imports MJX once
with exactly those lines held back: any other output of the import still shows (an
installed Warp that fails to load, say), and warnings are left alone. The core imports MJX
from here (``from objimp_jax.backends import mjx``); :func:`describe` names what is in use
for ``objimp -v``.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import re
import sys
from types import ModuleType

# MJX's line for an optional backend that is simply not installed (a missing module).
_NOT_INSTALLED = re.compile(r"^Failed to import (warp|mujoco_warp): No module named '[\w.]+'$")
# Optional MJX backends found missing when MJX was imported here.
not_installed: list[str] = []


def import_quietly(name: str) -> ModuleType:
    """Import module ``name`` with MJX's lines about optional backends that are not
    installed held back (and recorded in :data:`not_installed`); every other line it
    prints is printed as before."""
    if name in sys.modules:  # imported before (by a test, say): nothing to hold back
        return sys.modules[name]
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            return importlib.import_module(name)
    finally:
        for line in buf.getvalue().splitlines():
            m = _NOT_INSTALLED.match(line)
            if m:
                not_installed.append(m.group(1))
            else:
                print(line)


def _import_mjx() -> ModuleType | None:
    try:
        return import_quietly("mujoco.mjx")
    except ImportError:  # pragma: no cover - a broken install
        return None


mjx = _import_mjx()


def describe() -> str:
    """The backends in use, in one line: JAX's platform and devices, MJX's implementation
    (and the optional ones not installed) and MuJoCo's version."""
    import importlib.metadata

    import jax
    import mujoco

    devices = jax.local_devices()
    kinds = sorted({getattr(d, "device_kind", d.platform) for d in devices})
    impl = "not installed"
    if mjx is not None:
        impl = mjx.put_model(mujoco.MjModel.from_xml_string("<mujoco/>")).impl.name.lower()
    try:
        mjx_version = importlib.metadata.version("mujoco-mjx")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - MJX inside mujoco
        mjx_version = mujoco.__version__
    missing = f" (optional backends not installed: {', '.join(not_installed)})" if not_installed else ""
    return (
        f"JAX {jax.__version__} on {jax.default_backend()} ({len(devices)} device(s): {', '.join(kinds)}), "
        f"float64 {'on' if jax.config.jax_enable_x64 else 'off'}; MJX {mjx_version} with its {impl} "
        f"implementation{missing}; MuJoCo {mujoco.__version__}"
    )


def cpu_model() -> str:
    """The host CPU's model name (``/proc/cpuinfo``; else what :mod:`platform` knows)."""
    import pathlib
    import platform

    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions() -> dict[str, str]:
    """Python's version and those of the packages a result depends on (the CUDA plugin's
    where one is installed): what every committed result records."""
    import importlib.metadata
    import platform

    out = {"python": platform.python_version()}
    for pkg in ("jax", "jaxlib", "mujoco", "mujoco-core", "mujoco-mjx", "numpy", "objimp-jax"):
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    for plugin in ("jax-cuda13-plugin", "jax-cuda12-plugin"):
        try:
            out[plugin] = importlib.metadata.version(plugin)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out
