"""Several processes under JAX's multi-process runtime share one output folder: each runs
its share of the chunks and loads the others' (what ``objimp sweep|montecarlo
--coordinator`` does across hosts), here two CPU processes on this machine."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from objimp_jax.experiments import chunks

SCRIPT = textwrap.dedent(
    """
    import json, pathlib, sys
    import numpy as np
    import jax
    out, port, pid = pathlib.Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    jax.distributed.initialize(coordinator_address=f"localhost:{port}", num_processes=2, process_id=pid)
    assert jax.process_count() == 2 and jax.process_index() == pid
    from objimp_jax.experiments import chunks
    ran = []

    def run_chunk(idx):
        ran.append(idx.tolist())
        return {"x": idx.astype(float) ** 2, "who": np.full(len(idx), pid)}

    (out / "chunks").mkdir(parents=True, exist_ok=True)
    res, timing = chunks.run_chunks(out, 10, 3, run_chunk, f"process {pid}")
    print(json.dumps({"ran": ran, "x": res["x"].tolist(), "who": res["who"].tolist(), "timing": timing}))
    """
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_processes_split_the_chunks_and_merge_the_same_results(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    port = str(_free_port())
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", SCRIPT, str(tmp_path), port, str(i)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = []
    for p in procs:
        o, e = p.communicate(timeout=300)
        assert p.returncode == 0, e[-3000:]
        outs.append(json.loads(o.strip().splitlines()[-1]))
    # 10 worlds in chunks of 3 -> chunks 0..3; process 0 runs 0 and 2, process 1 runs 1 and 3
    assert [len(o["ran"]) for o in outs] == [2, 2]
    assert outs[0]["ran"] == [[0, 1, 2], [6, 7, 8]] and outs[1]["ran"] == [[3, 4, 5], [9, 9, 9]]
    for o in outs:  # both see every world, in order, from whichever process ran it
        assert o["x"] == [float(w * w) for w in range(10)]
        assert o["who"] == [0, 0, 0, 1, 1, 1, 0, 0, 0, 1]
        assert o["timing"]["chunks_run"] == 2
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == [f"chunk_{c:05d}.npz" for c in range(4)]


def test_process_share_is_a_partition():
    for count in (1, 2, 3, 5):
        shares = [chunks.process_share(11, i, count) for i in range(count)]
        assert sorted(c for s in shares for c in s) == list(range(11))
    assert chunks.process_share(4) == [0, 1, 2, 3]  # one process: every chunk
    assert np.all(np.diff(chunks.process_share(11, 1, 3)) == 3)


def test_a_dead_peer_ends_the_run_in_one_line_after_the_timeout(tmp_path, monkeypatch):
    """Process 0 of two, whose peer never writes its chunk (a process that died): after
    ``OBJIMP_PEER_TIMEOUT_S``, but not before five times its own slowest chunk, the run
    stops with one line that names the missing chunk; its own chunk is kept, and a rerun
    once the peer's chunk is there resumes from both. On a clock of the test's (its own
    chunk takes 0.1 s of it, each poll moves it by the poll period): no wall time is read."""
    from objimp_jax.errors import ObjimpError

    monkeypatch.setenv("OBJIMP_PEER_TIMEOUT_S", "0.2")
    monkeypatch.setattr(chunks, "WAIT_POLL_S", 0.02)
    clock = {"t": 0.0}

    def sleep(s):
        clock["t"] += s

    monkeypatch.setattr(chunks.time, "perf_counter", lambda: clock["t"])
    monkeypatch.setattr(chunks.time, "sleep", sleep)
    (tmp_path / "chunks").mkdir()
    ran = []

    def run_chunk(idx):
        ran.append(idx.tolist())
        clock["t"] += 0.1  # the slowest own chunk: the wait is at least 5 times this
        return {"x": idx.astype(float) ** 2}

    with pytest.raises(ObjimpError) as e:
        chunks.run_chunks(tmp_path, 4, 2, run_chunk, "montecarlo", share=[0])
    waited = clock["t"] - 0.1
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("montecarlo: no complete chunk_00001.npz from process ")
    assert msg.endswith("a peer process has stopped; rerun to resume")
    # given up at the first poll past 5 × 0.1 s (the timeout, 0.2 s, is shorter)
    assert ran == [[0, 1]] and 5 * 0.1 < waited <= 5 * 0.1 + 0.02 + 1e-9
    assert (tmp_path / "chunks" / "chunk_00000.npz").exists()
    # The peer's chunk appears (a rerun of it): the run completes, running nothing again.
    chunks.save_chunk(tmp_path / "chunks" / "chunk_00001.npz", np.array([2, 3]), {"x": np.array([4.0, 9.0])})
    res, timing = chunks.run_chunks(tmp_path, 4, 2, run_chunk, "montecarlo", share=[0])
    assert res["x"].tolist() == [0.0, 1.0, 4.0, 9.0] and timing["chunks_reused"] == 1 and ran == [[0, 1]]


def test_the_peer_timeout_defaults_to_ten_minutes(monkeypatch, tmp_path):
    """Without the variable a missing chunk is waited for PEER_TIMEOUT_S (600 s), on a
    clock that each poll moves on by 100 s: given up at the first poll past 600 s."""
    from objimp_jax.errors import ObjimpError

    monkeypatch.delenv("OBJIMP_PEER_TIMEOUT_S", raising=False)
    assert chunks.PEER_TIMEOUT_S == 600.0
    clock = {"t": 0.0, "polls": 0}

    def sleep(s):
        clock["t"] += 100.0
        clock["polls"] += 1

    monkeypatch.setattr(chunks.time, "perf_counter", lambda: clock["t"])
    monkeypatch.setattr(chunks.time, "sleep", sleep)
    (tmp_path / "chunks").mkdir()
    with pytest.raises(ObjimpError, match=r"no complete chunk_00001\.npz from process 0 after 700 s"):
        chunks.run_chunks(tmp_path, 2, 1, lambda idx: {"x": idx.astype(float)}, "sweep", share=[0])
    assert clock["polls"] == 7
