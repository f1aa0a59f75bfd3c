"""Sweep and Monte Carlo configs: validation before anything runs, chunks, intervals, draws."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from objimp_jax import cli
from objimp_jax.errors import ObjimpError
from objimp_jax.experiments import chunks, config, montecarlo

CONFIGS = pathlib.Path(config.__file__).parent / "configs"

SWEEP = """
experiment = "fig4"
duration = 0.2
precision = "float64"
chunk = 2
[axes]
kv = [10.0, 20.0]
object_mass_scale = {start = 0.8, stop = 1.2, num = 3}
"""


def _write(tmp_path: pathlib.Path, text: str, name: str = "c.toml") -> pathlib.Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_demo_configs_parse_and_are_big_enough():
    s = config.load_sweep(CONFIGS / "sweep_demo.toml")
    assert len(s.configurations()) >= 8
    m = config.load_montecarlo(CONFIGS / "montecarlo_demo.toml")
    assert m.n_worlds >= 64 and m.uncertain
    assert len(config.load_sweep(CONFIGS / "sweep_gpu.toml").configurations()) == 256
    assert config.load_montecarlo(CONFIGS / "montecarlo_gpu.toml").n_worlds == 4096
    periods = config.load_sweep(CONFIGS / "sweep_periods.toml").configurations()
    assert len(periods) == 8 and len({(c["object_every"], c["arm_every"]) for c in periods}) == 4


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_config_loads(path):
    """Every config under experiments/configs/ is read by its command's own loader (a key
    renamed in the code and left behind in a config is caught here, not by a user)."""
    from objimp_jax.tuning import config as tune_config

    name = path.name
    if name.startswith("tune_"):
        cfg = tune_config.load_tune(path)
        assert cfg.n_train >= 1 and cfg.n_heldout >= 1
    elif name.startswith("sweep_"):
        assert config.load_sweep(path).configurations()
    elif name.startswith("montecarlo_"):
        assert config.load_montecarlo(path).n_worlds >= 1
    else:  # a gains file
        assert config.load_gains_file(path)


def test_grid_and_zip():
    c = config.parse_sweep(config.tomllib.loads(SWEEP))
    rows = c.configurations()
    assert len(rows) == 6 and rows[0] == {"kv": 10.0, "object_mass_scale": 0.8}
    z = config.parse_sweep(config.tomllib.loads(SWEEP.replace("num = 3", "num = 2") + "\n") | {"combine": "zip"})
    assert [r["kv"] for r in z.configurations()] == [10.0, 20.0]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.replace("[axes]", "[axis]"), "unknown key 'axis'; did you mean 'axes'?"),
        (lambda s: s.replace("kv =", "kvv ="), "unknown key 'kvv'; did you mean 'kv'?"),
        (lambda s: s.replace("chunk = 2", "chunk = '2'"), "chunk: expected an integer"),
        (lambda s: s.replace("duration = 0.2", "duration = 'long'"), "duration: expected a number"),
        (lambda s: s.replace("[10.0, 20.0]", "[0.0, 20.0]"), "kv: must be positive"),
        (lambda s: s.replace("[10.0, 20.0]", "[-5.0, 20.0]"), "kv: must be positive"),
        (lambda s: s.replace("[10.0, 20.0]", "[]"), "empty list"),
        (lambda s: s.replace("num = 3", "num = 0"), "num: must be at least 1"),
        (lambda s: s.split("[axes]")[0], "[axes] is missing or empty"),
        (lambda s: s.replace('"fig4"', '"fig9"'), "unknown experiment 'fig9'"),
        (lambda s: s.replace('precision = "float64"', 'precision = "half"'), "precision: expected one of"),
        (lambda s: s + "combine = 'zip'\n", None),  # a key after a table belongs to it
    ],
)
def test_sweep_config_errors_name_the_problem(tmp_path, edit, message):
    p = _write(tmp_path, edit(SWEEP))
    with pytest.raises(ObjimpError) as e:
        config.load_sweep(p)
    msg = str(e.value)
    assert "\n" not in msg
    if message is not None:
        assert message in msg, msg


def test_zip_needs_axes_of_one_length():
    raw = config.tomllib.loads(SWEEP) | {"combine": "zip"}
    with pytest.raises(ObjimpError, match="one length"):
        config.parse_sweep(raw)


def test_malformed_toml_names_its_line(tmp_path):
    p = _write(tmp_path, 'experiment = "fig4"\nchunk = = 2\n')
    with pytest.raises(ObjimpError, match=r"malformed TOML.*line 2"):
        config.load_sweep(p)


MC = """
experiment = "fig4"
duration = 0.2
precision = "float64"
n_worlds = 8
seed = 3
[uncertain]
object_mass_scale = {dist = "uniform", low = 0.8, high = 1.2}
wrench_bias = {dist = "normal", mean = 0.0, std = 0.2, low = -0.5, high = 0.5}
q_std = {low = 0.0, high = 1e-4}
"""


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.replace("object_mass_scale =", "object_mas_scale ="), "did you mean 'object_mass_scale'?"),
        (lambda s: s.replace("low = 0.8", "low = -0.8"), "low must be positive"),
        (lambda s: s.replace("high = 1.2", "high = 0.5"), "below low"),
        (lambda s: s.replace("n_worlds = 8", "n_worlds = 0"), "n_worlds: must be at least 1"),
        (lambda s: s.replace("n_worlds = 8", "n_worlds = 8.5"), "n_worlds: expected an integer"),
        (lambda s: s.replace(", low = -0.5, high = 0.5", ""), "missing explicit bound 'low'"),
        (lambda s: s.replace('dist = "uniform"', 'dist = "cauchy"'), "dist: expected"),
        (lambda s: s.replace("seed = 3", "seeds = 3"), "did you mean 'seed'?"),
        (lambda s: s.replace("seed = 3", "seed = 3\nobject_lag = 2"), "object_lag: 0 or 1 arm windows"),
    ],
)
def test_montecarlo_config_errors(tmp_path, edit, message):
    with pytest.raises(ObjimpError) as e:
        config.load_montecarlo(_write(tmp_path, edit(MC)))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_the_object_lag_reaches_the_timing():
    plain = config.parse_montecarlo(config.tomllib.loads(MC))
    late = config.parse_montecarlo(config.tomllib.loads(MC.replace("seed = 3", "seed = 3\nobject_lag = 1")))
    assert config.timing_of(plain.common, {}).object_lag == 0
    t = config.timing_of(late.common, {"arm_every": 11})
    assert (t.object_every, t.arm_every, t.object_lag) == (22, 11, 1) and t.key() == [22, 11, 1]


def test_world_draws_are_deterministic_bounded_and_independent_of_n_worlds():
    c = config.parse_montecarlo(config.tomllib.loads(MC))
    big = config.parse_montecarlo(config.tomllib.loads(MC.replace("n_worlds = 8", "n_worlds = 80")))
    a = [montecarlo.sample_world(c, 2, w, 6) for w in range(8)]
    b = [montecarlo.sample_world(big, 2, w, 6) for w in range(8)]
    for x, y in zip(a, b, strict=True):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
    s = np.array([x["object_mass_scale"] for x in a])
    assert np.all((s >= 0.8) & (s <= 1.2)) and len(np.unique(s)) == 8
    assert all(np.all(np.abs(x["wrench_bias"]) <= 0.5) and x["wrench_bias"].shape == (2, 3) for x in a)
    assert all(x["model_mass_scale"] == 1.0 for x in a)  # not uncertain: nominal


def test_wilson_interval():
    lo, hi = montecarlo.wilson(5, 10)
    assert abs(lo - 0.2366) < 1e-4 and abs(hi - 0.7634) < 1e-4
    assert montecarlo.wilson(0, 64)[0] == 0.0 and 0.05 < montecarlo.wilson(0, 64)[1] < 0.06
    assert montecarlo.wilson(64, 64)[1] == 1.0


def test_summary_counts_diverged_worlds_as_failures():
    cols = {
        "pos_err_max_m_x": np.array([1e-5, np.nan, 2e-5]),
        "pass_pos_err": np.array([True, True, True]),
        "pass": np.array([True, False, True]),
        "diverged": np.array([False, True, False]),
        "near_singular": np.zeros(3, bool),
        "torque_saturated": np.zeros(3, bool),
    }
    s = montecarlo.summarize(cols)
    assert s["n_worlds"] == 3 and s["n_pass"] == 2 and s["n_diverged"] == 1
    assert s["per_bound"]["pos_err"]["n_pass"] == 2
    assert s["metrics"]["pos_err_max_m_x"]["n_not_finite"] == 1


def test_padded_chunks():
    c = chunks.padded_chunks(5, 2)
    assert [x.tolist() for x in c] == [[0, 1], [2, 3], [4, 4]]


def test_a_changed_config_is_refused_unless_forced(tmp_path):
    out = tmp_path / "out"
    chunks.prepare_dir(out, {"a": 1}, "f1", force=False)
    (out / "chunks" / "chunk_00000.npz").write_bytes(b"x")
    chunks.prepare_dir(out, {"a": 1}, "f1", force=False)  # same config: resumes
    assert (out / "chunks" / "chunk_00000.npz").exists()
    with pytest.raises(ObjimpError, match="different config"):
        chunks.prepare_dir(out, {"a": 2}, "f2", force=False)
    assert (out / "chunks" / "chunk_00000.npz").exists()
    chunks.prepare_dir(out, {"a": 2}, "f2", force=True)
    assert not any((out / "chunks").iterdir())


@pytest.mark.parametrize("command", ["sweep", "montecarlo"])
def test_cli_config_error_is_one_line_and_leaves_out_dir_alone(tmp_path, capsys, command):
    p = _write(tmp_path, SWEEP.replace("kv =", "kvv =") if command == "sweep" else MC.replace("q_std", "q_sd"))
    out = tmp_path / "out"
    assert cli.main([command, str(p), "--out", str(out)]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "objimp" in line]
    assert len(err) == 1 and err[0].startswith("objimp: error: ") and "did you mean" in err[0]
    assert not out.exists()


def test_replay_refuses_a_file_that_is_not_a_worst_world(tmp_path, capsys):
    bad = _write(tmp_path, '{"rank": 1}', "worst_1.json")
    with pytest.raises(ObjimpError, match="not a worst-world file"):
        montecarlo.replay(bad, tmp_path / "out")
    out_of_range = _write(tmp_path, '{"world": 99, "config": ' + json.dumps(config.tomllib.loads(MC)) + "}")
    assert cli.main(["replay", str(out_of_range), "--out", str(tmp_path / "out")]) == 2
    assert "world 99 is not one of the config's 8 worlds" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------- gains_file, static axes, draws

TUNED = """
# written by the tuner
[gains]
kv = 25.0
int_kp = 0.3
"""


def test_gains_file_is_the_base_and_the_configs_gains_override_it(tmp_path):
    _write(tmp_path, TUNED, "tuned.toml")
    sub = tmp_path / "cfg"
    sub.mkdir()
    text = MC.replace("seed = 3", 'seed = 3\ngains_file = "../tuned.toml"\n[gains]\nint_kp = 0.4')
    c = config.load_montecarlo(_write(sub, text))
    assert c.common.gains == {"kv": 25.0, "int_kp": 0.4}
    assert config.experiment_of(c.common).gains["kv"] == 25.0
    # The stored config carries the file's table: it parses again without the file.
    (tmp_path / "tuned.toml").unlink()
    again = config.parse_montecarlo(json.loads(json.dumps(c.raw)), base=tmp_path / "elsewhere")
    assert again.common.gains == c.common.gains and config.fingerprint(again.raw) == config.fingerprint(c.raw)


@pytest.mark.parametrize(
    ("tuned", "message"),
    [
        (None, "no such file"),
        (TUNED.replace("kv =", "kvv ="), "tuned.toml: [gains]: unknown key 'kvv'; did you mean 'kv'?"),
        (TUNED.replace("[gains]", "[gain]"), "has no [gains] table"),
        (TUNED.replace("int_kp = 0.3", "ideal_mass = -1.0"), "ideal_mass: must be positive"),
        (TUNED.replace("kv = 25.0", "kv = = 2"), "malformed TOML"),
    ],
)
def test_gains_file_errors_are_one_line(tmp_path, capsys, tuned, message):
    if tuned is not None:
        _write(tmp_path, tuned, "tuned.toml")
    p = _write(tmp_path, SWEEP.replace("chunk = 2", 'chunk = 2\ngains_file = "tuned.toml"'))
    out = tmp_path / "out"
    assert cli.main(["sweep", str(p), "--out", str(out)]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "objimp" in line]
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda s: s.replace("kv = [10.0, 20.0]", "arm_every = [17, 0]"), "arm_every[1]: must be at least 1"),
        (lambda s: s.replace("kv = [10.0, 20.0]", "arm_every = [17, 30]"), "object_every (22) must not be shorter"),
        (lambda s: s.replace("kv = [10.0, 20.0]", "object_every = [22.5]"), "expected an integer"),
        (lambda s: s.replace("kv = [10.0, 20.0]", "T = [0.1, -0.1]"), "T[1]: must be positive"),
        (lambda s: s.replace("kv = [10.0, 20.0]", "duration = [0.1, 0.0001]"), "shorter than one arm period"),
        (lambda s: s.replace("kv = [10.0, 20.0]", "variant = [1, 2]"), "variant[0]: expected a string"),
        (lambda s: s.replace("chunk = 2", "chunk = 2\n[gains]\nvariant = 3"), "gains.variant: expected a string"),
        (lambda s: s.replace("chunk = 2", "chunk = 2\narm_every = 30"), "must not be shorter than arm_every"),
    ],
)
def test_static_axis_errors(tmp_path, edit, message):
    with pytest.raises(ObjimpError) as e:
        config.load_sweep(_write(tmp_path, edit(SWEEP)))
    assert message in str(e.value) and "\n" not in str(e.value), str(e.value)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("link_mass_scale = {low = 0.0, high = 1.1}", "link_mass_scale: low must be positive"),
        ("control_delay = {low = -1, high = 2}", "control_delay: low must not be negative"),
        ("damping_scale = {low = -0.5, high = 1.0}", "damping_scale: low must not be negative"),
        ("grasp_rott = {low = 0.0, high = 0.1}", "did you mean 'grasp_rot'?"),
        ("link_mass_scale = {low = [1.0, 1.0], high = 1.1}", "link_mass_scale.low: expected 6 values (one per joint"),
        ("control_delay = {low = [0, 1], high = 2}", "a list of values is for a quantity with components"),
        ("link_mass_scale = {low = [1, 1, 1, 0, 1, 1], high = 1.1}", "link_mass_scale: low must be positive"),
        ("object_com = {low = [0.0, 0.0, 0.1], high = [0.1, 0.1, 0.0]}", "is below low"),
    ],
)
def test_new_uncertain_quantities_are_validated(tmp_path, line, message):
    with pytest.raises(ObjimpError) as e:
        config.load_montecarlo(_write(tmp_path, MC + line + "\n"))
    assert message in str(e.value) and "\n" not in str(e.value)


NEW_UNCERTAIN = """object_com = {low = -0.005, high = 0.005}
grasp_pos = {low = -0.001, high = 0.001}
grasp_rot = {dist = "normal", mean = 0.0, std = 0.01, low = -0.02, high = 0.02}
link_mass_scale = {low = 0.9, high = 1.1}
damping_scale = {low = 0.5, high = 1.5}
control_delay = {low = 0, high = 4}
period_jitter = {low = 0, high = 3}
"""


def test_new_draws_have_their_shapes_and_bounds_and_leave_the_others_alone():
    plain = config.parse_montecarlo(config.tomllib.loads(MC))
    full = config.parse_montecarlo(config.tomllib.loads(MC + NEW_UNCERTAIN))
    shapes = {"object_com": (3,), "grasp_pos": (2, 3), "grasp_rot": (2, 3), "link_mass_scale": (2, 6)}
    delays = set()
    for w in range(48):  # every delay 0..4 (each has 1/8 or 1/4 of the mass) is drawn
        a, b = montecarlo.sample_world(plain, 2, w, 6), montecarlo.sample_world(full, 2, w, 6)
        for k in ("object_mass_scale", "wrench_bias", "q_std"):
            np.testing.assert_array_equal(a[k], b[k])  # own streams: unchanged by the new ones
        for k, s in shapes.items():
            assert b[k].shape == s and not np.all(b[k] == a[k])
        for k, d in full.uncertain.items():
            assert np.all(b[k] >= d.array("low")) and np.all(b[k] <= d.array("high")), k
        assert a["control_delay"] == 0 and np.all(a["link_mass_scale"] == 1.0)
        assert b["control_delay"].dtype == np.int32
        delays.add(int(b["control_delay"]))
        np.testing.assert_array_equal(montecarlo.sample_world(full, 2, w, 6)["grasp_rot"], b["grasp_rot"])
    assert delays == {0, 1, 2, 3, 4}


def test_per_component_bounds_bound_every_arm_and_keep_scalar_bounds_bit_for_bit():
    """A list of bounds has one value per entry of the quantity's last axis (one per arm
    link), the same for every arm; a range of one value is a constant; a config whose
    bounds are numbers draws what it drew before the lists existed."""
    lows, highs = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0], [1.0, 1.29, 1.04, 1.46, 1.82, 1.78]
    text = MC + f"link_mass_scale = {{low = {lows}, high = {highs}}}\nobject_com = {{low = 0.0, high = 0.0}}\n"
    c = config.parse_montecarlo(config.tomllib.loads(text))
    same = config.parse_montecarlo(config.tomllib.loads(MC + "link_mass_scale = {low = 1.0, high = 1.1}\n"))
    spread = []
    for w in range(16):
        d = montecarlo.sample_world(c, 2, w, 6)["link_mass_scale"]
        assert d.shape == (2, 6) and np.all(d >= lows) and np.all(d <= highs)
        assert np.all(d[:, 0] == 1.0)  # a range of one value
        spread.append(d)
        u = (d[:, 1:] - 1.0) / (np.asarray(highs[1:]) - 1.0)  # the same unit draws as a scalar range
        v = (montecarlo.sample_world(same, 2, w, 6)["link_mass_scale"][:, 1:] - 1.0) / 0.1
        np.testing.assert_allclose(u, v, rtol=1e-6, atol=1e-6)
        assert np.all(montecarlo.sample_world(c, 2, w, 6)["object_com"] == 0.0)
    assert np.ptp(np.stack(spread)[:, :, 4]) > 0.5  # link 5's range is wide


def test_jitter_draws_are_deterministic_integers_within_their_amplitude():
    c = config.parse_montecarlo(config.tomllib.loads(MC + NEW_UNCERTAIN))
    j = montecarlo.jitter_of(c, 5, 3, 400)
    np.testing.assert_array_equal(j, montecarlo.jitter_of(c, 5, 3, 400))
    assert set(j.tolist()) == set(range(-3, 4))
    assert not np.array_equal(j, montecarlo.jitter_of(c, 6, 3, 400))
    assert not np.any(montecarlo.jitter_of(c, 5, 0, 50))


def test_static_axes_group_configurations_and_results_come_back_in_order(tmp_path):
    from objimp_jax.experiments import sweep

    text = SWEEP.replace("kv = [10.0, 20.0]", "T = [0.05, 0.08]\narm_every = [17, 11]")
    c = config.parse_sweep(config.tomllib.loads(text))
    configs = c.configurations()
    assert len(configs) == 12
    g = sweep.groups(configs)
    assert len(g) == 4 and all(len(v) == 3 for v in g.values())
    grouped = sweep.group_chunks(configs, 2)
    for idx in grouped:  # a chunk never mixes groups
        assert len({config.static_signature(configs[i]) for i in idx}) == 1 and len(idx) == 2
    calls = []

    def fake(idx):
        calls.append(idx)
        return {"v": 10.0 * idx}

    res, t = chunks.run_chunks(tmp_path, len(configs), 2, fake, "test", chunks=grouped)
    np.testing.assert_array_equal(res["v"], 10.0 * np.arange(12))
    assert t["chunks"] == len(grouped) == 8
    res2, t2 = chunks.run_chunks(tmp_path, len(configs), 2, fake, "test", chunks=grouped)
    assert t2["chunks_run"] == 0 and len(calls) == 8
    np.testing.assert_array_equal(res2["v"], res["v"])


def test_the_mass_only_world_inputs_refuse_what_they_would_drop():
    c = config.parse_montecarlo(config.tomllib.loads(MC + "grasp_pos = {low = -0.001, high = 0.001}\n"))
    with pytest.raises(ObjimpError, match="grasp_pos: not supported here"):
        montecarlo.world_inputs(c, None, None, [], [])


def test_move_keys_of_the_sliding_and_pushing_experiments_reach_their_tasks():
    """``[move]`` takes the keys of fig5-slide and tri-frictionless-push too, and the task
    built from the config carries them; a misspelt one is refused by name."""
    import jax.numpy as jnp

    from objimp_jax.experiments import paper
    from objimp_jax.plant import load_scene

    text = 'experiment = "fig5-slide"\nchunk = 1\n[move]\nslide_distance = 0.05\nslide_T = 1.0\n[axes]\nkv = [20.0]\n'
    exp = config.experiment_of(config.parse_sweep(config.tomllib.loads(text)).common)
    assert exp.move["slide_distance"] == 0.05 and exp.move["slide_T"] == 1.0
    task = paper.build_task(exp, load_scene(exp.scene), jnp.float64)
    assert float(task.slide_distance) == 0.05 and float(task.slide_duration) == 1.0
    text = 'experiment = "tri-frictionless-push"\nchunk = 1\n[move]\npush = 2.0\n[axes]\nkv = [20.0]\n'
    exp = config.experiment_of(config.parse_sweep(config.tomllib.loads(text)).common)
    scene = load_scene(exp.scene)
    np.testing.assert_allclose(np.asarray(paper.build_task(exp, scene, jnp.float64).f_int_d),
                               paper.push_command(scene, 2.0))  # fmt: skip
    with pytest.raises(ObjimpError, match="slide_dist"):
        config.parse_sweep(config.tomllib.loads(text.replace("push = 2.0", "slide_dist = 0.1")))


def test_world_draws_and_sensor_noise_do_not_depend_on_the_precision():
    """World w of a config is the same world in float32 and float64 (regression: with JAX's
    x64 mode on, draws took float64 bits, so world 0 of the demo had a bar 0.926 times the
    nominal mass in float32 and 0.827 times in float64)."""
    import jax
    import jax.numpy as jnp

    from objimp_jax import plant, runtime

    full = config.parse_montecarlo(config.tomllib.loads(MC + NEW_UNCERTAIN))
    draws, noisy = {}, {}
    for prec in ("float32", "float64"):
        with runtime.precision(prec) as dtype:
            draws[prec] = [montecarlo.sample_world(full, 2, w, 6) for w in range(4)]
            draws[prec].append(montecarlo.jitter_of(full, 3, 2, 50))
            z = jnp.zeros((2, 6), dtype)
            s = plant.Sensed(R_world_obj=jnp.eye(3, dtype=dtype), p_world_obj=jnp.zeros(3, dtype),
                             V_obj=jnp.zeros(6, dtype), q=jnp.zeros((2, 6), dtype), qd=jnp.zeros((2, 6), dtype),
                             F_wrist=z, scale=jnp.zeros((), dtype))  # fmt: skip
            noise = plant.SensorNoise(wrench_std=jnp.ones(6, dtype), wrench_bias=z, q_std=jnp.ones((), dtype))
            noisy[prec] = np.asarray(plant.add_noise(s, noise, jax.random.PRNGKey(7)).F_wrist, np.float64)
    for a, b in zip(draws["float32"][:4], draws["float64"][:4], strict=True):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(draws["float32"][4], draws["float64"][4])
    np.testing.assert_allclose(noisy["float32"], noisy["float64"], rtol=1e-7)  # float32 normals in both


def test_a_solver_other_than_the_experiments_own_is_named():
    """A config's plant with a solver setting that the solver check did not choose for its
    experiment gets a note that every job prints (aloha-press's own is MJX's default: one
    Newton step there is not the same plant at the impact on the scale); the experiment's
    own setting, or none, gets no note."""

    def caveat(experiment: str, solver: str | None) -> str | None:
        top = f'experiment = "{experiment}"' + ("" if solver is None else f'\nsolver = "{solver}"')
        text = MC.replace('experiment = "fig4"', top)
        return config.solver_caveat(config.parse_montecarlo(config.tomllib.loads(text)).common)

    note = caveat("aloha-press", "newton1")
    assert note.count("\n") == 0 and "'newton1' is not aloha-press's own ('default'" in note
    assert caveat("aloha-press", "default") is None and caveat("aloha-press", None) is None
    assert caveat("fig4", "newton1") is None and "fig4's own ('newton1'" in caveat("fig4", "default")
