"""Resumable chunks of a batched job: the worlds split into padded chunks of one shape,
each chunk's results written atomically with the world indices and the config's
fingerprint they were run for, the output folder claimed by its config (lock file), the
chunks shared out between the processes of a multi-host run, and a time limit between
chunks.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import pathlib
import shutil
import time
import zipfile
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from objimp_jax import progress
from objimp_jax.errors import ObjimpError
from objimp_jax.outputs import LOCK, write_bytes, write_text


def padded_chunks(n: int, chunk: int) -> list[np.ndarray]:
    """Index arrays of ``chunk`` worlds each; the last is padded by repeating its last index
    (so every chunk has one shape and one compiled executable); padding is dropped later."""
    out = []
    for i0 in range(0, n, chunk):
        idx = np.arange(i0, min(i0 + chunk, n))
        out.append(np.concatenate([idx, np.full(chunk - len(idx), idx[-1])]))
    return out


def prepare_dir(out: pathlib.Path, raw: dict[str, Any], fingerprint: str, force: bool, job: str | None = None) -> None:
    """Claim ``out`` for this config: refuse a different config's chunks unless ``force``.
    The lock file records the fingerprint and the ``job`` (``"sweep"``, ``"montecarlo"``)
    that owns the folder (:func:`objimp_jax.outputs.run_kind` reads it)."""
    lock = out / LOCK
    if lock.exists():
        try:
            old = json.loads(lock.read_text()).get("fingerprint")
        except (OSError, json.JSONDecodeError):
            old = None
        if old != fingerprint:
            if not force:
                raise ObjimpError(
                    f"{out} holds results of a different config (fingerprint {old}, this one {fingerprint}); "
                    "use another --out or pass --force to discard them"
                )
            shutil.rmtree(out / "chunks", ignore_errors=True)
    elif force:
        shutil.rmtree(out / "chunks", ignore_errors=True)
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    doc = {"fingerprint": fingerprint, **({"job": job} if job else {}), "config": raw}
    write_text(lock, json.dumps(doc, indent=2, default=str) + "\n")


def lock_fingerprint(out: pathlib.Path) -> str | None:
    """The fingerprint in ``out``'s lock file (``None`` without one)."""
    try:
        return json.loads((out / LOCK).read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        return None


def process_share(n_chunks: int, index: int | None = None, count: int | None = None) -> list[int]:
    """The chunks this process runs: every ``count``-th from ``index`` (JAX's process index
    and count by default; all chunks in a single-process run). Under JAX's multi-process
    runtime (``jax.distributed.initialize``) the processes of several hosts share one
    output folder on a shared filesystem and each runs its share."""
    index = jax.process_index() if index is None else index
    count = jax.process_count() if count is None else count
    return [c for c in range(n_chunks) if c % count == index]


WAIT_POLL_S = 2.0
# How long a process of a multi-process run waits for a peer's chunk before it gives up
# (``OBJIMP_PEER_TIMEOUT_S`` overrides it); at least 5 times its own slowest chunk.
PEER_TIMEOUT_S = 600.0
WORLDS_KEY = "_worlds"  # each chunk file holds the world indices it was run for
FINGERPRINT_KEY = "_fingerprint"  # ... and the fingerprint of the config it was run for


def load_chunk(path: pathlib.Path, idx: np.ndarray, fingerprint: str | None = None) -> dict[str, np.ndarray] | None:
    """The results in a chunk file if it is whole, holds exactly the worlds ``idx`` and (where
    ``fingerprint`` is given) was run for that config; ``None`` for a damaged, cut-short or
    foreign file (another run's, another chunk size). A chunk is an uncompressed zip
    (``np.savez``) whose members carry a CRC-32, checked as they are read: a flipped byte
    or a cut reads as damaged, not as other numbers."""
    try:  # the file opened here, so that it is closed where numpy's reader fails
        with open(path, "rb") as f, np.load(f) as z:
            res = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):  # CRC, truncation, not an npz
        return None
    worlds = res.pop(WORLDS_KEY, None)
    stamp = res.pop(FINGERPRINT_KEY, None)
    if fingerprint is not None and (stamp is None or str(stamp) != fingerprint):
        return None
    if worlds is None or worlds.shape != idx.shape or not np.array_equal(worlds, idx):
        return None
    if not res or any(np.shape(v)[:1] != (len(idx),) for v in res.values()):
        return None
    return res


def save_chunk(path: pathlib.Path, idx: np.ndarray, res: dict[str, np.ndarray], fingerprint: str | None = None) -> None:
    """Write a chunk's results atomically, with the world indices it holds and the config's
    fingerprint."""
    buf = io.BytesIO()
    stamp = {} if fingerprint is None else {FINGERPRINT_KEY: np.asarray(fingerprint)}
    np.savez(buf, **res, **{WORLDS_KEY: np.asarray(idx)}, **stamp)
    write_bytes(path, buf.getvalue())


