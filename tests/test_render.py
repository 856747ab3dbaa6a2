"""Offscreen replays: backend choice, the scene decorations, the render copy of the model steps
exactly like the model, and a 640x480 MP4 of two short jumps on CPU (size, frame count, caption,
sky) read back through imageio-ffmpeg; the GIF fallback."""

import sys
import types

import mujoco
import numpy as np
import pytest
from PIL import Image, ImageSequence

from jumpjax import SimConfig, SimParams
from jumpjax.evaluation import render
from jumpjax.jump import model, mujoco_c
from jumpjax.robot import kinematics

SHORT = SimConfig(timeout=0.4)  # at most 402 steps: a short episode
TARGET = np.array([0.3, 0.1, 0.32])
ACTION = np.array([-1.0, 0.2, 1.0, 0.0, 0.0])
OTHER_TARGET = np.array([-0.25, 0.2, 0.36])
OTHER_ACTION = np.array([0.0, 0.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def monopod():
    return model.load(SHORT)


def test_gl_backend_choice(monkeypatch):
    asked = []

    def no_egl(name):
        asked.append(name)
        return None

    monkeypatch.setenv("MUJOCO_GL", "OSMesa")
    monkeypatch.setattr(render.ctypes.util, "find_library", no_egl)
    assert render.gl_backend() == "osmesa"  # MUJOCO_GL, case-insensitive
    assert render.gl_backend("egl") == "egl"  # the argument beats MUJOCO_GL
    assert asked == []  # no library lookup when a backend is named
    monkeypatch.setenv("MUJOCO_GL", "  ")
    assert render.gl_backend() == "osmesa"  # blank MUJOCO_GL: automatic, and no libEGL here
    monkeypatch.delenv("MUJOCO_GL")
    assert render.gl_backend() == "osmesa" and asked == ["EGL", "EGL"]
    monkeypatch.setattr(render.ctypes.util, "find_library", lambda name: "libEGL.so.1" if name == "EGL" else None)
    assert render.gl_backend() == "egl"
    with pytest.raises(ValueError, match="unknown GL backend"):
        render.gl_backend("vulkan")
    monkeypatch.setenv("MUJOCO_GL", "vulkan")
    with pytest.raises(ValueError, match="unknown GL backend"):
        render.gl_backend()


def test_marker_is_appended_to_the_scene(monopod):
    scene = mujoco.MjvScene(monopod.model, maxgeom=100)
    data = monopod.new_data()
    mujoco.mjv_updateScene(monopod.model, data, mujoco.MjvOption(), None, mujoco.MjvCamera(),
                           mujoco.mjtCatBit.mjCAT_ALL, scene)
    n = scene.ngeom
    render._add_marker(scene, TARGET)
    assert scene.ngeom == n + 1
    geom = scene.geoms[n]
    np.testing.assert_allclose(geom.pos, TARGET, rtol=1e-6)
    assert geom.type == mujoco.mjtGeom.mjGEOM_SPHERE and geom.size[0] == pytest.approx(render.TARGET_RADIUS)
    assert 0 < geom.rgba[3] < 1  # translucent


def test_replay_yields_every_nth_step_and_ends_at_the_record(monopod):
    params = mujoco_c.numpy_params(SimParams())
    stepper = mujoco_c.steps(monopod, params, TARGET, ACTION, every=50)
    yielded, last = 0, None
    while True:
        try:
            last = next(stepper)
            yielded += 1
        except StopIteration as end:
            record = end.value
            break
    assert yielded == -(-int(record.steps) // 50) + 1  # every 50th step, then the final state
    c_end, _ = kinematics.com(np, monopod.geometry, last.qpos, last.qvel)
    np.testing.assert_allclose(c_end, record.c_end, atol=1e-12)


def _qpos_trajectory(monopod, target, action):
    stepper = mujoco_c.steps(monopod, mujoco_c.numpy_params(SimParams()), target, action, every=1)
    trajectory = []
    while True:
        try:
            trajectory.append(next(stepper).qpos.copy())
        except StopIteration as end:
            return np.array(trajectory), end.value


def test_render_copy_is_decorated_and_steps_exactly_like_the_model(monopod):
    """The decorations (sky, floor grid, lights, colours, a larger drawn floor) are visual only:
    the render copy, stepped through the same jumps, gives bit-identical qpos trajectories."""
    plain, decorated = monopod.model, render.render_model(monopod, 800, 600)
    assert (decorated.vis.global_.offwidth, decorated.vis.global_.offheight) == (800, 600)
    assert decorated.ntex >= plain.ntex + 2 and decorated.nlight > plain.nlight
    assert decorated.geom_matid[decorated.geom("ground").id] >= 0  # the grid floor
    for name in ("ngeom", "nbody", "njnt", "nq", "nmocap", "npair"):
        assert getattr(decorated, name) == getattr(plain, name), name
    np.testing.assert_array_equal(decorated.geom_contype, plain.geom_contype)
    np.testing.assert_array_equal(decorated.geom_conaffinity, plain.geom_conaffinity)
    np.testing.assert_array_equal(decorated.body_mass, plain.body_mass)

    def new_data():  # the settled state at release, on the render copy (its MjData is shaped differently)
        source, data = monopod.new_data(), mujoco.MjData(decorated)
        for field in ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat", "qacc_warmstart",
                      "qfrc_applied", "qfrc_constraint"):
            getattr(data, field)[:] = getattr(source, field)
        data.time = source.time
        return data

    copy = types.SimpleNamespace(robot=monopod.robot, model=decorated, new_data=new_data)
    for target, action in ((TARGET, ACTION), (OTHER_TARGET, OTHER_ACTION)):
        expected, record = _qpos_trajectory(monopod, target, action)
        got, copy_record = _qpos_trajectory(copy, target, action)
        assert len(expected) > 100  # the foot pushed on the ground: contacts were stepped
        np.testing.assert_array_equal(got, expected)
        np.testing.assert_array_equal(copy_record.c_end, record.c_end)


def _read_mp4(path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    return (width, height), [np.frombuffer(frame, np.uint8).reshape(height, width, 3) for frame in reader]


def test_mp4_of_two_jumps(tmp_path, monopod):
    pytest.importorskip("imageio_ffmpeg")
    fps, speed, lead, hold = 10, 0.5, 0.2, 0.2
    try:
        path, records = render.render_jumps(monopod, [(TARGET, ACTION), (OTHER_TARGET, OTHER_ACTION)],
                                            tmp_path / "jumps.mp4", fps=fps, speed=speed, lead=lead, hold=hold)
    except render.NoGLBackend as error:
        pytest.skip(f"no GL backend on this machine: {error}")
    assert path == tmp_path / "jumps.mp4"
    size, frames = _read_mp4(path)
    assert size == (640, 480)  # the default size
    every = round(speed / (fps * 0.001))
    per_jump = [round(lead * fps) + (-(-int(r.steps) // every) + 1) + round(hold * fps) for r in records]
    assert all(0 < int(r.steps) <= SHORT.max_steps for r in records)
    assert len(frames) == sum(per_jump)
    first, second = frames[:per_jump[0]], frames[per_jump[0]:]
    band = render.caption_height(480)
    bar = lambda frame: frame[:band].astype(float)  # noqa: E731
    # the caption bar holds still within a jump and changes from one jump to the next
    assert np.abs(bar(first[0]) - bar(first[-1])).mean() < 2
    assert np.abs(bar(first[-1]) - bar(second[0])).mean() > 5
    assert bar(first[0]).std() > 10  # text on the bar, not a plain band
    # a sky that is not black: the scene's top rows are bright and blue
    sky = first[0][band:band + 20].reshape(-1, 3).mean(axis=0)
    assert sky.min() > 120 and sky[2] > sky[0] + 20
    scene = lambda frame: frame[band:].astype(float)  # noqa: E731
    assert np.abs(scene(first[0]) - scene(first[-1])).mean() > 1  # the robot moved


def test_gif_fallback(tmp_path, monkeypatch):
    frames = [np.full((48, 64, 3), value, dtype=np.uint8) for value in (0, 120, 240)]
    path = render._write_video(frames, tmp_path / "a.gif", fps=10)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # imageio-ffmpeg not installed
    fallback = render._write_video(frames, tmp_path / "b.mp4", fps=10)
    assert (path.name, fallback.name) == ("a.gif", "b.gif")
    for written in (path, fallback):
        with Image.open(written) as gif:
            assert gif.size == (64, 48)
            read = [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(gif)]
        assert [int(frame.mean()) for frame in read] == [0, 120, 240]
