"""Sweep and Monte Carlo end to end on the short fig4 horizon (tests/shared.py): one
compiled batched rollout (two worlds per chunk, float64: the README batch's program in
float64, which reads every world's latency) shared by every test of the module and by
tests/test_closed_loop.py."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import re
import subprocess
import sys

import jax
import numpy as np
import pytest
import shared

from objimp_jax import engine, runtime
from objimp_jax.experiments import config, montecarlo, reproduce, sweep, tables

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("dual_bar")]

COMMON = f"""
experiment = "fig4"
duration = {shared.HORIZON["dual_bar"]}
precision = "float64"
chunk = 2
[move]
dp = [0.0, 0.0, -0.01]
t0 = 0.02
T = 0.05
"""
SWEEP = (
    COMMON
    + """
[axes]
object_mass_scale = [1.0, 1.3, 0.8]
"""
)
MC = (
    COMMON.replace("chunk = 2", "chunk = 2\nn_worlds = 3\nseed = 7")
    + """
[uncertain]
object_mass_scale = {low = 0.8, high = 1.3}
wrench_std = {low = 0.0, high = 0.5}
wrench_bias = {dist = "normal", mean = 0.0, std = 0.2, low = -0.5, high = 0.5}
q_std = {low = 0.0, high = 1e-4}
"""
)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    cfg = config.parse_sweep(config.tomllib.loads(SWEEP))
    return cfg, out, sweep.run_sweep(cfg, out)


def test_sweep_writes_one_row_per_configuration(swept):
    _, out, doc = swept
    rows = _rows(out / "results.csv")
    assert len(rows) == 3 and doc["n_configurations"] == 3
    assert [float(r["object_mass_scale"]) for r in rows] == [1.0, 1.3, 0.8]
    for col in ("pos_err_max_m_z", "int_force_max_N_y", "pass_pos_err", "pass_int_force", "pass", "diverged"):
        assert col in rows[0]
    # The heavier true bar (unknown to the controller) sags more than the nominal one.
    z = [float(r["pos_err_max_m_z"]) for r in rows]
    assert z[1] > z[0] > 0
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["config"]["experiment"] == "fig4" and "jax" in meta["versions"] and meta["timings"]["chunks"] == 2
    assert (out / "sweep.png").stat().st_size > 1000


def test_sweep_resumes_and_refuses_a_changed_config(swept):
    cfg, out, _ = swept
    before = (out / "results.csv").read_text()
    doc = sweep.run_sweep(cfg, out)
    assert doc["timings"]["chunks_run"] == 0 and doc["timings"]["chunks_reused"] == 2
    assert (out / "results.csv").read_text() == before
    changed = config.parse_sweep(config.tomllib.loads(SWEEP.replace("0.8]", "0.9]")))
    with pytest.raises(config.ObjimpError, match="different config"):
        sweep.run_sweep(changed, out)
    assert (out / "results.csv").read_text() == before


@pytest.fixture(scope="module")
def mc_run(tmp_path_factory):
    """``objimp montecarlo`` on the tiny config, through the command line's ``main``:
    the parsed config, the folder, ``summary.json`` and what the command printed."""
    from objimp_jax import cli

    cfg = config.parse_montecarlo(config.tomllib.loads(MC))
    root = tmp_path_factory.mktemp("mc")
    (root / "mc.toml").write_text(MC)
    out = root / "a"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert cli.main(["montecarlo", str(root / "mc.toml"), "--out", str(out)]) == 0
    return cfg, out, json.loads((out / "summary.json").read_text()), printed.getvalue()


def test_montecarlo_summary_and_determinism(mc_run, tmp_path):
    cfg, out_a, a, printed = mc_run
    # The command's line: its pass rate, interval, world and divergence counts are the summary's.
    m = re.fullmatch(
        r"montecarlo: pass rate (\S+) \(95 % CI (\S+)-(\S+)\) over (\d+) worlds, (\d+) diverged .* -> (.+)\n", printed
    )
    assert m is not None, printed
    lo, hi = a["pass_rate_ci"]
    assert m.groups() == (f"{a['pass_rate']:.3f}", f"{lo:.3f}", f"{hi:.3f}", "3", str(a["n_diverged"]), str(out_a))
    rows = _rows(out_a / "results.csv")
    assert len(rows) == 3 and len({r["object_mass_scale"] for r in rows}) == 3
    # The summary counts the table's rows: a world passes where every bound holds and it
    # did not diverge; the interval is Wilson's for that count.
    flags = [k for k in rows[0] if k.startswith("pass_")]
    assert {k[5:] for k in flags} == set(a["per_bound"]) == {"pos_err", "int_force", "int_moment"}
    ok = [all(r[f] == "True" for f in flags) and r["diverged"] == "False" for r in rows]
    assert [r["pass"] == "True" for r in rows] == ok
    assert a["n_worlds"] == 3 and a["n_pass"] == sum(ok) and a["pass_rate"] == sum(ok) / 3
    assert a["pass_rate_ci"] == list(montecarlo.wilson(sum(ok), 3))
    for f in flags:
        k = sum(r[f] == "True" and r["diverged"] == "False" for r in rows)
        assert a["per_bound"][f[5:]] == {"n_pass": k, "pass_rate": k / 3, "pass_rate_ci": list(montecarlo.wilson(k, 3))}
    q = a["metrics"]["pos_err_max_m_z"]
    z = sorted(float(r["pos_err_max_m_z"]) for r in rows)
    assert (q["quantiles"]["0.0"], q["quantiles"]["0.5"], q["quantiles"]["1.0"]) == (z[0], z[1], z[2])
    assert q["mean"] == pytest.approx(sum(z) / 3, rel=1e-12) and a["n_diverged"] == 0
    worst = json.loads((out_a / "worst_1.json").read_text())
    assert worst["seed"] == 7 and "object_mass_scale" in worst["parameters"]
    assert (out_a / "metrics.png").exists()
    # Same config and seed, fresh folder: identical per-world results.
    montecarlo.run_montecarlo(cfg, tmp_path / "b")
    assert _rows(tmp_path / "b" / "results.csv") == rows
    s = json.loads((out_a / "summary.json").read_text())
    assert s["pass_rate"] == a["pass_rate"] and s["pass_rate_ci"] == a["pass_rate_ci"]


def test_replay_is_its_monte_carlo_world(mc_run, tmp_path, capsys):
    """``objimp replay worst_1.json`` runs that world alone (one MJX rollout with the
    world's plant, noise and key, in ``objimp reproduce``'s program: the short fig4's,
    compiled by this session already) and reads the metrics the batched run gave it."""
    from objimp_jax import cli

    _, out_a, _, _ = mc_run
    worst = json.loads((out_a / "worst_1.json").read_text())
    row = _rows(out_a / "results.csv")[worst["world"]]
    out = tmp_path / "replay"
    reproduce.mjx_program(shared.experiment("fig4"))  # in memory already where the README's example ran
    assert cli.main(["replay", str(out_a / "worst_1.json"), "--out", str(out)]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    got = tables.flat_columns({k: np.asarray([v]) for k, v in doc["metrics"].items()})
    assert set(got) == set(worst["metrics"]) - {"pass"}
    for k, v in worst["metrics"].items():
        if k == "pass":
            continue
        if isinstance(v, bool):
            assert bool(got[k][0]) == v, k
        else:  # batched and single float64 rollouts of one world: equal to rounding
            assert abs(float(got[k][0]) - v) <= _rounding(k, v), k
            assert float(row[k]) == v, k
    assert doc["pass"] == worst["metrics"]["pass"] and doc["program"]["name"] == "rollout"
    assert doc["program"]["source"] == "memory"  # the short fig4's program, not one of its own
    info = json.loads((out / "replay.json").read_text())
    assert info["world"] == worst["world"] and info["parameters"] == worst["parameters"]
    assert capsys.readouterr().out.startswith("replay: ")
    # A fresh process replays the same world from the worst file alone, with the replay
    # program this process compiled (the session's program cache): the same metrics to the
    # bit. (Until the scene caches were keyed by precision, a float32 run earlier in this
    # process put float32-rounded models into that program: 2.0e-6 N apart.)
    fresh = tmp_path / "fresh"
    r = subprocess.run(
        [sys.executable, "-m", "objimp_jax.cli", "replay", str(out_a / "worst_1.json"), "--out", str(fresh)],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 0 and r.stdout.startswith("replay: "), r.stderr[-2000:]
    again = json.loads((fresh / "metrics.json").read_text())
    assert again["program"]["source"] == "cache" and again["metrics"] == doc["metrics"]
    assert again["pass"] == worst["metrics"]["pass"]


def test_a_static_axis_runs_in_groups_on_the_shared_compilation(swept, tmp_path):
    _, out0, _ = swept
    base = {float(r["object_mass_scale"]): r for r in _rows(out0 / "results.csv")}
    text = COMMON + "[axes]\nobject_mass_scale = [1.0, 1.3]\nT = [0.05, 0.03]\n"
    doc = sweep.run_sweep(config.parse_sweep(config.tomllib.loads(text)), tmp_path)
    assert doc["timings"]["groups"] == 2 and doc["timings"]["compile_s"] == 0.0  # one executable for both
    rows = _rows(tmp_path / "results.csv")
    assert [(float(r["object_mass_scale"]), float(r["T"])) for r in rows] == [
        (1.0, 0.05),
        (1.0, 0.03),
        (1.3, 0.05),
        (1.3, 0.03),
    ]
    metrics = [k for k in rows[0] if k not in ("object_mass_scale", "T")]
    for r in (rows[0], rows[2]):  # T = 0.05 is the [move]'s own: the first sweep's rows, exactly
        assert {k: r[k] for k in metrics} == {k: base[float(r["object_mass_scale"])][k] for k in metrics}
    # The faster move lags its command more.
    assert float(rows[1]["pos_err_max_m_z"]) > float(rows[0]["pos_err_max_m_z"])
    assert float(rows[3]["pos_err_max_m_z"]) > float(rows[2]["pos_err_max_m_z"])


def test_wilson_interval_matches_published_values():
    """Wilson's score interval (95 %) against the values published for it (Newcombe 1998,
    table I, method 3), exact at the ends."""
    for (k, n), want in {
        (81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605), (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718),
    }.items():  # fmt: skip
        np.testing.assert_allclose(montecarlo.wilson(k, n), want, rtol=0, atol=5e-5)
    assert montecarlo.wilson(0, 20)[0] == 0.0 and montecarlo.wilson(20, 20)[1] == 1.0
    assert montecarlo.wilson(0, 0) == (0.0, 1.0)


def _mc(extra: str = "", n: int = 2):
    text = COMMON.replace("chunk = 2", f"chunk = 2\nn_worlds = {n}\nseed = 7")
    text += "[uncertain]\nobject_mass_scale = {low = 0.8, high = 1.3}\n" + extra
    return config.parse_montecarlo(config.tomllib.loads(text))


NO_LATENCY = "control_delay = {low = 0, high = 0}\nperiod_jitter = {low = 0, high = 0}\n"


def _rounding(k: str, v: float) -> float:
    """How far two float64 programs of one world may differ in a metric: by rounding, which
    the closed loop amplifies most in the internal wrench (tests/test_closed_loop.py's
    BATCH_AGREE: measured 3.8e-7 N between batched and single runs)."""
    if k.startswith("int_"):  # and relative to the value: 13.4 N read 1.8e-7 of it apart
        return max(1.5e-6, 4e-7 * abs(v))
    if k.startswith(("pos_err", "rot_err")):  # rot_err measured 2.4e-12 rad apart
        return 6e-10
    return 1e-9 * abs(v) + 1e-12


def test_zero_latency_is_the_rollout_without_latency(tmp_path):
    """The batched program reads every world's delay and jitter (one program with latency
    and without). Drawn at zero they give the rows of a run that draws none, to the bit,
    and, world for world, the metrics of the single-world rollout, whose loop applies the
    torques at the tick with no latency path at all (``objimp reproduce``'s program, held
    by this session already), to rounding."""
    plain = montecarlo.run_montecarlo(_mc(), tmp_path / "a")
    zero = montecarlo.run_montecarlo(_mc(NO_LATENCY), tmp_path / "b")
    assert plain["n_worlds"] == zero["n_worlds"] == 2
    a, b = _rows(tmp_path / "a" / "results.csv"), _rows(tmp_path / "b" / "results.csv")
    assert all(r["control_delay_steps"] == r["period_jitter_steps"] == "0" for r in b)
    for ra, rb in zip(a, b, strict=True):
        assert ra == {k: rb[k] for k in ra}
    cfg = _mc(NO_LATENCY)
    exp = shared.experiment("fig4")
    reproduce.mjx_program(exp)  # in memory already where the README's example ran
    with runtime.precision("float64") as dtype:
        runner = montecarlo.make_runner(cfg, dtype)
        draws = {w: montecarlo.sample_world(cfg, runner.scene.k, w, runner.scene.n_joints) for w in range(2)}
        worlds = montecarlo.world_batch(cfg, runner, runner.controller(), draws, [0, 1])
        for w, row in enumerate(b):
            one = jax.tree_util.tree_map(lambda x, w=w: x[w], worlds)
            mx, d0 = engine.perturbed(runner.scene, runner.mx, runner.d0, one.plants)
            args = (mx, d0, one.ctrl, runner.task, one.noise, one.key)  # no delay, no jitter
            prog = reproduce.world_program(exp, runner.timing, args, dtype)
            assert prog.source == "memory"
            m = reproduce.experiment_metrics(exp, prog(*args), runner.scene.nominal.grasps)
            got = tables.flat_columns({k: np.asarray([v]) for k, v in m.items()})
            checked = [k for k in got if k.startswith(("pos_", "int_", "rot_")) and not k.endswith("_steps")]
            assert len(checked) > 6
            for k in checked:
                assert abs(float(got[k][0]) - float(row[k])) <= _rounding(k, float(row[k])), (w, k)


def test_latency_delays_the_torques(tmp_path):
    cfg = _mc(NO_LATENCY)
    with runtime.precision("float64") as dtype:
        runner = montecarlo.make_runner(cfg, dtype)
        draw = montecarlo.sample_world(cfg, runner.scene.k, 0, runner.scene.n_joints)
        worlds = montecarlo.world_batch(cfg, runner, runner.controller(), [draw, draw], [0, 1])
        n = runner.n_windows

        def run(delay, jitter):
            return runner(runner.worlds(worlds.ctrl, worlds.plants, worlds.noise, worlds.key, delay, jitter))

        zero = run([0, 0], np.zeros((2, n)))
        # A delay of 5 steps is a jitter of +5 in every window; lags clip to the window.
        five = run([5, 0], np.stack([np.zeros(n), np.full(n, 5)]))
        clipped = run([16, 40], np.stack([np.zeros(n), np.full(n, -3)]))
    for m in (five, clipped, zero):
        for k, v in m.items():
            np.testing.assert_array_equal(v[0], v[1], err_msg=k)  # the two worlds are one plant
    # Holding the old torques for part of every window changes the motion.
    for k in ("pos_err_max_m", "int_force_max_N"):
        assert np.max(np.abs(five[k][0] - zero[k][0])) > 1e-3 * np.max(np.abs(zero[k][0])), k
        assert not np.array_equal(clipped[k][0], five[k][0]), k


def test_montecarlo_with_every_new_uncertainty_is_deterministic(tmp_path):
    extra = """object_com = {low = -0.002, high = 0.002}