class OutOfTime(Exception):
    """A job stopped between chunks at the time limit of :func:`time_limit` (its finished
    chunks are on disk: a rerun resumes)."""


_DEADLINE: list[float] = []  # time.perf_counter() by which no new chunk may be started


@contextlib.contextmanager
def time_limit(deadline: float | None):
    """Inside, :func:`run_chunks` starts no chunk it expects to end after ``deadline`` (a
    ``time.perf_counter()``; the slowest chunk so far is the estimate) and raises
    :class:`OutOfTime` instead; ``None``: no limit."""
    _DEADLINE.append(math.inf if deadline is None else deadline)
    try:
        yield
    finally:
        _DEADLINE.pop()


def run_chunks(
    out: pathlib.Path,
    n: int,
    chunk: int,
    run_chunk: Callable[[np.ndarray], dict[str, np.ndarray]],
    label: str,
    chunks: list[np.ndarray] | None = None,
    share: list[int] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Run (or load) every chunk of ``n`` worlds; returns per-world results (in world
    order) and timings.

    ``chunks`` (default: :func:`padded_chunks`) are index arrays of ``chunk`` worlds, each
    padded by repeating its last index; together they cover every world once (groups of
    worlds that need their own compiled rollout get chunks of their own). A chunk already on
    disk is loaded, not rerun, if it is whole and was run for the config of ``out``'s lock
    file (:func:`load_chunk`); a damaged or foreign one is run again, with a one-line
    warning. A new chunk is written atomically as soon as it is done, so an interrupted run
    continues where it stopped. This process runs the chunks of ``share`` (default
    :func:`process_share`) and waits for the other processes' chunks to appear. Progress:
    one bar (:mod:`objimp_jax.progress`).
    """
    chunks = padded_chunks(n, chunk) if chunks is None else chunks
    mine = set(process_share(len(chunks)) if share is None else share)
    paths = [out / "chunks" / f"chunk_{c:05d}.npz" for c in range(len(chunks))]
    fp = lock_fingerprint(out)
    loaded: dict[int, dict[str, np.ndarray]] = {}
    t_start, ran, reused = time.perf_counter(), 0, 0
    worlds_in = [len(np.unique(idx)) for idx in chunks]
    for c in sorted(mine):  # this process's chunks already on disk first, so the ETA counts only new work
        if paths[c].exists():
            got = load_chunk(paths[c], chunks[c], fp)
            if got is None:
                progress.write(f"{label}: {paths[c].name} is damaged or from another run; running it again")
            else:
                loaded[c], reused = got, reused + 1

    slowest = 0.0
    timeout = float(os.environ.get("OBJIMP_PEER_TIMEOUT_S", PEER_TIMEOUT_S))
    done = sum(worlds_in[c] for c in loaded)
    todo = [c for c in sorted(mine) if c not in loaded] + [c for c in range(len(chunks)) if c not in mine]
    with progress.Bar(n, label, "world", initial=done) as bar:
        for c in todo:
            idx, path = chunks[c], paths[c]
            if c not in mine:  # another process's chunk: wait for it, but not for ever
                t_wait = time.perf_counter()
                while (got := load_chunk(path, idx, fp) if path.exists() else None) is None:
                    if time.perf_counter() - t_wait > max(timeout, 5 * slowest):
                        raise ObjimpError(
                            f"{label}: no complete {path.name} from process {c % max(1, jax.process_count())} after "
                            f"{time.perf_counter() - t_wait:.0f} s: a peer process has stopped; rerun to resume"
                        )
                    time.sleep(WAIT_POLL_S)
                loaded[c] = got
            else:
                t_chunk = time.perf_counter()
                if _DEADLINE and t_chunk + slowest > _DEADLINE[-1]:
                    raise OutOfTime(f"{label}: time limit, {ran} chunks run and {reused} resumed of {len(chunks)}")
                r = run_chunk(idx)
                save_chunk(path, idx, r, fp)
                slowest = max(slowest, time.perf_counter() - t_chunk)
                loaded[c] = r
                ran += 1
            bar.update(worlds_in[c])
    results, order = [], []
    for c, idx in enumerate(chunks):
        n_real = worlds_in[c]
        results.append({k: v[:n_real] for k, v in loaded[c].items()})
        order.append(idx[:n_real])
    where = np.argsort(np.concatenate(order), kind="stable")
    if len(where) != n:
        raise ValueError(f"chunks cover {len(where)} worlds, not {n}")
    merged = {k: np.concatenate([r[k] for r in results])[where] for k in results[0]}
    return merged, {"chunks": len(chunks), "chunks_run": ran, "chunks_reused": reused, "chunk_size": chunk,
                    "wall_s": time.perf_counter() - t_start}  # fmt: skip
