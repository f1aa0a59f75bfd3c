"""Videos and stills of a run: the arms and the object moving, drawn by MuJoCo's renderer.

A trajectory (``trajectory.npz`` as ``objimp reproduce`` and ``objimp replay`` write it)
holds per record the arms' joints ``q``, the object's pose and its command, the grasp
points and the wrenches at them, and the name of its scene. Each frame sets the scene's
MuJoCo state from it: the arm joints from ``q``, the object's free joint from its pose;
joints the trajectory does not record (a scale's pan, the slides of frictionless
contacts) stay at the scene's home. On top of the scene (``mjvScene`` user geoms) go the
commanded pose of the object as a translucent green ghost and the wrist forces as orange
arrows at the grasp points. The camera frames every body of the scene over the whole
run, looking across the line between the first two arms' bases.

OpenGL: MuJoCo's ``Renderer`` (``mujoco.Renderer``) draws offscreen through the platform
``MUJOCO_GL`` names; where it is not set, through EGL if Mesa's or a GPU driver's EGL
library is found, else OSMesa (:func:`gl_backend`); where neither is, one
:class:`~objimp_jax.errors.ObjimpError` says so. Files: ``.mp4`` (H.264 through
imageio-ffmpeg), ``.gif`` (imageio with Pillow) or ``.png`` (one still), written atomically.
"""

from __future__ import annotations

import copy
import ctypes.util
import dataclasses
import importlib
import io
import json
import os
import pathlib
import time
import warnings
import zipfile
from collections.abc import Iterator
from typing import Any

import numpy as np

from objimp_jax import outputs, progress
from objimp_jax.errors import ObjimpError

FORMATS = (".mp4", ".gif", ".png")
GL_BACKENDS = ("egl", "osmesa")
_GL_LIBRARY = {"egl": "EGL", "osmesa": "OSMesa"}
GHOST_RGBA = (0.1, 0.85, 0.3, 0.35)
ARROW_RGBA = (1.0, 0.5, 0.0, 1.0)
ARROW_WIDTH = 0.02  # m
# m: the distance from tail to tip given for the largest wrist force of the run (the default
# scale). MuJoCo 4.0 draws a connector arrow at half that distance (measured), so the
# legend states the force, not a length per newton.
ARROW_PEAK = 0.5
GHOST_INFLATE = 1.03  # the ghost a little larger than the object, so that it shows where they coincide
ELEVATION = -20.0  # degrees
FIELDS = ("t", "q", "obj_pos", "obj_quat", "obj_pos_cmd", "obj_quat_cmd", "grasp_pos_w", "grasp_wrench_w")


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """What a video needs of a run, one record per arm tick (leading axis T).

    Attributes:
      scene: the scene's name (:func:`objimp_jax.plant.load_scene`).
      t: (T,) s.
      q: (T, k, 6) arm joint angles, rad.
      obj_pos, obj_pos_cmd: (T, 3) the object's position and its command, world, m.
      obj_quat, obj_quat_cmd: (T, 4) its orientation and the command, ``[w, x, y, z]``.
      grasp_pos_w: (T, k, 3) the grasp points, world, m.
      grasp_wrench_w: (T, k, 6) the hands' wrenches at them, world axes, ``[f; τ]``.
      experiment: the experiment's name, where known (written in the frames' corner).
    """

    scene: str
    t: np.ndarray
    q: np.ndarray
    obj_pos: np.ndarray
    obj_quat: np.ndarray
    obj_pos_cmd: np.ndarray
    obj_quat_cmd: np.ndarray
    grasp_pos_w: np.ndarray
    grasp_wrench_w: np.ndarray
    experiment: str = ""


def trajectory_of(scene: str, records: Any, experiment: str = "") -> Trajectory:
    """The :class:`Trajectory` of one world's records (a :class:`objimp_jax.records.Record`)."""
    return Trajectory(scene, **{f: np.asarray(getattr(records, f), float) for f in FIELDS}, experiment=experiment)


