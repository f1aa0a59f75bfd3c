"""Output files and folders: atomic writes with the user's umask, and output paths checked
before anything runs (through the command line: one line, exit 2, nothing changed)."""

from __future__ import annotations

import json
import os
import pathlib
import re
import sys

import numpy as np
import pytest

from objimp_jax import cli, outputs, programs
from objimp_jax.errors import ObjimpError

ROOT = pathlib.Path(__file__).resolve().parents[1]
SWEEP = 'experiment = "fig4"\nduration = 0.1\n[axes]\nkv = [10.0, 20.0]\n'
MC = 'experiment = "fig4"\nduration = 0.1\nn_worlds = 2\n[uncertain]\nobject_mass_scale = {low = 0.8, high = 1.2}\n'
TUNE = (ROOT / "experiments" / "configs" / "tune_demo.toml").read_text()
# 10^16 configurations: refused before the grid is built
HUGE_GRID = SWEEP.replace(
    "kv = [10.0, 20.0]",
    "\n".join(f"{k} = {{start = 1.0, stop = 2.0, num = 10000}}" for k in ("kv", "kp", "int_kp", "int_ki")),
)


@pytest.fixture
def umask():
    """Set the process's umask for one test (restored after)."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda m: os.umask(m)
    os.umask(old)


def _mode(path: pathlib.Path) -> int:
    return path.stat().st_mode & 0o777


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_atomic_writes_get_the_permissions_of_open(tmp_path, umask, mask):
    """regression: tempfile.mkstemp made every output 0600 whatever the umask."""
    umask(mask)
    want = 0o666 & ~mask
    outputs.write_text(tmp_path / "a" / "summary.json", "{}\n")
    outputs.write_files(tmp_path / "run", {"metrics.json": b"{}", "fig.png": b"png"})
    with outputs.atomic_path(tmp_path / "v.gif") as tmp:
        tmp.write_bytes(b"GIF89a")
    for p in (tmp_path / "a" / "summary.json", tmp_path / "run" / "metrics.json", tmp_path / "v.gif"):
        assert _mode(p) == want, p
    assert _mode(tmp_path / "run") == 0o777 & ~mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "run", "v.gif"]  # no temporary file left


def test_the_jobs_tables_and_program_cache_follow_the_umask(tmp_path, umask, monkeypatch):
    import jax.numpy as jnp

    from objimp_jax.experiments import chunks, tables

    umask(0o027)
    cols = {"pass": np.array([True]), "diverged": np.array([False])}
    assert tables.write_results(tmp_path, [{"kv": 20.0}], cols) == ["results.csv", "results.parquet"]
    chunks.save_chunk(tmp_path / "chunks" / "chunk_00000.npz", np.arange(1), {"x": np.ones(1)}, "f")
    monkeypatch.setenv("OBJIMP_CACHE_DIR", str(tmp_path / "cache"))
    programs.compile_program("mode-test", lambda x: x + 1, (jnp.ones(3),))
    cached = list((tmp_path / "cache" / "programs").glob("mode-test-*"))
    assert len(cached) == 1
    for p in (tmp_path / "results.csv", tmp_path / "results.parquet", tmp_path / "chunks" / "chunk_00000.npz", *cached):
        assert _mode(p) == 0o640, p


def test_a_program_takes_host_int64_arrays_in_float32_mode_traced_and_from_the_cache(tmp_path, monkeypatch):
    """With x64 off, a host int64 array (a model's index table) is an int32 argument to
    jax.jit; the exported program is called the same way, whether just traced or read back
    from the program cache (it once refused: expected int32, called with int64)."""
    import jax

    monkeypatch.setenv("OBJIMP_CACHE_DIR", str(tmp_path / "cache"))
    import jax.numpy as jnp

    idx = np.array([2, 0, 1], dtype=np.int64)
    x = np.array([10.0, 20.0, 30.0], dtype=np.float32)
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    dev_idx = jnp.asarray(idx)  # int64 on the device, as a scene cached by a float64 run holds it
    jax.config.update("jax_enable_x64", False)
    try:
        for i in (idx, dev_idx):
            progs = [programs.compile_program("int64-arg", lambda x, i: x[i], (x, i))]
            programs.forget()  # the second as a new process would get it
            progs.append(programs.compile_program("int64-arg", lambda x, i: x[i], (x, i)))
            assert progs[1].source == "cache"
            for p in progs:
                np.testing.assert_array_equal(np.asarray(p(x, i)), [30.0, 10.0, 20.0])
    finally:
        jax.config.update("jax_enable_x64", previous)


class _Touch:
    """A pickle that, once loaded, creates a file: what a writer of a shared cache folder
    could plant."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def __reduce__(self):
        return (pathlib.Path.touch, (self.path,))


def test_options_that_xla_flags_already_set_leave_the_program_and_its_key_alone(tmp_path, monkeypatch):
    """A compile option equal to one of ``XLA_FLAGS`` changes nothing: it is dropped before
    the key (the bench's fast options and a job's none give one program under the tests'
    flags); one that differs stays. A program lowered, then compiled, is held for the process."""
    import jax.numpy as jnp

    monkeypatch.setenv("XLA_FLAGS", "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false")
    fast = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}
    assert programs.beyond_xla_flags(fast) is None and programs.beyond_xla_flags(None) is None
    assert programs.beyond_xla_flags({"xla_backend_optimization_level": 1}) == {"xla_backend_optimization_level": 1}
    mixed = {**fast, "xla_llvm_disable_expensive_passes": True}
    assert programs.beyond_xla_flags(mixed) == {"xla_llvm_disable_expensive_passes": True}
    monkeypatch.setenv("OBJIMP_CACHE_DIR", str(tmp_path / "cache"))
    args = (jnp.ones(3),)
    lowered = programs.lower_program("options-test", lambda x: 2 * x, args, None, fast)
    assert lowered.source == "traced"
    prog = lowered.compile()
    assert prog.source == "traced" and prog.executable is not None
    np.testing.assert_array_equal(np.asarray(prog(*args)), 2.0)
    again = programs.compile_program("options-test", lambda x: 2 * x, args)  # no options: the same key
    assert again.source == "memory" and again.executable is prog.executable
    assert len(list((tmp_path / "cache" / "programs").glob("options-test-*"))) == 1


