"""Offscreen videos of MuJoCo C replays of jumps: MP4 (GIF as the fallback), 640x480 by default.

Each jump is replayed in MuJoCo C (``mujoco_c.steps``) on the unchanged physics model, and its
states are then drawn on a *render copy* of the model: the same MJCF compiled through
``mujoco.MjSpec`` with visual-only additions (a sky gradient, a floor checker with grid lines,
lights, robot colours, an offscreen buffer of the video size). The copy adds no body, joint or
geom, so the physics never sees it (``tests/test_render.py`` checks that stepping it gives the
same trajectory). On top of the scene: the target (a translucent green sphere on a pole), the
landing platform (a translucent ghost until it rises at the apex), the CoM and its trail, a
camera that follows the robot and keeps the target in frame, and a caption band with the
target and the RPE of the replay, drawn with matplotlib's Agg text renderer.

The GL backend of ``mujoco.Renderer`` is fixed when ``mujoco`` is first imported (it reads
MUJOCO_GL then), and any ``Monopod`` means mujoco is already imported, so the backend could not
be chosen at call time through it. This module therefore draws with MuJoCo's own offscreen
pipeline (``mjv_updateScene``, ``mjr_render``, ``mjr_readPixels``) on a GL context of the
backend it picks itself: the ``backend`` argument, else MUJOCO_GL if it names one, else EGL
when libEGL is present (GPU, or Mesa's software EGL) and OSMesa otherwise. PyOpenGL binds one
platform per process, so one process can render with one backend only.
"""

from __future__ import annotations

import ctypes.util
import importlib
import math
import os
import warnings
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from jumpjax.jump import episode
from jumpjax.jump.config import SimParams
from jumpjax.jump.mujoco_c import numpy_params, steps
from jumpjax.robot import kinematics
from jumpjax.robot.description import MJCF_PATH
from jumpjax.task import metrics

BACKENDS = ("egl", "osmesa", "glfw")
WIDTH, HEIGHT = 640, 480
SPEED = 0.5  # simulated seconds per second of video: half-speed slow motion
TARGET_RADIUS = 0.025  # [m], the sphere at the target CoM
TARGET_RGBA = np.array([0.1, 0.85, 0.25, 0.45], dtype=np.float32)
POLE_RGBA = np.array([0.1, 0.6, 0.2, 0.6], dtype=np.float32)
COM_RGBA = np.array([1.0, 0.8, 0.0, 1.0], dtype=np.float32)
GHOST_RGBA = np.array([0.2, 0.5, 0.85, 0.3], dtype=np.float32)
ROBOT_RGBA = {"trunk": (0.18, 0.22, 0.32, 1.0), "upper": (0.95, 0.5, 0.1, 1.0),
              "lower": (0.98, 0.68, 0.25, 1.0), "foot": (0.15, 0.15, 0.18, 1.0)}
SKY_HORIZON = [0.72, 0.83, 0.95]
CAPTION_BG, CAPTION_FG = (0.08, 0.1, 0.14), "white"
MIN_DISTANCE = 0.9  # [m] camera distance at least: the robot never fills the frame
MARGIN = 1.35  # the framed points span at most 1 / MARGIN of the picture


class NoGLBackend(RuntimeError):
    """No OpenGL context could be created with the chosen backend."""


def gl_backend(backend=None):
    """The backend to render with: the argument, else MUJOCO_GL, else egl if libEGL exists, else osmesa."""
    backend = (backend or os.environ.get("MUJOCO_GL", "")).lower().strip()
    if backend in BACKENDS:
        return backend
    if backend:
        raise ValueError(f"unknown GL backend {backend!r}; expected one of {BACKENDS}")
    return "egl" if ctypes.util.find_library("EGL") else "osmesa"


