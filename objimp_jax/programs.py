"""Compiled programs paid once: the same run again skips both tracing and XLA.

A closed-loop rollout costs tens of seconds to trace and compile. Two caches, both in the
user's cache folder (``$OBJIMP_CACHE_DIR``, else ``$XDG_CACHE_HOME/objimp-jax``, else
``~/.cache/objimp-jax``; ``OBJIMP_CACHE=off`` turns both off):

* ``programs/``: the traced program, serialised with ``jax.export`` (StableHLO), keyed by
  everything that shapes it: the argument structure (with the MJX model's static fields,
  so the scene), the arguments' shapes and dtypes, what the caller adds (experiment, horizon,
  solver ...), JAX's settings that change tracing, the versions of JAX, MuJoCo and MJX, and
  a hash of this package's own source and scene files. A changed config, scene, version or
  line of code gives another key, never a stale program. A file holds the output structure
  as JSON data (:func:`objimp_jax._pytree.describe`; nothing in it is executed on reading)
  beside the export; one that does not match its program is refused and traced again.
* ``xla/``: JAX's persistent compilation cache, which skips XLA's compile of a program it
  has seen (keyed by JAX on the program and the device).

Both hold code that runs as the user: a folder that another user owns or may write to is
not used (the cache is off, with a warning; :func:`unsafe_reason`).

One request of a key makes its program at a time: a lock per key (``locks/``,
:class:`KeyLock`) makes a second request, in another process (jobs started side by side, a
test worker beside another) or thread, wait for the first and read both caches.

A program is also kept for the rest of the process: a second request for the same key (a
job run again from Python, the next command of a script, a test) calls the executable it
already has (``source`` ``"memory"``) instead of reading both caches again (reading a
gradient program's XLA executable back costs seconds); :func:`forget` drops them.

:func:`compile_program` returns a :class:`Program` that says where it came from
(``source`` is ``"traced"``, ``"cache"`` or ``"memory"``). Programs whose inputs are spread
over several devices are traced each time (the XLA cache still applies).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import json
import os
import pathlib
import sys
import time
import warnings
import weakref
from collections.abc import Callable
from typing import Any

from objimp_jax import outputs

OFF_VALUES = ("0", "off", "false", "no")
# XLA options of a cheap compile, for short runs: no backend optimisation, no expensive LLVM
# passes, XLA's older CPU emitters (faster to compile, slower to run: tests/README.md).
# ``objimp tune``'s ``compile = "fast"``, ``objimp bench --quick`` and the tests' XLA_FLAGS
# (:func:`xla_flags`) use them;
# programs of MJCF arm models keep the options they need (objimp_jax.xla_options).
FAST_COMPILER_OPTIONS: dict[str, Any] = {
    "xla_backend_optimization_level": 0,
    "xla_llvm_disable_expensive_passes": True,
    "xla_cpu_use_fusion_emitters": False,
}
# Subpackages whose source (and scene files) key the programs.
SOURCE_PACKAGES = ("objimp_jax", "objimp_jax.scenes", "objimp_jax.experiments", "objimp_jax.tuning")


def xla_flags(options: dict[str, Any]) -> str:
    """XLA compiler ``options`` as ``XLA_FLAGS`` command-line flags."""
    return " ".join(f"--{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in options.items())


def beyond_xla_flags(options: dict[str, Any] | None) -> dict[str, Any] | None:
    """``options`` without those that ``XLA_FLAGS`` already sets to the same value (they
    change nothing: a program compiled with them is the one compiled without), ``None`` where
    none is left: so that both requests get one key."""
    if not options:
        return None
    env = {}
    for tok in os.environ.get("XLA_FLAGS", "").split():
        k, _, v = tok.removeprefix("--").partition("=")
        env[k] = v
    left = {k: v for k, v in options.items() if env.get(k) != xla_flags({k: v}).partition("=")[2]}
    return left or None


def cache_dir() -> pathlib.Path | None:
    """The cache folder, or ``None`` where ``OBJIMP_CACHE`` turns caching off or where the
    folder is not safe to run programs from (:func:`unsafe_reason`: then with a warning)."""
    if os.environ.get("OBJIMP_CACHE", "").strip().lower() in OFF_VALUES:
        return None
    if os.environ.get("OBJIMP_CACHE_DIR"):
        d = pathlib.Path(os.environ["OBJIMP_CACHE_DIR"]).expanduser()
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        d = pathlib.Path(base) / "objimp-jax"
    why = unsafe_reason(d)
    if why is not None:
        _warn_once(f"program cache off: {why}")
        return None
    return d


def unsafe_reason(d: pathlib.Path) -> str | None:
    """Why the cache folder ``d`` must not be used, or ``None``: the cached programs and XLA
    executables run as the user, so the folder and its ``programs/`` and ``xla/`` folders
    must belong to the user and be writable by no one else (a folder not made yet is fine)."""
    if not hasattr(os, "getuid"):  # pragma: no cover - no POSIX ownership to check
        return None
    for f in (d, d / "programs", d / "xla"):
        try:
            st = f.stat()
        except FileNotFoundError:
            continue
        if st.st_uid != os.getuid():
            return f"{f} belongs to another user"
        if st.st_mode & 0o022:
            return f"{f} is writable by other users (chmod go-w it, or set OBJIMP_CACHE_DIR)"
    return None


@functools.cache
def _warn_once(message: str) -> None:
    warnings.warn(message, stacklevel=3)


def enable_xla_cache() -> pathlib.Path | None:
    """Point JAX's persistent compilation cache at ``cache_dir()/xla`` (nothing where the
    cache is off); returns that folder. Programs that compile in under a second are not kept."""
    d = cache_dir()
    if d is None:
        return None
    import jax

    jax.config.update("jax_compilation_cache_dir", str(d / "xla"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return d / "xla"


@functools.cache
def source_hash() -> str:
    """A hash of the package's own Python and scene files (what the programs are made of)."""
    h = hashlib.sha256()
    for pkg in SOURCE_PACKAGES:
        spec = importlib.util.find_spec(pkg)
        for root in spec.submodule_search_locations or ():
            for f in sorted(pathlib.Path(root).rglob("*")):
                if f.suffix in (".py", ".xml") and "__pycache__" not in f.parts:
                    h.update(f.relative_to(root).as_posix().encode())
                    h.update(f.read_bytes())
    return h.hexdigest()