def test_a_second_request_of_a_program_waits_for_the_first_and_makes_nothing(tmp_path, monkeypatch):
    """While one request makes a program (traced, not compiled yet), another of the same key
    (here a thread; a process alike) waits on the key's lock, then takes the compiled program
    instead of tracing and compiling it again."""
    import threading

    import jax.numpy as jnp

    monkeypatch.setenv("OBJIMP_CACHE_DIR", str(tmp_path / "cache"))
    args, traced = (jnp.ones(3),), []

    def fn(x):
        traced.append(1)
        return 3 * x

    first = programs.lower_program("lock-test", fn, args)
    got = {}
    second = threading.Thread(target=lambda: got.update(p=programs.compile_program("lock-test", fn, args)))
    second.start()
    second.join(0.5)
    assert second.is_alive() and not got  # waiting for the first
    prog = first.compile()
    second.join(30)
    assert got["p"].source == "memory" and got["p"].executable is prog.executable and traced == [1]
    # A trace that fails leaves the key free.

    def broken(x):
        raise ZeroDivisionError("a trace that fails")

    with pytest.raises(ZeroDivisionError):
        programs.lower_program("lock-fail", broken, args)
    assert programs.compile_program("lock-fail", lambda x: x - 1, args).source == "traced"


def _cached_program(tmp_path, monkeypatch):
    import jax.numpy as jnp

    monkeypatch.setenv("OBJIMP_CACHE_DIR", str(tmp_path / "cache"))
    args = ({"a": jnp.arange(3.0), "b": (jnp.ones(2), None)},)
    fn = lambda t: {"sum": t["a"].sum(), "pair": (t["a"] * 2, [t["b"][0] + 1])}  # noqa: E731
    first = programs.compile_program("tree-test", fn, args)
    (path,) = (tmp_path / "cache" / "programs").glob("tree-test-*")
    return fn, args, first, path