def load_trajectory(path: str | pathlib.Path) -> Trajectory:
    """Read a ``trajectory.npz``; its scene is the one stored in it, else the one its
    ``metrics.json`` beside it names.

    Raises:
      ObjimpError: the file cannot be read, lacks a field, or names no scene.
    """
    p = pathlib.Path(path)
    try:
        with open(p, "rb") as f, np.load(f) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        raise ObjimpError(f"{p}: not a readable trajectory ({type(e).__name__}: {e})") from None
    missing = [f for f in FIELDS if f not in data]
    if missing:
        raise ObjimpError(f"{p}: not a trajectory of objimp reproduce (no {', '.join(missing)})")
    names = {k: str(data[k]) for k in ("scene", "experiment") if k in data}
    if "scene" not in names:  # a trajectory written before it named its scene: its metrics.json
        try:
            doc = json.loads((p.parent / "metrics.json").read_text())
            names = {"scene": str(doc["scene"]), "experiment": str(doc.get("experiment", ""))}
        except (OSError, ValueError, KeyError, TypeError):
            raise ObjimpError(f"{p}: names no scene, and no metrics.json beside it does") from None
    return Trajectory(**names, **{f: np.asarray(data[f], float) for f in FIELDS})


# ------------------------------------------------------------------------------ OpenGL


def gl_backend() -> str:
    """The OpenGL platform of MuJoCo's offscreen renderer: ``MUJOCO_GL`` where set, else
    ``"egl"`` where an EGL library is found, else ``"osmesa"`` where OSMesa is.

    Raises:
      ObjimpError: neither is found (and ``MUJOCO_GL`` is not set).
    """
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return chosen
    for name in GL_BACKENDS:
        if ctypes.util.find_library(_GL_LIBRARY[name]):
            return name
    raise ObjimpError(
        "no OpenGL for offscreen rendering: neither EGL (libEGL) nor OSMesa (libOSMesa) was found; install "
        "Mesa's EGL (e.g. the libegl1 package) or OSMesa (libosmesa6), or set MUJOCO_GL"
    )


def _use_gl(backend: str) -> None:
    """Point MuJoCo's renderer at ``backend``. MuJoCo reads ``MUJOCO_GL`` once, when
    ``mujoco`` is imported; where that chose another platform, its GL-context module is
    read again with the new setting (PyOpenGL follows ``PYOPENGL_PLATFORM``, which MuJoCo's
    EGL and OSMesa modules set where nothing else has)."""
    os.environ["MUJOCO_GL"] = backend
    gl_context = importlib.import_module("mujoco.rendering.classic.gl_context")
    if getattr(getattr(gl_context, "GLContext", None), "__module__", "") != f"mujoco.{backend}":
        importlib.reload(gl_context)


def _renderer(model: Any, width: int, height: int) -> Any:
    """A ``mujoco.Renderer`` of ``width`` x ``height`` pixels (on a copy of ``model`` whose
    offscreen buffer is grown to fit), or one ObjimpError naming the platform that failed."""
    import mujoco

    backend = gl_backend()
    m = copy.deepcopy(model)
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
    try:
        _use_gl(backend)
        return mujoco.Renderer(m, height, width)
    except Exception as e:  # ImportError, RuntimeError, mujoco.FatalError, PyOpenGL's errors: no usable OpenGL
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        other = [b for b in GL_BACKENDS if b != backend]
        raise ObjimpError(
            f"MuJoCo's renderer found no usable OpenGL through MUJOCO_GL={backend} ({type(e).__name__}: {first}); "
            f"try MUJOCO_GL={other[0] if other else 'egl'}"
        ) from None