def environment() -> dict[str, Any]:
    """What besides the program and its arguments decides what tracing produces."""
    import jax
    import jaxlib
    import mujoco

    try:
        from importlib.metadata import version

        mjx_version = version("mujoco-mjx")
    except Exception:  # pragma: no cover - MJX installed without metadata
        mjx_version = "unknown"
    dev = jax.devices()[0]
    return {
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "mujoco": mujoco.__version__,
        "mujoco_mjx": mjx_version,
        "python": sys.version.split()[0],
        "platform": dev.platform,
        "device_kind": getattr(dev, "device_kind", ""),
        "x64": bool(jax.config.jax_enable_x64),
        "matmul_precision": str(jax.config.jax_default_matmul_precision),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "source": source_hash(),
    }


@dataclasses.dataclass
class Program:
    """A compiled program of pytrees in, pytrees out.

    Attributes:
      name: what it is, for messages.
      source: ``"traced"`` (traced and lowered in this process), ``"cache"`` (read from
        the program cache) or ``"memory"`` (compiled earlier in this process).
      trace_s: s spent tracing (or reading the traced program from the cache).
      compile_s: s spent in XLA's compile (or reading it from JAX's cache).
      executable: XLA's compiled executable (its ``memory_analysis``, for the bench).
    """

    name: str
    source: str
    trace_s: float
    compile_s: float
    _call: Callable[..., Any]
    _out_tree: Any = None
    executable: Any = None

    def __call__(self, *args: Any) -> Any:
        import jax

        if self._out_tree is None:
            return self._call(*args)
        return jax.tree_util.tree_unflatten(self._out_tree, self._call(*jax.tree_util.tree_leaves(args)))

    @property
    def total_s(self) -> float:
        return self.trace_s + self.compile_s

    def record(self) -> dict[str, Any]:
        """Where the program came from and what it cost, for a run's JSON."""
        return {"name": self.name, "source": self.source, "trace_s": self.trace_s, "compile_s": self.compile_s}


