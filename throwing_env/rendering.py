"""Pictures of throws: a side view of robot, ball flight and basket, and whole-throw videos.

Headless machines render through EGL (Mesa's software renderer works, Debian packages
``libegl1 libegl-mesa0 libgl1-mesa-dri``): importing this module selects ``MUJOCO_GL=egl``
when there is no display and the user chose no backend.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np


def _use_egl_when_headless() -> None:
    """Pick EGL on a machine without a display unless the user chose a backend.

    MuJoCo selects its GL backend when ``mujoco.rendering.classic.gl_context`` is imported
    (with ``import mujoco``), so that module is reloaded after the choice; the renderer reads
    ``gl_context.GLContext`` at construction time.
    """
    if "MUJOCO_GL" in os.environ or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    import importlib

    from mujoco.rendering.classic import gl_context

    os.environ["MUJOCO_GL"] = "egl"
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    importlib.reload(gl_context)


_use_egl_when_headless()


def side_camera() -> mujoco.MjvCamera:
    """A fixed camera looking at the throwing plane from the robot's left."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = [0.9, 0.294, 0.95]
    cam.distance = 4.2
    cam.azimuth = 90.0
    cam.elevation = -8.0
    return cam


def _renderer(env) -> mujoco.Renderer:
    if env._renderer is None:
        env._renderer = mujoco.Renderer(env.simulator.model, height=env.height, width=env.width)
    return env._renderer


def _set_state(env, qpos: np.ndarray) -> mujoco.MjData:
    sim = env.simulator
    if env._render_data is None:
        env._render_data = mujoco.MjData(sim.model)
    data = env._render_data
    data.qpos[:] = qpos
    data.mocap_pos[sim.ids.basket_mocap] = [env.target[0], sim.layout.plane_y, env.target[1]]
    mujoco.mj_forward(sim.model, data)
    return data


def _draw_path(scene: mujoco.MjvScene, points: np.ndarray, rgba=(0.95, 0.55, 0.1, 0.8), radius=0.008) -> None:
    for p in points:
        if scene.ngeom >= scene.maxgeom:
            break
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            [radius, 0, 0],
            p,
            np.eye(3).flatten(),
            np.asarray(rgba, dtype=np.float32),
        )
        scene.ngeom += 1


def render_frame(env, qpos: np.ndarray, ball_path: np.ndarray | None = None) -> np.ndarray:
    renderer = _renderer(env)
    data = _set_state(env, qpos)
    renderer.update_scene(data, camera=side_camera())
    if ball_path is not None and len(ball_path):
        _draw_path(renderer.scene, ball_path)
    return renderer.render().copy()


def render_final_frame(env) -> np.ndarray:
    """The scene after the last throw (ball at its landing, flight path drawn), or the start."""
    result = env._last_result
    if result is None or result.trajectory is None:
        return render_frame(env, env.simulator.initial_state[1 : 1 + env.simulator.model.nq])
    traj = result.trajectory
    return render_frame(env, traj["qpos"][-1], traj["ball_position"][::5])


def throw_frames(env, fps: int = 30) -> list[np.ndarray]:
    """Frames of the last recorded throw at ``fps`` (needs ``record_trajectory``)."""
    result = env._last_result
    if result is None or result.trajectory is None:
        raise ValueError("no recorded throw: reset with options={'record_trajectory': True} and step first")
    traj = result.trajectory
    step = max(1, int(round(1.0 / (fps * env.simulator.dt))))
    frames = []
    for k in range(0, len(traj["time"]), step):
        frames.append(render_frame(env, traj["qpos"][k], traj["ball_position"][: k + 1 : 5]))
    frames.append(render_frame(env, traj["qpos"][-1], traj["ball_position"][::5]))
    return frames


def save_throw_video(env, path: str | os.PathLike, fps: int = 30) -> Path:
    """Write the last recorded throw as a GIF or MP4 (by extension), atomically."""
    import imageio.v3 as iio

    from throwing_env.io import write_bytes_atomic

    path = Path(path)
    frames = throw_frames(env, fps=fps)
    ext = path.suffix.lower()
    if ext == ".gif":
        data = iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)
    elif ext in (".mp4", ".webm", ".mkv"):
        data = iio.imwrite("<bytes>", np.stack(frames), extension=ext, fps=fps)
    else:
        raise ValueError(f"video path must end in .gif or .mp4, got {path.name!r}")
    write_bytes_atomic(path, data)
    return path


def show_human(env) -> None:
    """Replay the last throw in MuJoCo's interactive viewer (needs a display)."""
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise RuntimeError("render_mode='human' needs a display; use render_mode='rgb_array' headless")
    import time

    import mujoco.viewer

    sim = env.simulator
    if getattr(env, "_viewer", None) is None:
        env._viewer_data = mujoco.MjData(sim.model)
        env._viewer = mujoco.viewer.launch_passive(sim.model, env._viewer_data)
    result = env._last_result
    frames = [sim.initial_state[1 : 1 + sim.model.nq]]
    if result is not None and result.trajectory is not None:
        frames = result.trajectory["qpos"][::8]
    data = env._viewer_data
    for qpos in frames:
        with env._viewer.lock():
            data.qpos[:] = qpos
            data.mocap_pos[sim.ids.basket_mocap] = [env.target[0], sim.layout.plane_y, env.target[1]]
            mujoco.mj_forward(sim.model, data)
        env._viewer.sync()
        time.sleep(8 * sim.dt)