def _gl_context(backend, width, height):
    """A current GL context of the backend, or NoGLBackend saying why not."""
    try:
        context = importlib.import_module(f"mujoco.{backend}").GLContext(width, height)
        context.make_current()
    except Exception as error:  # missing library, no display/device, PyOpenGL platform clash
        hint = " (Debian: apt-get install libosmesa6)" if backend == "osmesa" else ""
        raise NoGLBackend(f"cannot create an OpenGL context with {backend}{hint}: {error!r}") from error
    return context


def render_model(monopod, width=WIDTH, height=HEIGHT) -> mujoco.MjModel:
    """The monopod's MJCF with visual-only decorations and an offscreen buffer of width x height.

    Adds textures, materials and lights, recolours geoms and sets visual settings; adds no body,
    joint or geom. The settings ``Monopod`` changes on its model (platform size, friction cone,
    contact pairs) are copied over, so the copy would also step like ``monopod.model``.
    """
    spec = mujoco.MjSpec.from_file(MJCF_PATH)
    visual = spec.visual
    visual.global_.offwidth, visual.global_.offheight = width, height
    visual.headlight.ambient = [0.4, 0.4, 0.4]
    visual.headlight.diffuse = [0.5, 0.5, 0.5]
    visual.headlight.specular = [0.1, 0.1, 0.1]
    visual.rgba.haze = visual.rgba.fog = [*SKY_HORIZON, 1.0]
    visual.map.fogstart, visual.map.fogend = 4.0, 10.0  # in units of the model's extent (0.64 m)
    visual.quality.shadowsize = 2048
    visual.quality.offsamples = 4
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.3, 0.5, 0.82], rgb2=SKY_HORIZON, width=512, height=3072)
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, mark=mujoco.mjtMark.mjMARK_EDGE,
                     rgb1=[0.9, 0.91, 0.92], rgb2=[0.8, 0.82, 0.84], markrgb=[0.5, 0.54, 0.6],
                     width=512, height=512)
    floor = spec.add_material(name="grid", texrepeat=[5.0, 5.0], texuniform=True, reflectance=0.06)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"  # 10 cm squares
    ground = spec.geom("ground")
    ground.material, ground.rgba = "grid", [1.0, 1.0, 1.0, 1.0]
    for light in spec.lights:  # the MJCF's light: a key light with soft shadows
        light.diffuse, light.specular, light.castshadow = [0.7, 0.7, 0.7], [0.2, 0.2, 0.2], True
    spec.worldbody.add_light(name="fill", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                             pos=[0.0, 1.5, 2.0], dir=[0.0, -0.6, -1.0], diffuse=[0.25, 0.25, 0.25],
                             specular=[0.0, 0.0, 0.0], castshadow=False)
    for geom in spec.geoms:
        if geom.name == "trunk":
            geom.rgba = ROBOT_RGBA["trunk"]
        elif geom.name == "foot":
            geom.rgba = ROBOT_RGBA["foot"]
        elif geom.type == mujoco.mjtGeom.mjGEOM_CAPSULE:
            geom.rgba = ROBOT_RGBA["upper" if geom.parent.name == "lf_upper_leg" else "lower"]
    model = spec.compile()
    source = monopod.model
    for name in ("nq", "nv", "nu", "nbody", "njnt", "ngeom", "nmocap", "npair"):
        if getattr(model, name) != getattr(source, name):
            raise RuntimeError(f"render copy differs from the model in {name}")
    model.geom_size[:] = source.geom_size
    model.geom_size[model.geom("ground").id, :2] = 20.0  # a plane collides as infinite: size is drawing only
    model.geom_rbound[:] = source.geom_rbound
    model.geom_aabb[:] = source.geom_aabb
    model.opt.cone = source.opt.cone
    model.pair_friction[:] = source.pair_friction
    model.pair_solref[:] = source.pair_solref
    return model


class _State(NamedTuple):
    time: float
    qpos: np.ndarray
    mocap_pos: np.ndarray


def _replay(monopod, params, target, action, every):
    """States of one MuJoCo C jump every ``every`` steps (and the last), and its JumpRecord."""
    stepper = steps(monopod, params, target, action, every)
    states = []
    while True:
        try:
            data = next(stepper)
        except StopIteration as end:
            return states, end.value
        states.append(_State(float(data.time), data.qpos.copy(), data.mocap_pos.copy()))


