"""Offscreen replays: backend choice, the target marker in the scene, the replay is exactly the
MuJoCo C engine's jump, and a small GIF of one short jump is written on CPU."""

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


@pytest.fixture(scope="module")
def monopod():
    return model.load(SHORT)


def test_gl_backend_choice(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "OSMesa")
    assert render.gl_backend() == "osmesa"
    assert render.gl_backend("egl") == "egl"
    monkeypatch.delenv("MUJOCO_GL")
    assert render.gl_backend() in ("egl", "osmesa")
    with pytest.raises(ValueError, match="unknown GL backend"):
        render.gl_backend("vulkan")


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



def test_render_one_short_jump(tmp_path, monopod):
    try:
        path, records = render.render_jumps(monopod, [(TARGET, ACTION)], tmp_path / "jump.mp4",
                                            width=64, height=48, fps=30, hold=0.1)
    except render.NoGLBackend as error:
        pytest.skip(f"no GL backend on this machine: {error}")
    assert path.suffix in (".mp4", ".gif") and path.stat().st_size > 0
    steps = int(records[0].steps)
    assert 0 < steps <= SHORT.max_steps
    if path.suffix == ".gif":
        with Image.open(path) as gif:
            assert gif.size == (64, 48)
            frames = [np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(gif)]
        assert len(frames) >= 3
        assert all(frame.std() > 0 for frame in frames)  # not blank
        assert not np.array_equal(frames[0], frames[-1])  # the robot moved