def _check(prog, args) -> None:
    out = prog(*args)
    assert set(out) == {"sum", "pair"} and float(out["sum"]) == 3.0
    np.testing.assert_array_equal(np.asarray(out["pair"][1][0]), [2.0, 2.0])


def _spec_and_rest(path: pathlib.Path) -> tuple[dict, bytes]:
    blob = path.read_bytes()[len(programs.MAGIC) :]
    n = int.from_bytes(blob[:8], "little")
    return json.loads(blob[8 : 8 + n]), blob[8 + n :]


def test_the_program_cache_keeps_output_structures_as_data_and_reads_them_back(tmp_path, monkeypatch):
    fn, args, first, path = _cached_program(tmp_path, monkeypatch)
    blob = path.read_bytes()
    assert blob.startswith(programs.MAGIC) and b"pickle" not in blob
    spec, _ = _spec_and_rest(path)
    assert spec["node"] == "dict" and spec["keys"] == ["pair", "sum"]
    held = programs.compile_program("tree-test", fn, args)
    programs.forget()
    again = programs.compile_program("tree-test", fn, args)
    assert (first.source, held.source, again.source) == ("traced", "memory", "cache")
    assert held.total_s == 0.0
    for prog in (first, held, again):
        _check(prog, args)


def _write(path: pathlib.Path, spec_bytes: bytes, rest: bytes) -> None:
    path.write_bytes(programs.MAGIC + len(spec_bytes).to_bytes(8, "little") + spec_bytes + rest)


@pytest.mark.parametrize("tamper", ["pickle", "old-format-pickle", "extra-leaf", "foreign-class", "other-shapes"])
def test_a_tampered_or_mismatched_cache_entry_is_refused_and_runs_nothing(tmp_path, monkeypatch, tamper):
    """An entry is data only: a planted pickle is never loaded (the file it would create does
    not appear), an output structure that does not match the program's outputs, a class that
    is not one of the package's pytrees, or arguments of other shapes are refused; the program
    is traced again, and right."""
    import pickle

    fn, args, _, path = _cached_program(tmp_path, monkeypatch)
    spec, rest = _spec_and_rest(path)
    marker = tmp_path / "planted"
    if tamper == "pickle":
        _write(path, pickle.dumps(_Touch(marker)), rest)
    elif tamper == "old-format-pickle":  # the layout of earlier releases: length, pickle, export
        payload = pickle.dumps(_Touch(marker))
        path.write_bytes(len(payload).to_bytes(8, "little") + payload + rest)
    elif tamper == "extra-leaf":
        spec["children"][0]["children"].append("*")  # "pair": (x, [y]) -> (x, [y], z)
        _write(path, json.dumps(spec).encode(), rest)
    elif tamper == "foreign-class":
        spec["children"][1] = {"node": "dataclass", "name": "os.system", "meta": [], "children": ["*"]}
        _write(path, json.dumps(spec).encode(), rest)
    else:  # the file of a program with other argument shapes, under this program's key
        import jax.numpy as jnp

        other = ({"a": jnp.arange(4.0), "b": (jnp.ones(2), None)},)
        programs.compile_program("other-shape", fn, other)
        (o,) = (tmp_path / "cache" / "programs").glob("other-shape-*")
        path.write_bytes(o.read_bytes())
    programs.forget()  # a new process, which finds the file as it was left
    with pytest.warns(UserWarning, match="refused"):
        prog = programs.compile_program("tree-test", fn, args)
    assert prog.source == "traced" and not marker.exists()
    _check(prog, args)
    programs.forget()
    assert programs.compile_program("tree-test", fn, args).source == "cache"  # the entry was written again


@pytest.mark.parametrize("folder", ["cache", "cache/programs", "cache/xla"])
def test_a_cache_folder_others_may_write_to_is_not_used(tmp_path, monkeypatch, folder):
    """Its programs and XLA executables would run as the user: the cache is off, with a warning."""
    import jax.numpy as jnp

    monkeypatch.setenv("OBJIMP_CACHE_DIR", str(tmp_path / "cache"))
    assert programs.cache_dir() == tmp_path / "cache"
    (tmp_path / folder).mkdir(parents=True)
    (tmp_path / folder).chmod(0o777)
    with pytest.warns(UserWarning, match="writable by other users"):
        assert programs.cache_dir() is None
    prog = programs.compile_program(f"unsafe-{folder.count('/')}", lambda x: x + 1, (jnp.ones(3),))
    assert prog.source == "traced" and not list((tmp_path / "cache").rglob("*.jaxexport"))
    (tmp_path / folder).chmod(0o755)
    assert programs.cache_dir() == tmp_path / "cache"