# The programs of this process by cache folder and key: (call, output structure, executable).
_IN_PROCESS: dict[tuple[str, str], tuple[Callable[..., Any], Any, Any]] = {}


def forget() -> None:
    """Drop the programs this process holds: the next request reads the caches again, as a
    new process would."""
    _IN_PROCESS.clear()


def _spread_over_devices(leaves: list[Any]) -> bool:
    for x in leaves:
        sharding = getattr(x, "sharding", None)
        if sharding is not None and len(getattr(sharding, "device_set", ())) > 1:
            return True
    return False


def structure_bytes(tree: Any) -> bytes:
    """A canonical byte form of a pytree structure (a ``PyTreeDef``), static fields
    included (numpy arrays by dtype, shape and content), for hashing into keys."""
    import numpy as np

    def enc(x: Any) -> bytes:
        if isinstance(x, np.ndarray | np.generic):
            a = np.ascontiguousarray(x)
            return b"A" + f"{a.dtype.str}{a.shape}".encode() + a.tobytes()
        if hasattr(x, "array") and isinstance(x.array, np.ndarray):  # MJX's hashable array wrapper
            return enc(x.array)
        if isinstance(x, tuple | list):
            return b"(" + b",".join(enc(v) for v in x) + b")"
        if isinstance(x, dict):
            return b"{" + b",".join(enc(k) + b":" + enc(v) for k, v in x.items()) + b"}"
        return f"{type(x).__module__}.{type(x).__qualname__}:{x!r}".encode()

    def walk(t: Any) -> bytes:
        node = t.node_data()
        if node is None:
            return b"*"
        typ, aux = node
        children = b"".join(walk(c) for c in t.children())
        return f"<{typ.__module__}.{typ.__qualname__}".encode() + enc(aux) + b"[" + children + b"]>"

    return walk(tree)


def program_key(name: str, in_tree: Any, leaves: list[Any], key_parts: dict[str, Any], options: Any) -> str:
    """The cache key of a program (see the module docstring)."""
    import numpy as np

    h = hashlib.sha256()
    h.update(name.encode())
    h.update(structure_bytes(in_tree))
    avals = [(tuple(np.shape(x)), str(getattr(x, "dtype", type(x).__name__))) for x in leaves]
    h.update(json.dumps([avals, key_parts, environment(), options], sort_keys=True, default=str).encode())
    return h.hexdigest()[:32]


def compile_program(
    name: str,
    fn: Callable[..., Any],
    args: tuple[Any, ...],
    key_parts: dict[str, Any] | None = None,
    compiler_options: dict[str, Any] | None = None,
) -> Program:
    """Trace and compile ``fn`` for ``args`` (pytrees of arrays), or read it from the caches.

    Args:
      name: a short name of the program (part of its key and of its file name).
      fn: a pure function of ``*args`` (``jax.jit``-able; a jitted one is fine).
      args: example arguments; the program accepts any arguments of the same structure,
        shapes and dtypes.
      key_parts: JSON-able facts the program depends on beyond its arguments' structure and
        shapes (the experiment, horizon, solver ...).
      compiler_options: XLA options of ``Lowered.compile`` (with those an MJCF arm model
        needs where ``args`` hold one: :data:`objimp_jax.xla_options.COMPILER_OPTIONS`).
    """
    return lower_program(name, fn, args, key_parts, compiler_options).compile()