def check_renderer() -> str:
    """Start MuJoCo's renderer once (a tiny scene), so that a missing OpenGL is reported
    before a run is simulated; the OpenGL platform in use."""
    import mujoco

    _renderer(mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>"), 16, 16).close()
    return gl_backend()


def check_video_path(path: str | pathlib.Path, what: str = "--out", width: int = 640, height: int = 480):
    """Refuse a video path before anything runs: a folder, another suffix than
    :data:`FORMATS`, an unwritable place, an ``.mp4`` without imageio-ffmpeg or with an
    odd size (H.264 wants even sides). Returns the path."""
    p = outputs.check_output_file(path, FORMATS, what)
    if width < 16 or height < 16:
        raise ObjimpError(f"{what} {p}: the frame must be at least 16 x 16 pixels, got {width} x {height}")
    if p.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ObjimpError(
                f"{what} {p}: writing MP4 needs imageio-ffmpeg (pip install 'objimp-jax[video]'); "
                "a .gif needs nothing more"
            ) from None
        if width % 2 or height % 2:
            raise ObjimpError(f"{what} {p}: an MP4 needs an even width and height, got {width} x {height}")
    return p


# ------------------------------------------------------------------------------ frames


def _rot(quat: np.ndarray) -> np.ndarray:
    import mujoco

    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, float) / np.linalg.norm(quat))
    return mat.reshape(3, 3)


def camera_for(scene: Any, traj: Trajectory, aspect: float = 4 / 3, samples: int = 6) -> Any:
    """A free camera that frames the scene's moving bodies over the run: it looks at the
    centre of their geoms' bounding box (at ``samples`` instants), across the line from the
    first arm's base to the second's, :data:`ELEVATION` degrees down, from just far enough
    that every corner of the box is in a picture of width / height ``aspect``."""
    import mujoco

    m = scene.model
    d = mujoco.MjData(m)
    moving = np.flatnonzero(m.geom_bodyid != 0)  # the world body's geoms (the floor) are not framed
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for i in np.linspace(0, len(traj.t) - 1, samples).round().astype(int):
        _pose(scene, d, traj, i)
        r = m.geom_rbound[moving][:, None]
        lo = np.minimum(lo, np.min(d.geom_xpos[moving] - r, axis=0))
        hi = np.maximum(hi, np.max(d.geom_xpos[moving] + r, axis=0))
    bases = [int(m.jnt_bodyid[np.flatnonzero(m.jnt_qposadr == arm.qpos_adr[0])[0]]) for arm in scene.arms]
    _pose(scene, d, traj, 0)
    across = d.xpos[bases[1]] - d.xpos[bases[0]] if len(bases) > 1 else np.array([1.0, 0.0, 0.0])
    az, el = np.arctan2(across[1], across[0]) + np.pi / 2, np.radians(ELEVATION)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    centre = (lo + hi) / 2
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    tan_y = np.tan(np.radians(m.vis.global_.fovy) / 2)
    need = np.maximum(np.abs(corners @ up) / tan_y, np.abs(corners @ right) / (aspect * tan_y)) - corners @ forward
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = centre
    cam.distance = 1.05 * float(np.max(need))
    cam.azimuth, cam.elevation = float(np.degrees(az)), ELEVATION
    return cam


def _pose(scene: Any, d: Any, traj: Trajectory, i: int) -> None:
    """``d`` at record ``i`` of ``traj`` (see the module docstring), kinematics computed."""
    import mujoco

    d.qpos[:] = scene.home_qpos
    for a, arm in enumerate(scene.arms):
        d.qpos[arm.qpos_adr] = traj.q[i, a]
    adr = scene.obj_qpos_adr
    d.qpos[adr : adr + 3] = traj.obj_pos[i]
    d.qpos[adr + 3 : adr + 7] = traj.obj_quat[i]
    mujoco.mj_kinematics(scene.model, d)
    mujoco.mj_camlight(scene.model, d)


def _add_geom(scn: Any) -> Any:
    if scn.ngeom >= scn.maxgeom:
        return None
    scn.ngeom += 1
    return scn.geoms[scn.ngeom - 1]