def _smooth(values, sigma):
    """Gaussian smoothing along axis 0 with edge padding (sigma in frames)."""
    values = np.asarray(values, dtype=np.float64)
    if sigma <= 0 or len(values) < 2:
        return values
    radius = int(3 * sigma)
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.concatenate([values[:1].repeat(radius, 0), values, values[-1:].repeat(radius, 0)])
    return np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(values.shape[1])], axis=1)


def _camera_path(points, heading, fovy, aspect, sigma):
    """Cameras following framed points (F, P, 3): a side view across ``heading`` (rad), tilted
    down, aimed at the centre of the points and, with perspective, far enough back that each
    frame's points fill at most 1 / MARGIN of the picture; smoothed in time (sigma in frames)."""
    azimuth = math.degrees(heading) + 90.0 - 15.0  # across the jump, a little from the front
    elevation = -12.0
    az, el = math.radians(azimuth), math.radians(elevation)
    forward = np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), math.sin(el)])
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    lookat = _smooth((points.min(axis=1) + points.max(axis=1)) / 2, sigma)
    rel = points - lookat[:, None, :]
    tan_up = math.tan(math.radians(fovy) / 2) / MARGIN
    # a point at rel is in view when |rel . up| <= tan_up (distance + rel . forward), same across
    needed = np.maximum(np.abs(rel @ up) / tan_up, np.abs(rel @ right) / (aspect * tan_up)) - rel @ forward
    distance = np.maximum(MIN_DISTANCE, needed.max(axis=1))
    radius = int(3 * sigma)  # widen before smoothing, so that smoothing never cuts a frame short
    padded = np.concatenate([distance[:1].repeat(radius), distance, distance[-1:].repeat(radius)])
    distance = np.array([padded[i:i + 2 * radius + 1].max() for i in range(len(distance))])
    distance = _smooth(distance[:, None], sigma)[:, 0]
    cameras = []
    for point, far in zip(lookat, distance):
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = point
        camera.distance, camera.azimuth, camera.elevation = far, azimuth, elevation
        cameras.append(camera)
    return cameras


def _add_geom(scene, kind, size, position, rgba, rotation=None):
    """Appends a decoration geom to an updated scene (after mjv_updateScene, before mjr_render)."""
    if scene.ngeom >= scene.maxgeom:
        raise RuntimeError("scene is full: cannot add a decoration")
    rotation = np.eye(3) if rotation is None else rotation
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, np.asarray(size, dtype=np.float64),
                        np.asarray(position, dtype=np.float64), rotation.ravel(), np.asarray(rgba, np.float32))
    scene.ngeom += 1
    return scene.geoms[scene.ngeom - 1]


def _add_marker(scene, position):
    """The target: a translucent green sphere at position."""
    return _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [TARGET_RADIUS, 0.0, 0.0], position, TARGET_RGBA)


def _add_segment(scene, start, end, radius, rgba):
    """A capsule from start to end."""
    geom = _add_geom(scene, mujoco.mjtGeom.mjGEOM_CAPSULE, [radius, 0.0, 0.0], start, rgba)
    mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, radius,
                         np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64))