@dataclasses.dataclass
class Lowered:
    """A program traced (or read from the cache) and not compiled yet: :meth:`compile` gives
    the :class:`Program`. Tracing holds Python; XLA's compile does not, so a caller may
    compile on a thread while it traces the next program (the bench does)."""

    name: str
    source: str
    trace_s: float
    _compile: Callable[[], tuple[Callable[..., Any], Any, Any]] | None  # () -> (call, out_tree, executable)
    _done: Program | None = None

    def compile(self) -> Program:
        if self._done is None:
            t = time.perf_counter()
            call, out_tree, exe = self._compile()
            self._done = Program(self.name, self.source, self.trace_s, time.perf_counter() - t, call, out_tree, exe)
        return self._done


def lower_program(
    name: str,
    fn: Callable[..., Any],
    args: tuple[Any, ...],
    key_parts: dict[str, Any] | None = None,
    compiler_options: dict[str, Any] | None = None,
) -> Lowered:
    """The first half of :func:`compile_program` (same arguments): the key, the cache's
    traced program or a new trace, without XLA's compile."""
    import jax
    import numpy as np

    from objimp_jax import xla_options

    compiler_options = beyond_xla_flags(xla_options.compiler_options(args, compiler_options))
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    root = cache_dir()
    if root is None or _spread_over_devices(leaves):
        t0 = time.perf_counter()
        lowered = jax.jit(fn).lower(*args)

        def compile_traced():
            exe = _xla_compile(lowered, compiler_options)
            return exe, None, exe

        return Lowered(name, "traced", time.perf_counter() - t0, compile_traced)

    # Arrays of a dtype JAX does not use in this mode (int64 with x64 off: a host index table,
    # or a device array made while x64 was on, such as a cached scene's) are passed as the
    # dtype the program was exported for.
    canon = [jax.dtypes.canonicalize_dtype(x.dtype if hasattr(x, "dtype") else np.asarray(x).dtype) for x in leaves]
    key = program_key(name, in_tree, leaves, key_parts or {}, compiler_options)
    path = root / "programs" / f"{name}-{key}.jaxexport"
    held = _IN_PROCESS.get((str(root), key))
    if held is None:
        lock = KeyLock(root / "locks" / f"{name}-{key}")
        held = _IN_PROCESS.get((str(root), key))  # made by another thread while this one waited
        if held is not None:
            lock.release()
    if held is not None:
        return Lowered(name, "memory", 0.0, None, Program(name, "memory", 0.0, 0.0, *held))
    t0 = time.perf_counter()
    try:
        exported = out_tree = None
        if path.exists():
            try:
                exported, out_tree = _read_entry(path.read_bytes(), canon, leaves)
            except Exception as e:  # a damaged, foreign or mismatched file: trace again and replace it
                warnings.warn(f"program cache: {path.name} refused ({e}); tracing again", stacklevel=2)
                exported = out_tree = None
        source = "cache" if exported is not None else "traced"
        if exported is None:
            trees: dict[str, Any] = {}

            def flat(*xs):
                out = fn(*jax.tree_util.tree_unflatten(in_tree, list(xs)))
                out_leaves, trees["out"] = jax.tree_util.tree_flatten(out)
                return out_leaves

            avals = [jax.ShapeDtypeStruct(np.shape(x), c) for x, c in zip(leaves, canon, strict=True)]
            exported = jax.export.export(jax.jit(flat))(*avals)
            out_tree = trees["out"]
            outputs.write_bytes(path, _entry(exported, out_tree))
    except BaseException:
        lock.release()
        raise

    def compile_exported():
        try:
            exe = _xla_compile(jax.jit(exported.call).lower(*call_args(leaves, canon)), compiler_options)

            def call(*xs: Any) -> Any:
                return exe(*call_args(list(xs), canon))

            _IN_PROCESS[(str(root), key)] = (call, out_tree, exe)
        finally:
            lock.release()  # XLA's executable is in the cache now: a waiting request reads it
        return call, out_tree, exe

    return Lowered(name, source, time.perf_counter() - t0, compile_exported)