grasp_pos = {low = -0.0002, high = 0.0002}
grasp_rot = {low = -0.002, high = 0.002}
link_mass_scale = {low = 0.97, high = 1.03}
damping_scale = {low = 0.8, high = 1.2}
control_delay = {low = 0, high = 3}
period_jitter = {low = 0, high = 2}
"""
    cfg = _mc(extra)
    a = montecarlo.run_montecarlo(cfg, tmp_path / "a")
    montecarlo.run_montecarlo(cfg, tmp_path / "b")
    rows = _rows(tmp_path / "a" / "results.csv")
    assert rows == _rows(tmp_path / "b" / "results.csv") and a["n_worlds"] == 2
    assert all(np.isfinite(float(r["pos_err_max_m_z"])) for r in rows)
    assert len({r["control_delay_steps"] for r in rows} | {r["grasp_pos_max_m"] for r in rows}) > 2
    worst = json.loads((tmp_path / "a" / "worst_1.json").read_text())
    assert len(worst["draws"]["link_mass_scale"]) == 2 and len(worst["draws"]["link_mass_scale"][0]) == 6


def test_the_cli_resumes_a_sweep_whose_chunk_was_cut_short(swept, tmp_path, capsys):
    """regression: a chunk cut short (a full disk, a killed copy) ended the resumed run in a
    traceback; now it is run again, with a one-line warning, and the table is the same."""
    import shutil

    from objimp_jax import cli

    _, out0, _ = swept
    out = tmp_path / "out"
    shutil.copytree(out0, out)
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SWEEP)
    chunk = out / "chunks" / "chunk_00001.npz"
    chunk.write_bytes(chunk.read_bytes()[:100])
    assert cli.main(["sweep", str(cfg), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines() == ["sweep: chunk_00001.npz is damaged or from another run; running it again"]
    assert "1 chunks resumed" in captured.out
    assert (out / "results.csv").read_text() == (out0 / "results.csv").read_text()


def test_a_swept_vector_gain_is_numeric_columns_with_the_usual_permissions(swept, tmp_path, capsys):
    """regression: a swept vector gain landed in one text column (``kp`` = ``"500.0 1600.0"``)
    and every output was created 0600."""
    import os

    pq = pytest.importorskip("pyarrow.parquet")
    from objimp_jax import cli

    cfg = tmp_path / "kp.toml"
    cfg.write_text(COMMON + "[axes]\nkp = [[1500.0, 1600.0], [1400.0, 1600.0]]\n")
    old = os.umask(0o027)
    try:
        assert cli.main(["sweep", str(cfg), "--out", str(tmp_path / "out")]) == 0
    finally:
        os.umask(old)
    out = tmp_path / "out"
    with (out / "results.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert "kp" not in rows[0] and [float(r["kp_trans"]) for r in rows] == [1500.0, 1400.0]
    assert [float(r["kp_rot"]) for r in rows] == [1600.0, 1600.0]
    t = pq.read_table(out / "results.parquet")
    assert str(t.schema.field("kp_trans").type) == "double" and t.column("kp_rot").to_pylist() == [1600.0, 1600.0]
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["axes"]["kp"] == [[1500.0, 1600.0], [1400.0, 1600.0]]  # the value as configured
    assert meta["config"]["axes"]["kp"] == [[1500.0, 1600.0], [1400.0, 1600.0]]
    files = [p for p in out.rglob("*") if p.is_file()]
    assert {p.name for p in files} >= {"results.csv", "results.parquet", "sweep.json", "sweep.png", "config.lock.json"}
    for p in files:
        assert p.stat().st_mode & 0o777 == 0o640, p
    assert json.loads((out / "config.lock.json").read_text())["job"] == "sweep"
    capsys.readouterr()