def add_ghost(scn: Any, scene: Any, pos: np.ndarray, quat: np.ndarray) -> int:
    """The object's geoms at the pose ``pos``, ``quat`` (the command), translucent, as user
    geoms of ``scn``; primitive shapes only (a mesh has no ghost). The number added."""
    import mujoco

    m = scene.model
    R = _rot(quat)
    n = 0
    for g in np.flatnonzero(m.geom_bodyid == scene.obj_body):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH or (geom := _add_geom(scn)) is None:
            continue
        p = np.asarray(pos, float) + R @ m.geom_pos[g]
        mat = R @ _rot(m.geom_quat[g])
        mujoco.mjv_initGeom(geom, int(m.geom_type[g]), m.geom_size[g] * GHOST_INFLATE, p, mat.ravel(),
                            np.asarray(GHOST_RGBA, np.float32))  # fmt: skip
        n += 1
    return n


def add_force_arrows(scn: Any, grasp_pos: np.ndarray, wrench: np.ndarray, scale: float) -> int:
    """An arrow per arm from its grasp point along its force, as user geoms of ``scn``: a
    connector (``mjv_connector``) from the point ``p`` to ``p + scale f`` (``scale`` m per N;
    MuJoCo 4.0 draws such an arrow at half that length, measured). The number added."""
    import mujoco

    n = 0
    for p, f in zip(np.asarray(grasp_pos, float), np.asarray(wrench, float)[:, :3], strict=True):
        if np.linalg.norm(f) * scale < 1e-4 or (geom := _add_geom(scn)) is None:
            continue
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                            np.asarray(ARROW_RGBA, np.float32))  # fmt: skip
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, ARROW_WIDTH, p, p + scale * f)
        n += 1
    return n


def frame_indices(t: np.ndarray, fps: float, speed: float = 1.0) -> np.ndarray:
    """The record shown in each frame: frames ``1 / fps`` s of video apart, ``speed`` s of
    the run per s of video, the last record included."""
    t = np.asarray(t, float)
    times = np.arange(t[0], t[-1] + 1e-12, speed / fps)
    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
    return idx if idx[-1] == len(t) - 1 else np.append(idx, len(t) - 1)


def frames(
    traj: Trajectory,
    indices: np.ndarray,
    width: int = 640,
    height: int = 480,
    force_scale: float | None = None,
    label: str = "",
    caption: bool = True,
) -> Iterator[np.ndarray]:
    """(height, width, 3) uint8 pictures of the records ``indices`` of ``traj`` (see the
    module docstring); ``force_scale`` m per N of the arrows (default: the run's largest
    wrist force drawn :data:`ARROW_PEAK` long); with ``caption``, ``label``, the time and a
    legend in the top left corner."""
    import mujoco

    from objimp_jax.plant import load_scene

    scene = load_scene(traj.scene)
    peak = float(np.max(np.linalg.norm(traj.grasp_wrench_w[..., :3], axis=-1), initial=0.0))
    if force_scale is None:
        force_scale = ARROW_PEAK / peak if peak > 0 else 0.0
    cam = camera_for(scene, traj, width / height)
    renderer = _renderer(scene.model, width, height)
    d = mujoco.MjData(scene.model)
    try:
        for i in indices:
            _pose(scene, d, traj, int(i))
            renderer.update_scene(d, camera=cam)
            add_ghost(renderer.scene, scene, traj.obj_pos_cmd[i], traj.obj_quat_cmd[i])
            add_force_arrows(renderer.scene, traj.grasp_pos_w[i], traj.grasp_wrench_w[i], force_scale)
            img = renderer.render()
            yield (
                _caption(img, f"{label}  t = {traj.t[i]:.2f} s".strip(), peak if force_scale else 0.0)
                if caption
                else img
            )
    finally:
        renderer.close()