def _xla_compile(lowered: Any, options: dict[str, Any] | None) -> Any:
    """XLA's compile of a ``jax.stages.Lowered``, with ``options`` where there are any."""
    return lowered.compile(options) if options else lowered.compile()


# How long a request waits for another one (another process, or thread) making the same
# program before it makes the program itself.
LOCK_WAIT_S = 900.0


class KeyLock:
    """An exclusive lock on one program key (``flock`` of a file in the cache's ``locks/``),
    taken before the caches are read and released once the program is compiled: a second
    request of the same program, in this process or another (a test worker, a job started
    beside another), waits for the first and then reads both caches instead of tracing and
    compiling it again. Past :data:`LOCK_WAIT_S`, or where files cannot be locked, it goes
    on unlocked. Released by :meth:`release`, else when collected or at exit."""

    def __init__(self, path: pathlib.Path):
        self._release: Callable[[], Any] = lambda: None
        try:
            import fcntl

            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except (ImportError, OSError):  # pragma: no cover - no POSIX locks here
            return
        t0 = time.perf_counter()
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.perf_counter() - t0 > LOCK_WAIT_S:
                    os.close(fd)
                    return
                time.sleep(0.05)
            except OSError:  # pragma: no cover - a file system without locks
                os.close(fd)
                return
        self._release = weakref.finalize(self, os.close, fd)  # closing the file releases the lock

    def release(self) -> None:
        self._release()


MAGIC = b"objimp-program-1\n"


def _entry(exported: Any, out_tree: Any) -> bytes:
    """A cache file: :data:`MAGIC`, the length of the output structure's JSON description
    (``_pytree.describe``, 8 bytes), that description, the serialised export."""
    from objimp_jax._pytree import describe, rebuild

    spec = json.dumps(describe(out_tree)).encode()
    if rebuild(json.loads(spec)) != out_tree:
        raise TypeError("the program's output structure does not survive its description")
    return MAGIC + len(spec).to_bytes(8, "little") + spec + exported.serialize()


def _read_entry(blob: bytes, canon: list[Any], leaves: list[Any]) -> tuple[Any, Any]:
    """The export and output structure of a cache file, checked against the arguments'
    shapes and dtypes and against the export's own outputs; ValueError where they differ.
    Nothing in the file is executed on reading: the structure is data (no pickle), the
    program StableHLO."""
    import jax
    import numpy as np

    from objimp_jax._pytree import rebuild

    if not blob.startswith(MAGIC):
        raise ValueError("not a program file of this version")
    blob = blob[len(MAGIC) :]
    n = int.from_bytes(blob[:8], "little")
    out_tree = rebuild(json.loads(blob[8 : 8 + n].decode()))
    exported = jax.export.deserialize(bytearray(blob[8 + n :]))
    want = [(tuple(np.shape(x)), np.dtype(c)) for x, c in zip(leaves, canon, strict=True)]
    have = [(tuple(a.shape), np.dtype(a.dtype)) for a in exported.in_avals]
    if have != want:
        raise ValueError("its arguments' shapes or dtypes differ from the call's")
    if out_tree.num_leaves != len(exported.out_avals):
        n_out = len(exported.out_avals)
        raise ValueError(f"its output structure has {out_tree.num_leaves} leaves, the program {n_out}")
    return exported, out_tree


def call_args(leaves: list[Any], canon: list[Any]) -> list[Any]:
    """``leaves`` with arrays cast to the program's dtypes ``canon``."""
    import numpy as np

    out = []
    for x, c in zip(leaves, canon, strict=True):
        if isinstance(x, np.ndarray | np.generic) and x.dtype != c:
            x = np.asarray(x, c)
        elif hasattr(x, "astype") and getattr(x, "dtype", c) != c:  # a device array made with x64 on
            x = x.astype(c)
        out.append(x)
    return out