def test_the_program_key_sees_static_array_contents_and_nothing_of_the_process():
    """A pytree's static numpy fields key the program by content (an MJX model's are its
    scene), and the key's bytes hold no object addresses (the same key in a new process)."""
    import jax

    from objimp_jax._pytree import pytree_dataclass, static_field

    @pytree_dataclass
    class Holder:
        x: np.ndarray
        table: tuple = static_field()

    def key_of(table):
        leaves, tree = jax.tree_util.tree_flatten(Holder(x=np.ones(2), table=table))
        return programs.program_key("k", tree, leaves, {}, None), programs.structure_bytes(tree)

    a, a_bytes = key_of((1, "b", 2.5))
    assert key_of((1, "b", 2.5))[0] == a and key_of((1, "b", 2.0))[0] != a
    assert b"0x" not in a_bytes
    big = tuple(range(2000))  # repr of a long array would elide its middle
    assert key_of(np.asarray(big)[None])[0] != key_of(np.asarray((*big[:1000], 7, *big[1001:]))[None])[0]


def test_a_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), outputs.atomic_path(tmp_path / "v.mp4") as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("encoder died")
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------------------ checks


def test_output_folders_are_checked(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ObjimpError, match="is a file, not a folder"):
        outputs.check_output_dir(f, "sweep")
    with pytest.raises(ObjimpError, match=f"{f} is a file, not a folder"):
        outputs.check_output_dir(f / "sub" / "dir", "sweep")
    assert outputs.check_output_dir(tmp_path / "new" / "deep", "sweep") == tmp_path / "new" / "deep"
    assert not (tmp_path / "new").exists()  # checked, not created
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / outputs.LOCK).write_text(json.dumps({"fingerprint": "f", "job": "sweep", "config": {}}))
    outputs.check_output_dir(sweep, "sweep")  # its own kind: resumable
    with pytest.raises(ObjimpError, match=r"holds the outputs of objimp sweep \(config.lock.json\)"):
        outputs.check_output_dir(sweep, "montecarlo")
    old = tmp_path / "old"  # a lock file written before it named its job: told by its config
    old.mkdir()
    (old / outputs.LOCK).write_text(json.dumps({"fingerprint": "f", "config": {"n_worlds": 8}}))
    assert outputs.run_kind(old) == ("montecarlo", outputs.LOCK)
    rep = tmp_path / "rep"
    rep.mkdir()
    for n in ("metrics.json", "trajectory.npz"):
        (rep / n).write_text("x")
    assert outputs.run_kind(rep) == ("reproduce", "metrics.json")
    (rep / "replay.json").write_text("{}")
    assert outputs.run_kind(rep) == ("replay", "replay.json")
    with pytest.raises(ObjimpError, match="holds the outputs of objimp replay"):
        outputs.check_output_dir(rep, "reproduce")


@pytest.mark.skipif(not pathlib.Path("/proc/self").is_dir(), reason="needs /proc (Linux)")
def test_a_place_that_cannot_be_written_is_refused(tmp_path):
    with pytest.raises(ObjimpError, match="cannot write in /proc"):
        outputs.check_output_dir("/proc/objimp-out", "sweep")
    if os.geteuid() != 0:  # root writes in a read-only folder
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        with pytest.raises(ObjimpError, match="cannot write in"):
            outputs.check_output_file(ro / "x.gif", (".gif",))


def test_output_files_are_checked(tmp_path):
    with pytest.raises(ObjimpError, match="is a folder, not a file"):
        outputs.check_output_file(tmp_path, (".mp4",))
    with pytest.raises(ObjimpError, match=r"expected a \.mp4 or \.gif file"):
        outputs.check_output_file(tmp_path / "v.avi", (".mp4", ".gif"))
    assert outputs.check_output_file(tmp_path / "a" / "v.GIF", (".gif",)).name == "v.GIF"


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("objimp: error: ") and "\n" not in err, err
    return err


