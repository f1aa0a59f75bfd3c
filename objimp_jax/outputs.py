"""Output files and folders: written atomically, with the usual permissions, and checked
before a run starts.

Atomic writes go through a temporary file beside the target, renamed onto it when
complete. The temporary file is created with ``os.open(..., 0o666)``, so the kernel applies
the user's umask exactly as it does for ``open()`` (``tempfile.mkstemp`` would make it
0600, and the rename would keep that mode).

Every command checks its output paths with :func:`check_output_dir` or
:func:`check_output_file` before anything is simulated: a file where a folder is wanted
(or the reverse), a place that cannot be written, or a folder that holds another kind of
run is one :class:`~objimp_jax.errors.ObjimpError`, and nothing is created or changed.
"""

from __future__ import annotations

import contextlib
import json
import os
import pathlib
import secrets
import shutil
import tempfile
from collections.abc import Iterator, Sequence

from objimp_jax.errors import ObjimpError

# The lock file of a resumable run (sweep, Monte Carlo): its config's fingerprint and job.
LOCK = "config.lock.json"
# What each command leaves in its output folder, by which a folder of another run is
# recognised (the first match wins: a replay folder holds reproduce's files too).
RUN_FILES: dict[str, tuple[str, ...]] = {
    "replay": ("replay.json",),
    "reproduce": ("metrics.json", "trajectory.npz"),
    "sweep": ("sweep.json",),
    "montecarlo": ("summary.json",),
    "tune": ("tuned_gains.toml",),
    "compare": ("compare.json",),
    "gradient-check": ("gradient_check.json",),
    "baselines": ("cells",),
}


def _temporary_beside(path: pathlib.Path) -> tuple[int, pathlib.Path]:
    """A new, empty temporary file beside ``path`` (its name ends in ``path``'s suffix),
    open for writing: ``(fd, path)``."""
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{path.suffix}")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue


@contextlib.contextmanager
def atomic_path(path: str | pathlib.Path) -> Iterator[pathlib.Path]:
    """A temporary path beside ``path`` for a writer that wants a file name (a video
    encoder, say): the file exists, empty, with the permissions ``open()`` gives a new file;
    it replaces ``path`` when the block ends without an error and is removed otherwise."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary_beside(path)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes(path: str | pathlib.Path, data: bytes) -> None:
    """Write a file atomically: a temporary file beside it, then a rename."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _temporary_beside(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | pathlib.Path, text: str) -> None:
    write_bytes(path, text.encode())


def write_files(out_dir: str | pathlib.Path, files: dict[str, bytes]) -> None:
    """Write ``files`` (name -> contents) into ``out_dir``: every file complete in a
    temporary folder beside it before any is moved in; other files in ``out_dir`` stay."""
    out_dir = pathlib.Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)  # open(): the umask's permissions
        out_dir.mkdir(exist_ok=True)
        for name in files:
            os.replace(tmp / name, out_dir / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# --------------------------------------------------------------------------- checks


def _nearest_existing(path: pathlib.Path) -> pathlib.Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_writable_place(path: pathlib.Path, what: str) -> None:
    """The folder ``path`` is in (or would be created in) exists as a folder, or can be
    made, and a file can be created there."""
    base = _nearest_existing(path.parent if not path.is_dir() else path)
    if not base.is_dir():
        raise ObjimpError(f"{what} {path}: {base} is a file, not a folder")
    try:  # a real probe: os.access says yes to root on a read-only filesystem
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as e:
        raise ObjimpError(f"{what} {path}: cannot write in {base} ({e.strerror or type(e).__name__})") from None


def run_kind(folder: str | pathlib.Path) -> tuple[str, str] | None:
    """``(command, file)``: which command's outputs ``folder`` holds and the file that
    shows it (its lock file, else :data:`RUN_FILES`); ``None`` for an empty or unknown one."""
    folder = pathlib.Path(folder)
    lock = folder / LOCK
    if lock.is_file():
        try:
            doc = json.loads(lock.read_text())
        except (OSError, ValueError):
            doc = {}
        cfg = doc.get("config") if isinstance(doc, dict) else None
        job = doc.get("job") if isinstance(doc, dict) else None
        if job is None and isinstance(cfg, dict):  # a lock file written before it named its job
            job = "sweep" if "axes" in cfg else "montecarlo" if "n_worlds" in cfg else None
        if job:
            return job, LOCK
    for job, names in RUN_FILES.items():
        if all((folder / n).exists() for n in names):
            return job, names[0]
    return None


def check_output_dir(path: str | pathlib.Path, command: str, what: str = "--out") -> pathlib.Path:
    """Refuse an output folder that this run cannot use, before anything runs.

    Args:
      path: the folder (it may not exist yet).
      command: the command that will write there (a key of :data:`RUN_FILES`).
      what: how the path was given, for the message.

    Raises:
      ObjimpError: ``path`` is a file; a part of it is a file; nothing can be written
        there; or it holds the outputs of another command.
    """
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise ObjimpError(f"{what} {path}: is a file, not a folder")
    _check_writable_place(path, what)
    if path.is_dir():
        kind = run_kind(path)
        if kind is not None and kind[0] != command:
            raise ObjimpError(
                f"{what} {path}: holds the outputs of objimp {kind[0]} ({kind[1]}), not of objimp {command}; "
                "use another folder"
            )
    return path


def check_output_file(path: str | pathlib.Path, suffixes: Sequence[str] = (), what: str = "--out") -> pathlib.Path:
    """Refuse an output file that cannot be written, before anything runs.

    Args:
      path: the file (it may exist: it is replaced).
      suffixes: the file types accepted (``(".mp4", ".gif")``); empty for any.
      what: how the path was given, for the message.

    Raises:
      ObjimpError: ``path`` is a folder, has another suffix, or cannot be written.
    """
    path = pathlib.Path(path)
    if path.is_dir():
        raise ObjimpError(f"{what} {path}: is a folder, not a file")
    if suffixes and path.suffix.lower() not in suffixes:
        raise ObjimpError(f"{what} {path}: expected a {' or '.join(suffixes)} file")
    _check_writable_place(path, what)
    return path