def _decorate(scene, target, platform, platform_size, ghost, trail):
    """Target on its pole, the ghost platform (until the real one is up), the CoM and its trail."""
    _add_marker(scene, target)
    _add_segment(scene, [target[0], target[1], 0.0], target - [0.0, 0.0, TARGET_RADIUS], 0.002, POLE_RGBA)
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_CYLINDER, [0.03, 0.0005, 0.0], [target[0], target[1], 0.0005], POLE_RGBA)
    if ghost:
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, platform_size, platform, GHOST_RGBA)
    stride = max(1, -(-len(trail) // (scene.maxgeom - scene.ngeom - 2)))
    trail = trail[::stride] + ([trail[-1]] if (len(trail) - 1) % stride else [])
    for a, b in zip(trail[:-1], trail[1:]):
        _add_segment(scene, a, b, 0.003, COM_RGBA * [1, 1, 1, 0.7])
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [0.012, 0.0, 0.0], trail[-1], COM_RGBA)


def _text_image(text, width, height, fontsize, align="left", fit=False):
    """White text on the caption colour, (height, width, 3) uint8, through matplotlib's Agg
    renderer; with ``fit``, cropped to the text (plus a margin) on the side it is aligned to."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(width / 100, height / 100), dpi=100)
    figure.patch.set_facecolor(CAPTION_BG)
    pad = 0.5 * fontsize * 100 / 72  # half an em, in pixels
    x = pad / width if align == "left" else 1 - pad / width
    label = figure.text(x, 0.5, text, color=CAPTION_FG, fontsize=fontsize, ha=align, va="center",
                        family="DejaVu Sans")
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    pixels = np.asarray(canvas.buffer_rgba())[..., :3]
    if fit:
        box = label.get_window_extent(canvas.get_renderer())
        pixels = pixels[:, max(0, int(box.x0 - pad)):] if align == "right" else pixels[:, :int(box.x1 + pad) + 1]
    return pixels.copy()


def caption(index, count, target, rpe):
    """The caption of jump index (0-based) of count: target and RPE."""
    x, y, z = (float(v) for v in target)
    return f"Jump {index + 1}/{count}    target ({x:+.2f}, {y:+.2f}, {z:.2f}) m    RPE {100 * float(rpe):.1f} %"


def caption_height(height):
    """Height in pixels of the caption bar above the scene in a frame `height` pixels tall."""
    return max(12, round(height / 12))


def _outcome(record):
    for flag, text in (("nonfinite", "non-finite state"), ("aborted", "aborted: target out of reach"),
                       ("singular", "singular leg"), ("touchdown", "touchdown"), ("timeout", "timeout")):
        if bool(getattr(record, flag)):
            return text
    return "end"


def _speed_label(every, fps):
    speed = every * episode.DT * fps
    return "real time" if abs(speed - 1) < 0.05 else f"{speed:.1f}x speed"


def _film(monopod, model, params, jumps, render_context, width, height, every, fps, lead, hold):
    """Frames (H, W, 3) uint8 of every jump, and their records, on the current GL context: a
    caption bar on top, the scene below it, a translucent status label in its lower right corner."""
    data = mujoco.MjData(model)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, render_context)
    scene, option = mujoco.MjvScene(model, maxgeom=1000), mujoco.MjvOption()
    scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = True  # the floor fades into the horizon
    band = caption_height(height)
    rect = mujoco.MjrRect(0, 0, width, height - band)
    fontsize = 0.42 * band * 72 / 100
    framed = [model.body(name).id for name in ("base_link", "lf_lower_leg", "lf_foot")]
    platform_size = monopod.model.geom_size[monopod.model.geom("platform").id]
    c0 = np.asarray(monopod.cfg.c0, dtype=np.float64)
    frames, records = [], []
    for index, (target, action) in enumerate(jumps):
        target = np.asarray(target, dtype=np.float64)
        states, record = _replay(monopod, params, target, action, every)
        records.append(record)
        rpe = metrics.rpe(np.asarray(record.c_end, dtype=np.float64), target, c0)
        title = _text_image(caption(index, len(jumps), target, rpe), width, band, fontsize)
        platform = episode.platform_position(np, monopod.robot, target)
        points, coms = [], []
        for state in states:
            data.qpos[:], data.mocap_pos[:] = state.qpos, state.mocap_pos
            mujoco.mj_kinematics(model, data)
            coms.append(kinematics.com(np, monopod.geometry, state.qpos, np.zeros_like(state.qpos))[0])
            points.append([*data.xpos[framed], target, platform, [target[0], target[1], 0.0]])  # copies
        line = target[:2] - c0[:2]
        heading = math.atan2(line[1], line[0]) if np.linalg.norm(line) > 0.05 else 0.0
        cameras = _camera_path(np.asarray(points), heading, model.vis.global_.fovy, width / (height - band),
                               sigma=0.15 * fps)
        schedule = [0] * lead + list(range(len(states))) + [len(states) - 1] * hold
        for n, k in enumerate(schedule):
            state = states[k]
            data.qpos[:], data.mocap_pos[:] = state.qpos, state.mocap_pos
            mujoco.mj_kinematics(model, data)
            mujoco.mjv_updateScene(model, data, option, None, cameras[k], mujoco.mjtCatBit.mjCAT_ALL, scene)
            ghost = not np.allclose(state.mocap_pos[0], platform)
            _decorate(scene, target, platform, platform_size, ghost, coms[:k + 1])
            mujoco.mjr_render(rect, scene, render_context)
            pixels = np.empty((height - band, width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(pixels, None, rect, render_context)
            status = f"MuJoCo C   t = {state.time:.2f} s   {_speed_label(every, fps)}"
            if n >= lead + len(states) - 1:
                status = f"{_outcome(record)}   {status}"
            label = _text_image(status, width, round(0.7 * band), 0.75 * fontsize, align="right", fit=True)
            scene_pixels = np.flipud(pixels)  # GL rows run bottom-up
            corner = scene_pixels[-label.shape[0]:, -label.shape[1]:]
            corner[:] = (0.35 * corner + 0.65 * label).astype(np.uint8)
            frames.append(np.concatenate([title, scene_pixels]))
    return frames, records


def _write_video(frames, out_path, fps):
    """MP4 through imageio-ffmpeg when out_path ends in .mp4 and ffmpeg is available, else a GIF
    through Pillow at out_path with the suffix .gif. Returns the written path."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if out_path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg

            imageio_ffmpeg.get_ffmpeg_exe()
        except (ImportError, RuntimeError):  # not installed, or no ffmpeg binary
            pass
        else:
            height, width = frames[0].shape[:2]
            # libx264's yuv420p needs even sizes: macro_block_size=2 pads odd ones
            writer = imageio_ffmpeg.write_frames(str(out_path), (width, height), fps=fps, quality=8,
                                                 macro_block_size=2)
            with warnings.catch_warnings():  # JAX warns at any fork; ffmpeg's is a fork-exec
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
                writer.send(None)
            for frame in frames:
                writer.send(np.ascontiguousarray(frame))
            writer.close()
            return out_path
    from PIL import Image

    out_path = out_path.with_suffix(".gif")
    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(out_path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return out_path


def render_jumps(monopod, jumps, out_path, width=WIDTH, height=HEIGHT, fps=30, backend=None,
                 params: SimParams = SimParams(), hold=1.0, lead=0.5, speed=SPEED):
    """Renders MuJoCo C replays of jumps [(target (3,), action (5,)), ...] into one video.

    The jumps come in sequence, each with its caption (target, RPE of this replay): its first
    frame held for `lead` seconds, then the jump at `speed` (simulated seconds per video second),
    then its last frame held for `hold` seconds. Writes MP4 when out_path ends in .mp4 and
    imageio-ffmpeg is installed, else a GIF next to it (same stem). Returns (written path,
    [JumpRecord per jump]).
    """
    if not jumps:
        raise ValueError("no jumps to render")
    if width < 16 or height < 16:
        raise ValueError(f"video size {width}x{height} is too small")
    if not speed > 0 or not fps > 0:
        raise ValueError(f"speed and fps must be positive, got {speed} and {fps}")
    every = max(1, round(speed / (fps * episode.DT)))
    model = render_model(monopod, width, height)
    context = _gl_context(gl_backend(backend), width, height)
    try:
        render_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        try:
            frames, records = _film(monopod, model, numpy_params(params), jumps, render_context, width,
                                    height, every, fps, round(lead * fps), round(hold * fps))
        finally:
            render_context.free()
    finally:
        context.free()
    return _write_video(frames, out_path, fps), records