def _tree(path: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_every_command_refuses_a_file_for_its_folder_before_it_runs(tmp_path, capsys):
    """regression: ``objimp reproduce fig4 --out FILE`` ran the whole experiment, then raised
    FileExistsError."""
    f = tmp_path / "taken"
    f.write_text("keep me")
    (tmp_path / "s.toml").write_text(SWEEP)
    (tmp_path / "m.toml").write_text(MC)
    (tmp_path / "t.toml").write_text(TUNE)
    (tmp_path / "worst.json").write_text("{}")
    commands = [
        ["reproduce", "fig4", "--out", str(f)],
        ["reproduce", "--out", str(f)],
        ["replay", str(tmp_path / "worst.json"), "--out", str(f)],
        ["sweep", str(tmp_path / "s.toml"), "--out", str(f)],
        ["montecarlo", str(tmp_path / "m.toml"), "--out", str(f)],
        ["tune", str(tmp_path / "t.toml"), "--out", str(f)],
        ["baselines", "--quick", "--out", str(f)],
    ]
    for argv in commands:
        assert cli.main(argv) == 2, argv
        assert "is a file, not a folder" in _one_error_line(capsys), argv
    assert f.read_text() == "keep me"
    assert cli.main(["bench", "--quick", "--out", str(tmp_path)]) == 2
    assert "is a folder, not a file" in _one_error_line(capsys)


def test_a_folder_of_another_run_is_refused_and_left_alone(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / outputs.LOCK).write_text(json.dumps({"fingerprint": "f", "job": "sweep", "config": {"axes": {}}}))
    (sweep / "sweep.json").write_text("{}")
    before = _tree(sweep)
    (tmp_path / "m.toml").write_text(MC)
    for argv in (
        ["montecarlo", str(tmp_path / "m.toml"), "--out", str(sweep)],
        ["reproduce", "fig4", "--out", str(sweep)],
    ):
        assert cli.main(argv) == 2, argv
        assert "holds the outputs of objimp sweep (config.lock.json)" in _one_error_line(capsys), argv
    assert _tree(sweep) == before


@pytest.mark.parametrize(
    ("command", "config", "needle"),
    [
        ("sweep", SWEEP.replace("duration = 0.1", "duration = 1e9"), "GiB of device memory"),
        ("montecarlo", MC.replace("duration = 0.1", "duration = 1e9"), "GiB of device memory"),
        ("tune", re.sub(r"(?m)^duration = .*$", "duration = 1e9", TUNE), "GiB of device memory"),
        ("montecarlo", MC.replace("n_worlds = 2", "n_worlds = 1000000000000"), "GiB of host memory"),
        ("sweep", HUGE_GRID, "GiB of host memory"),
    ],
)
def test_a_run_too_large_for_memory_is_one_line_and_writes_nothing(tmp_path, capsys, command, config, needle):
    """regression: ``duration = 1e9`` ended in NumPy's ArrayMemoryError."""
    cfg = tmp_path / "c.toml"
    cfg.write_text(config)
    out = tmp_path / "out"
    assert cli.main([command, str(cfg), "--out", str(out)]) == 2
    err = _one_error_line(capsys)
    assert needle in err and "can be used" in err, err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


@pytest.mark.slow
def test_the_cli_starts_without_mjx_lines_and_names_its_backends_with_v(tmp_path):
    """regression: every command printed ``Failed to import warp: No module named 'warp'``
    and the same for ``mujoco_warp``."""
    import subprocess

    run = subprocess.run(
        [sys.executable, "-m", "objimp_jax.cli", "-v", "reproduce", "fig9", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
        timeout=120,
    )
    assert run.returncode == 2 and run.stdout == ""
    lines = run.stderr.strip().splitlines()
    assert "Failed to import" not in run.stderr
    assert len(lines) == 2 and lines[1].startswith("objimp: error: unknown experiment 'fig9'"), lines
    assert lines[0].startswith("objimp: JAX ") and "MJX " in lines[0] and " implementation" in lines[0], lines[0]
