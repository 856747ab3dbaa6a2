"""Offscreen videos of MuJoCo C replays of jumps, with the target marked.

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
import os
from pathlib import Path

import mujoco
import numpy as np

from jumpjax.jump import episode
from jumpjax.jump.config import SimParams
from jumpjax.jump.mujoco_c import numpy_params, steps

BACKENDS = ("egl", "osmesa", "glfw")
TARGET_RADIUS = 0.015  # [m], drawn as a sphere at the target CoM
TARGET_RGBA = np.array([0.1, 0.8, 0.2, 0.8], dtype=np.float32)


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


def _camera(monopod, target):
    """A side view of the jump, across the line from the start to the target, ground in view."""
    start = np.asarray(monopod.c0)
    line = np.asarray(target) - start
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = start[0] + line[0] / 2, start[1] + line[1] / 2, max(start[2], target[2]) / 2
    camera.distance = 1.0 + 1.1 * np.linalg.norm(line[:2])
    camera.azimuth = np.degrees(np.arctan2(line[1], line[0])) - 90.0
    camera.elevation = -15.0
    return camera


def _add_marker(scene, position):
    """Appends a sphere at position to an updated scene (after mjv_updateScene, before mjr_render)."""
    if scene.ngeom >= scene.maxgeom:
        raise RuntimeError("scene is full: cannot add the target marker")
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                        np.array([TARGET_RADIUS, 0.0, 0.0]), np.asarray(position, dtype=np.float64),
                        np.eye(3).ravel(), TARGET_RGBA)
    scene.ngeom += 1


def _write_video(frames, out_path, fps):
    """MP4 through imageio-ffmpeg when it is installed and out_path ends in .mp4, else a GIF
    through Pillow at out_path with the suffix .gif. Returns the written path."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if out_path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg
        except ImportError:
            pass
        else:
            height, width = frames[0].shape[:2]
            # libx264's yuv420p needs even sizes: macro_block_size=2 pads odd ones
            writer = imageio_ffmpeg.write_frames(str(out_path), (width, height), fps=fps, macro_block_size=2)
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


def _film(monopod, params, jumps, render_context, width, height, every, hold_frames):
    """Frames (H, W, 3) uint8 of every jump, and their records, on the current GL context."""
    model = monopod.model
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, render_context)
    scene, option = mujoco.MjvScene(model, maxgeom=1000), mujoco.MjvOption()
    rect = mujoco.MjrRect(0, 0, width, height)
    frames, records = [], []
    for target, action in jumps:
        camera = _camera(monopod, target)
        stepper = steps(monopod, params, target, action, every)
        while True:
            try:
                data = next(stepper)
            except StopIteration as end:
                records.append(end.value)
                break
            mujoco.mjv_updateScene(model, data, option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, scene)
            _add_marker(scene, target)
            mujoco.mjr_render(rect, scene, render_context)
            pixels = np.empty((height, width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(pixels, None, rect, render_context)
            frames.append(np.flipud(pixels))  # GL rows run bottom-up
        frames += [frames[-1]] * hold_frames
    return frames, records


def render_jumps(monopod, jumps, out_path, width=320, height=240, fps=30, backend=None,
                 params: SimParams = SimParams(), hold=0.5):
    """Renders MuJoCo C replays of jumps [(target (3,), action (5,)), ...] into one video.

    Each jump is filmed from its side at `fps` frames per second of simulated time, its last
    frame held for `hold` seconds; the target is a green sphere and the platform appears at the
    apex, as in the episode. Writes MP4 when out_path ends in .mp4 and imageio-ffmpeg is
    installed, else a GIF next to it (same stem). Returns (written path, [JumpRecord per jump]).
    """
    model = monopod.model
    if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
        raise ValueError(f"{width}x{height} exceeds the model's offscreen buffer "
                         f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}")
    if not jumps:
        raise ValueError("no jumps to render")
    every = max(1, round(1.0 / (fps * episode.DT)))
    context = _gl_context(gl_backend(backend), width, height)
    try:
        render_context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        try:
            frames, records = _film(monopod, numpy_params(params), jumps, render_context,
                                    width, height, every, round(hold * fps))
        finally:
            render_context.free()
    finally:
        context.free()
    return _write_video(frames, out_path, fps), records
