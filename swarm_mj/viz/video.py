"""Episode videos: the arena overview with drone trails and the target path drawn as MuJoCo scene geoms,
text overlays (step, capture state, crashes) drawn with PIL, and one drone's gray and depth camera beside it.

The recorder streams H.264 (libx264, yuv420p) to a hidden temp file in the video folder; `commit()`
moves it into place, `abort()` deletes it, so a failed evaluation leaves no half-written video.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np
from PIL import Image, ImageDraw

from swarm_mj.constants import OVERVIEW_CAMERA
from swarm_mj.sim.gl import renderer

TRAIL_COLORS = np.array([[0.12, 0.47, 0.71, 1], [1.0, 0.5, 0.05, 1], [0.17, 0.63, 0.17, 1],
                         [0.58, 0.4, 0.74, 1], [0.55, 0.34, 0.29, 1], [0.89, 0.47, 0.76, 1],
                         [0.5, 0.5, 0.5, 1], [0.74, 0.74, 0.13, 1]], dtype=np.float32)
TARGET_COLOR = np.array([0.9, 0.1, 0.1, 1], dtype=np.float32)


class OverviewWithTrails:
    """Renders the overview camera with trail capsules appended to the scene before drawing."""

    def __init__(self, model, height: int, width: int, max_points: int = 400):
        height = min(height, model.vis.global_.offheight)
        width = min(width, model.vis.global_.offwidth)
        self.renderer = renderer(model, height, width, max_geom=10000)
        self.model = model
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, OVERVIEW_CAMERA)
        self.camera = cam if cam >= 0 else self._free_camera()
        self.max_points = max_points

    def _free_camera(self):
        # No named overview camera: look down at the arena centre from above and behind.
        cam = mujoco.MjvCamera()
        cam.lookat[:] = self.model.stat.center
        cam.distance, cam.elevation, cam.azimuth = 1.6 * self.model.stat.extent, -60.0, 90.0
        return cam

    def render(self, data, trails: list, target_trail: np.ndarray) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera)
        scene = self.renderer.scene
        for i, pts in enumerate(trails):
            self._polyline(scene, pts, 0.06, TRAIL_COLORS[i % len(TRAIL_COLORS)])
        self._polyline(scene, target_trail, 0.05, TARGET_COLOR)
        return self.renderer.render()

    def _polyline(self, scene, pts: np.ndarray, width: float, rgba) -> None:
        pts = pts[-self.max_points:]
        for a, b in zip(pts[:-1], pts[1:]):
            if scene.ngeom >= scene.maxgeom:
                return
            if np.linalg.norm(b - a) < 1e-6:
                continue
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, width, a, b)
            scene.ngeom += 1

    def close(self) -> None:
        self.renderer.close()


def _panel(image: np.ndarray | None, size: int, label: str) -> np.ndarray:
    """A square RGB tile of a uint8 camera image, nearest-neighbour scaled, with a caption."""
    if image is None:
        image = np.zeros((8, 8), np.uint8)
    tile = Image.fromarray(np.asarray(image, np.uint8)).convert("RGB").resize((size, size), Image.NEAREST)
    ImageDraw.Draw(tile).text((6, 4), label, fill=(255, 255, 0))
    return np.asarray(tile)


def _overlay(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    draw.rectangle([4, 4, 260, 8 + 14 * len(lines)], fill=(0, 0, 0))
    for k, text in enumerate(lines):
        draw.text((8, 6 + 14 * k), text, fill=(255, 255, 255))
    return np.asarray(img)


def _even16(x: int) -> int:
    return max(16, (x // 16) * 16)  # libx264 + yuv420p want even sizes; 16 avoids imageio resizing


class EpisodeRecorder:
    """on_step(obs, info, step) callback that writes one episode's video frame by frame."""

    def __init__(self, path: Path, env, fps: int, height: int = 480, width: int = 640, drone: int = 0):
        self.final_path = Path(path)
        self.final_path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.final_path.stem}.", suffix=".mp4", dir=self.final_path.parent)
        os.close(fd)
        self.tmp_path = Path(tmp)
        self.env = env.unwrapped
        self.overview = OverviewWithTrails(self.env.model, _even16(height), _even16(width))
        self.height = self.overview.renderer.height
        self.side = _even16(self.height // 2)
        self.drone = drone
        self.trails = [[] for _ in range(self.env.config.num_drones)]
        self.target_trail = []
        self.frames = 0
        self.writer = imageio.get_writer(str(self.tmp_path), format="FFMPEG", fps=fps, codec="libx264",
                                         pixelformat="yuv420p", macro_block_size=16, ffmpeg_log_level="error")

    def __call__(self, obs, info, step: int) -> None:
        for i, p in enumerate(np.asarray(info["positions"], float)):
            self.trails[i].append(p.copy())
        self.target_trail.append(np.asarray(info["target_position"], float).copy())
        trails = [np.array(t) for t in self.trails]
        view = self.overview.render(self.env.data, trails, np.array(self.target_trail))
        cfg = self.env.config
        d = np.asarray(info["distance_to_target"], float)
        crashed = np.asarray(info["crashed"], bool)
        lines = [f"step {step}/{cfg.max_steps}   t = {step * cfg.dt:.2f} s",
                 f"within d_goal {cfg.d_goal:g} m: {int(((d <= cfg.d_goal) & ~crashed).sum())}/{len(d)}",
                 "ROUNDED UP" if info["rounded_up"] else "not rounded up",
                 f"crashed: {int(crashed.sum())}"]
        view = _overlay(np.ascontiguousarray(view), lines)
        gray = obs["gray"][self.drone] if isinstance(obs, dict) and "gray" in obs else None
        depth = obs["depth"][self.drone] if isinstance(obs, dict) and "depth" in obs else None
        side = np.concatenate([_panel(gray, self.side, f"UAV {self.drone} gray"),
                               _panel(depth, self.side, f"UAV {self.drone} depth (bright = far)")], axis=0)
        pad = view.shape[0] - side.shape[0]
        if pad > 0:
            side = np.concatenate([side, np.zeros((pad, self.side, 3), np.uint8)], axis=0)
        self.writer.append_data(np.concatenate([view, side[: view.shape[0]]], axis=1))
        self.frames += 1

    def finish(self) -> None:
        """Close the stream; the file stays at tmp_path until commit()."""
        self.writer.close()
        self.overview.close()

    def commit(self) -> Path:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(self.tmp_path, 0o666 & ~mask)
        os.replace(self.tmp_path, self.final_path)
        return self.final_path

    def abort(self) -> None:
        with contextlib.suppress(Exception):
            self.writer.close()
        with contextlib.suppress(Exception):
            self.overview.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.tmp_path)
