"""One progress bar per job (tqdm): a bar with its rate and ETA on a terminal; nothing off
a terminal, or (verbose) one plain line per update."""

from __future__ import annotations

import io
import sys

import numpy as np
import pytest

from objimp_jax import progress
from objimp_jax.experiments import chunks


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def stderr(monkeypatch):
    """Swap stderr for a buffer; ``stderr(tty=True)`` makes it claim to be a terminal."""

    def use(tty: bool) -> io.StringIO:
        buf = _Terminal() if tty else io.StringIO()
        monkeypatch.setattr(sys, "stderr", buf)
        return buf

    yield use
    progress.set_verbose(False)


def _chunks(tmp_path):
    return chunks.run_chunks(tmp_path, 6, 2, lambda idx: {"v": idx * 1.0}, "montecarlo")


def test_a_terminal_gets_one_bar_with_rate_and_eta(tmp_path, stderr):
    buf = stderr(tty=True)
    _chunks(tmp_path)
    text = buf.getvalue()
    assert "montecarlo" in text and "6/6" in text and ("world/s" in text or "s/world" in text)
    assert "<" in text  # elapsed<remaining: the ETA
    assert text.count("\n") <= 1  # one bar, redrawn in place


def test_off_a_terminal_it_is_quiet_or_a_line_per_chunk_when_verbose(tmp_path, stderr):
    buf = stderr(tty=False)
    _chunks(tmp_path / "a")
    assert buf.getvalue() == ""
    progress.set_verbose(True)
    _chunks(tmp_path / "b")
    lines = buf.getvalue().splitlines()
    assert [line.split(" [")[0] for line in lines] == [f"montecarlo: {n}/6 worlds" for n in (2, 4, 6)]
    assert all("world" in line and "<" in line for line in lines)


def test_resumed_chunks_count_as_done_before_the_bar_starts(tmp_path, stderr):
    _chunks(tmp_path)
    (tmp_path / "chunks" / "chunk_00002.npz").unlink()
    buf = stderr(tty=False)
    progress.set_verbose(True)
    res, t = _chunks(tmp_path)
    assert t["chunks_reused"] == 2 and buf.getvalue().splitlines()[0].startswith("montecarlo: 6/6 worlds")
    np.testing.assert_array_equal(res["v"], np.arange(6.0))


def test_messages_keep_the_bar_intact(stderr):
    buf = stderr(tty=True)
    with progress.Bar(3, "tune", "rollout") as bar:
        bar.update(1, "gradient 0: objective 2.5")
        progress.write("tune: grid search: 9 candidates x 3 worlds")
        bar.update(2)
    text = buf.getvalue()
    assert "tune: grid search: 9 candidates x 3 worlds\n" in text and "3/3" in text
    assert "objective 2.5" in text