def _caption(img: np.ndarray, text: str, peak_force: float) -> np.ndarray:
    """``img`` with ``text`` and the legend in its top left corner."""
    from PIL import Image, ImageDraw

    pic = Image.fromarray(img)
    draw = ImageDraw.Draw(pic)
    legend = "green: commanded pose; orange: wrist forces"
    if peak_force > 0:
        legend += f" (length by force, largest {peak_force:.3g} N)"
    for y, line in ((6, text), (20, legend)):
        draw.text((8, y), line, fill=(255, 255, 255), stroke_width=2, stroke_fill=(0, 0, 0))
    return np.asarray(pic)


def _video_writer(path: pathlib.Path, fps: float) -> Any:
    """imageio's writer of an ``.mp4`` (H.264, yuv420p, through imageio-ffmpeg) or a looping ``.gif``."""
    import imageio.v2 as imageio

    if path.suffix.lower() == ".mp4":
        return imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", quality=7, pixelformat="yuv420p",
                                  macro_block_size=1, ffmpeg_log_level="error")  # fmt: skip
    return imageio.get_writer(path, format="GIF", duration=1000.0 / fps, loop=0)


def render(
    trajectory: Trajectory | str | pathlib.Path,
    out: str | pathlib.Path,
    fps: float = 30.0,
    width: int = 640,
    height: int = 480,
    speed: float = 1.0,
    at: float | None = None,
    force_scale: float | None = None,
    label: str = "",
) -> dict[str, Any]:
    """Render ``trajectory`` (or the ``trajectory.npz`` at that path) into ``out``: a video
    (``.mp4``, ``.gif``) of the whole run at ``fps`` frames per s and ``speed`` times real
    time, or (``.png``) the still at ``at`` s (default: the end). Written atomically; one
    progress bar. Returns what was done: ``frames``, ``render_s`` (the wall time of
    drawing, with the renderer's start and the encoding), ``s_per_frame``, ``bytes``, ``gl``
    (the OpenGL platform) and ``path``.

    Raises:
      ObjimpError: a bad option, output path or trajectory, or no usable OpenGL.
    """
    if not fps > 0 or not speed > 0:
        raise ObjimpError(f"--fps and --speed must be positive, got {fps} and {speed}")
    out = check_video_path(out, width=width, height=height)
    traj = trajectory if isinstance(trajectory, Trajectory) else load_trajectory(trajectory)
    if out.suffix.lower() == ".png":
        t_at = traj.t[-1] if at is None else float(at)
        if not traj.t[0] <= t_at <= traj.t[-1]:
            raise ObjimpError(f"--time {t_at}: outside the run ({traj.t[0]:.3g} to {traj.t[-1]:.3g} s)")
        idx = np.asarray([min(int(np.searchsorted(traj.t, t_at, side="right")) - 1, len(traj.t) - 1)])
    else:
        idx = frame_indices(traj.t, fps, speed)
    t0 = time.perf_counter()
    drawn = 0
    with progress.Bar(len(idx), "render", "frame") as bar, outputs.atomic_path(out) as tmp:
        pictures = frames(traj, idx, width, height, force_scale, label)
        if out.suffix.lower() == ".png":
            from PIL import Image

            buf = io.BytesIO()
            Image.fromarray(next(pictures)).save(buf, format="png", optimize=True)
            pictures.close()
            tmp.write_bytes(buf.getvalue())
            drawn = 1
            bar.update()
        else:
            with warnings.catch_warnings():
                # The MP4 encoder is a child process (fork, then exec of ffmpeg at once), which
                # JAX's fork hook warns about: it holds no JAX state, so the warning does not apply.
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
                with _video_writer(tmp, fps) as writer:
                    for pic in pictures:
                        writer.append_data(pic)
                        drawn += 1
                        bar.update()
    render_s = time.perf_counter() - t0
    return {"frames": drawn, "render_s": render_s, "s_per_frame": render_s / max(drawn, 1),
            "bytes": out.stat().st_size, "gl": gl_backend(), "path": str(out)}  # fmt: skip
