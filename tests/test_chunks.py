"""Resumable chunks verified when read back: a chunk cut short, damaged or run for another
config is run again with a one-line warning; a whole one is loaded."""

from __future__ import annotations

import numpy as np
import pytest

from objimp_jax.experiments import chunks


def _fake(calls):
    def run(idx):
        calls.append(idx.tolist())
        return {"v": 10.0 * idx, "m": np.stack([idx, -idx], axis=-1).astype(float)}

    return run


@pytest.fixture
def run_dir(tmp_path):
    """A folder claimed for config fingerprint ``f1``, its 3 chunks of 2 worlds run once."""
    chunks.prepare_dir(tmp_path, {"a": 1}, "f1", force=False, job="sweep")
    calls = []
    res, t = chunks.run_chunks(tmp_path, 6, 2, _fake(calls), "sweep")
    assert t["chunks_run"] == 3 and len(calls) == 3
    return tmp_path, res


def _resume(out, capsys):
    calls = []
    res, t = chunks.run_chunks(out, 6, 2, _fake(calls), "sweep")
    return res, t, calls, capsys.readouterr().err.splitlines()


def test_a_whole_chunk_is_loaded_and_marked_with_its_config(run_dir, capsys):
    out, first = run_dir
    capsys.readouterr()
    res, t, calls, err = _resume(out, capsys)
    assert t["chunks_reused"] == 3 and not calls and err == []
    np.testing.assert_array_equal(res["m"], first["m"])
    with np.load(out / "chunks" / "chunk_00000.npz") as z:
        assert str(z[chunks.FINGERPRINT_KEY]) == "f1" and z[chunks.WORLDS_KEY].tolist() == [0, 1]


@pytest.mark.parametrize("damage", ["cut short", "flipped byte", "not a zip", "empty", "foreign", "other worlds"])
def test_a_damaged_or_foreign_chunk_is_run_again_with_one_warning_line(run_dir, capsys, damage):
    """regression: a chunk cut short (a full disk, a killed copy) ended the resumed run in a
    zipfile.BadZipFile traceback."""
    out, first = run_dir
    capsys.readouterr()
    path = out / "chunks" / "chunk_00001.npz"
    data = path.read_bytes()
    if damage == "cut short":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flipped byte":  # parses as a zip; the member's CRC-32 tells
        i = data.index(np.asarray([20.0, 30.0]).tobytes())
        path.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :])
    elif damage == "not a zip":
        path.write_bytes(b"x" * len(data))
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "foreign":  # whole, same worlds, another config's numbers
        chunks.save_chunk(path, np.array([2, 3]), {"v": np.zeros(2), "m": np.zeros((2, 2))}, "another config")
    else:
        chunks.save_chunk(path, np.array([4, 5]), {"v": np.zeros(2), "m": np.zeros((2, 2))}, "f1")
    res, t, calls, err = _resume(out, capsys)
    assert calls == [[2, 3]] and t["chunks_run"] == 1 and t["chunks_reused"] == 2
    assert err == ["sweep: chunk_00001.npz is damaged or from another run; running it again"]
    np.testing.assert_array_equal(res["v"], first["v"])
    np.testing.assert_array_equal(res["m"], first["m"])
    _, t, calls, err = _resume(out, capsys)  # the rerun chunk is whole again
    assert not calls and err == []


def test_load_chunk_checks_the_fingerprint_only_where_there_is_one(tmp_path):
    p = tmp_path / "c.npz"
    chunks.save_chunk(p, np.arange(2), {"v": np.ones(2)})
    assert chunks.load_chunk(p, np.arange(2)) is not None
    assert chunks.load_chunk(p, np.arange(2), "f1") is None  # unmarked: not this config's
