"""Videos of a run drawn by MuJoCo's renderer (``objimp render``, ``--video``).

The trajectory is ``tests/data/fig4_trajectory.npz``: 13 records (every 0.25 s) of the
fig4 descent as ``objimp reproduce fig4 --engine c`` writes it (see tests/data/README.md).
The arms move from 0.3 s to 2.3 s and hold still after.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import pathlib

import numpy as np
import pytest

from objimp_jax import cli, render
from objimp_jax.errors import ObjimpError

DATA = pathlib.Path(__file__).resolve().parent / "data" / "fig4_trajectory.npz"
W, H = 160, 120


@pytest.fixture(scope="module")
def traj():
    return render.load_trajectory(DATA)


def _frames(traj, idx, **kw):
    return [p.astype(float) for p in render.frames(traj, np.asarray(idx), W, H, caption=False, **kw)]


def test_the_picture_changes_as_the_arms_move_and_not_while_they_hold(traj):
    t = traj.t
    still = np.flatnonzero(t >= 2.5)
    pics = _frames(traj, [0, *still])
    moved = np.abs(pics[0] - pics[-1]).mean()
    held = max(np.abs(a - b).mean() for a, b in itertools.pairwise(pics[1:]))
    # Measured at 160 x 120: 3.7 grey levels between the first and the last frame (4 % of the
    # pixels by more than 30), below 0.001 between frames of the final hold.
    assert moved > 1.0 and (np.abs(pics[0] - pics[-1]).max(-1) > 30).mean() > 0.01
    assert held < 0.05
    assert pics[0].shape == (H, W, 3)


def _green(pic: np.ndarray) -> int:
    return int(np.sum((pic[..., 1] > pic[..., 0] + 25) & (pic[..., 1] > pic[..., 2] + 25)))


def test_the_commanded_pose_shows_as_a_ghost_where_it_differs(traj):
    lifted = dataclasses.replace(traj, obj_pos_cmd=traj.obj_pos_cmd + np.array([0.0, 0.0, 0.08]))
    same, apart = _frames(traj, [0])[0], _frames(lifted, [0])[0]
    # Measured: no green pixel where the command is the object's pose (the ghost is inside
    # its object), 42 with the command 8 cm above it.
    assert _green(same) < 5 < 20 < _green(apart)


def test_the_camera_frames_the_arms(traj):
    from objimp_jax.plant import load_scene

    cam = render.camera_for(load_scene(traj.scene), traj, W / H)
    assert 1.0 < cam.distance < 4.0 and cam.elevation < 0
    pic = _frames(traj, [0])[0]
    lit = pic.max(-1) > 40  # not the black background
    rows, cols = np.flatnonzero(lit.any(1)), np.flatnonzero(lit.any(0))
    assert cols.min() < 0.15 * W and cols.max() > 0.85 * W and rows.max() > 0.8 * H


def test_frames_are_spaced_by_the_frame_rate():
    t = np.arange(0, 3.0001, 0.0017)
    idx = render.frame_indices(t, fps=10)
    assert len(idx) == 31 and idx[-1] == len(t) - 1
    assert np.allclose(np.diff(t[idx[:-1]]), 0.1, atol=0.0017)
    assert len(render.frame_indices(t, fps=10, speed=2.0)) == 16


# Reading the MP4 back starts ffmpeg (fork, exec), which JAX's fork hook warns about.
@pytest.mark.filterwarnings(r"ignore:os\.fork\(\) was called:RuntimeWarning")
def test_objimp_render_writes_gif_mp4_and_png(tmp_path, capsys):
    mask = os.umask(0o022)
    os.umask(mask)
    size = ["--width", str(W), "--height", str(H)]
    assert cli.main(["render", str(DATA), "--out", str(tmp_path / "fig4.gif"), "--fps", "2", *size]) == 0
    assert cli.main(["render", str(DATA), "--out", str(tmp_path / "fig4.mp4"), "--fps", "2", *size]) == 0
    assert cli.main(["render", str(DATA), "--out", str(tmp_path / "fig4.png"), "--time", "1.5", *size]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("render: 7 frames (") and out[0].endswith(f"-> {tmp_path / 'fig4.gif'}")
    from PIL import Image

    with Image.open(tmp_path / "fig4.gif") as g:
        assert g.n_frames == 7 and g.size == (W, H) and g.info["duration"] == 500
    with Image.open(tmp_path / "fig4.png") as p:
        assert p.size == (W, H)
    import imageio.v2 as imageio

    with imageio.get_reader(tmp_path / "fig4.mp4") as r:
        assert r.get_meta_data()["fps"] == 2 and r.get_meta_data()["size"] == (W, H)
    for name in ("fig4.gif", "fig4.mp4", "fig4.png"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~mask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig4.gif", "fig4.mp4", "fig4.png"]


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("objimp: error: ") and "\n" not in err, err
    return err


def test_render_mistakes_are_one_line(tmp_path, capsys, monkeypatch):
    bad = tmp_path / "bad.npz"
    np.savez(bad, t=np.arange(3.0))
    cases = [
        (["render", str(DATA), "--out", str(tmp_path / "v.avi")], "expected a .mp4 or .gif or .png file"),
        (["render", str(DATA), "--out", str(tmp_path)], "is a folder, not a file"),
        (["render", str(DATA), "--out", str(tmp_path / "v.mp4"), "--width", "161"], "an even width and height"),
        (["render", str(DATA), "--out", str(tmp_path / "v.png"), "--time", "9"], "outside the run"),
        (["render", str(bad), "--out", str(tmp_path / "v.gif")], "not a trajectory of objimp reproduce (no q,"),
        (["render", str(tmp_path / "none.npz"), "--out", str(tmp_path / "v.gif")], "not a readable trajectory"),
    ]
    for argv, needle in cases:
        assert cli.main(argv) == 2, argv
        assert needle in _error(capsys), argv
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    assert cli.main(["render", str(DATA), "--out", str(tmp_path / "v.gif")]) == 2
    assert "found no usable OpenGL through MUJOCO_GL=bogus" in _error(capsys)
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(render.ctypes.util, "find_library", lambda name: None)
    assert cli.main(["render", str(DATA), "--out", str(tmp_path / "v.gif")]) == 2
    assert "no OpenGL for offscreen rendering: neither EGL (libEGL) nor OSMesa (libOSMesa)" in _error(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.npz"]


def test_video_of_reproduce_is_checked_before_anything_runs(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    for argv, needle in [
        (["reproduce", "--out", str(out), "--video", str(tmp_path / "v.mp4")], "--video: name one experiment"),
        (["reproduce", "fig4", "--out", str(out), "--video", str(tmp_path / "v.avi")], "expected a .mp4"),
        (["replay", str(tmp_path / "w.json"), "--out", str(out), "--video", str(tmp_path)], "is a folder"),
    ]:
        assert cli.main(argv) == 2
        assert needle in _error(capsys)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(render.ctypes.util, "find_library", lambda name: None)
    assert cli.main(["reproduce", "fig4", "--out", str(out), "--video", str(tmp_path / "v.gif")]) == 2
    assert "no OpenGL" in _error(capsys)
    assert not out.exists() and not list(tmp_path.iterdir())


def _fixture_result():
    """reproduce's result for the fixture's records (the metrics computed from them)."""
    import jax.numpy as jnp

    from objimp_jax import records
    from objimp_jax.experiments import paper, reproduce
    from objimp_jax.plant import load_scene

    with np.load(DATA) as z:
        data = {k: z[k] for k in z.files}
    n = len(data["t"])
    data.setdefault("grasp_wrench_cmd_w", np.zeros_like(data["grasp_wrench_w"]))  # fig4 commands no squeeze
    fields = {f.name: jnp.asarray(data.get(f.name, np.zeros(n))) for f in dataclasses.fields(records.Record)}
    out = records.Rollout(records=records.Record(**fields), diverged=jnp.asarray(False),
                          near_singular=jnp.asarray(False), saturated=jnp.asarray(False))  # fmt: skip
    exp, scene = paper.get("fig4"), load_scene("dual_bar")
    m = reproduce.experiment_metrics(exp, out, scene.nominal.grasps)
    return {"experiment": exp, "scene": scene, "rollout": out, "metrics": m, "engine": "c", "compile_s": 0.0,
            "run_s": 0.0}  # fmt: skip


def test_reproduce_writes_a_trajectory_that_names_its_scene_and_renders(tmp_path):
    from objimp_jax.experiments import reproduce

    reproduce.write_outputs(_fixture_result(), tmp_path / "fig4")
    t = render.load_trajectory(tmp_path / "fig4" / "trajectory.npz")
    assert t.scene == "dual_bar" and t.experiment == "fig4" and t.q.shape == (13, 2, 6)
    assert (tmp_path / "fig4" / "fig4.png").stat().st_size > 1000
    # A trajectory of an older run, without the names, is told by its metrics.json.
    with np.load(tmp_path / "fig4" / "trajectory.npz") as z:
        np.savez(tmp_path / "fig4" / "trajectory.npz", **{k: z[k] for k in z.files if k not in ("scene", "experiment")})
    assert render.load_trajectory(tmp_path / "fig4" / "trajectory.npz").scene == "dual_bar"
    (tmp_path / "fig4" / "metrics.json").write_text(json.dumps({"experiment": "fig4"}))
    with pytest.raises(ObjimpError, match="names no scene"):
        render.load_trajectory(tmp_path / "fig4" / "trajectory.npz")


def test_the_video_of_a_run_is_written_after_it(tmp_path, capsys):
    """What ``reproduce --video`` and ``replay --video`` do once the run's files are written."""
    video = ["--video", str(tmp_path / "fig4.gif"), "--fps", "1", "--width", "96", "--height", "64"]
    args = cli.build_parser().parse_args(["reproduce", "fig4", "--out", str(tmp_path), *video])
    cli._write_video(args, DATA)
    assert capsys.readouterr().out.startswith("video: 4 frames (")
    assert (tmp_path / "fig4.gif").stat().st_size > 1000


def test_the_api_renders_a_run_or_a_trajectory(tmp_path):
    import objimp_jax as oj

    r = oj.render_run(_fixture_result(), str(tmp_path / "run.png"), width=96, height=64)
    assert r["frames"] == 1 and (tmp_path / "run.png").stat().st_size > 500
    r = oj.render_run(str(DATA), str(tmp_path / "traj.gif"), fps=1, width=96, height=64)
    assert r["frames"] == 4 and r["gl"] in render.GL_BACKENDS
