"""Off-screen rendering: every drone's forward camera through one GL context, and an overview view.

Cost on llvmpipe is dominated by avoidable work (BENCHMARKS.md, "Env throughput"). So: one GL context and one
MjrContext for all drones; the scene's geometry is collected once per frame (mjv_updateScene) and only
the camera is swapped per drone (mjv_updateCamera); when the gray and depth images share a size, every
camera renders into its own tile of one off-screen buffer laid out as the observation is (drone i's row,
camera k's column), and ONE mjr_readPixels per frame fills colour and depth of all of them: each read
waits for the rasteriser to finish, so fifteen reads cost fifteen pipeline drains.
"""

from __future__ import annotations

import mujoco
import numpy as np

from swarm_mj.constants import DRONE_PREFIX, EYE_CAMERA, OVERVIEW_CAMERA
from swarm_mj.sim.arena import camera_names
from swarm_mj.sim.culling import FrustumCull
from swarm_mj.sim.gl import gl_context, renderer

LUMA = np.array([77, 150, 29], dtype=np.uint16)  # ITU-R BT.601 luma weights, x256 for integer math


def drone_camera_ids(model: mujoco.MjModel) -> np.ndarray:
    """(N, K) ids of each drone's K cameras in image-strip order: uav_i/eye alone, or its ring
    uav_i/eye_0 ... uav_i/eye ... uav_i/eye_{K-1} (swarm_mj.sim.arena.camera_names)."""
    def cid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)

    first = f"{DRONE_PREFIX}0/{EYE_CAMERA}"
    ring = sum(1 for c in range(model.ncam) if model.camera(c).name == first or model.camera(c).name.startswith(first + "_"))
    names = camera_names(max(ring, 1))
    ids = []
    while cid(f"{DRONE_PREFIX}{len(ids)}/{EYE_CAMERA}") >= 0:
        ids.append([cid(f"{DRONE_PREFIX}{len(ids)}/{name}") for name in names])
    return np.array(ids, dtype=int).reshape(len(ids), ring)


def drone_view_option() -> mujoco.MjvOption:
    """What the drones' cameras draw: geom groups 0 and 1 (group 2 is the overview's: borders, pole) and
    no sites. Sites are invisible specks (5 mm) at these image sizes, yet each is a tessellated sphere:
    five per drone doubled the render loop's cost."""
    option = mujoco.MjvOption()
    option.geomgroup[:] = (1, 1, 0, 0, 0, 0)
    option.sitegroup[:] = 0
    return option


def depth_to_metres(buffer: np.ndarray, model: mujoco.MjModel) -> np.ndarray:
    """Metric distance along the optical axis from MuJoCo's reversed-Z depth buffer (mjDEPTH_ZEROFAR).

    Same mapping as mujoco.Renderer's depth mode: with n, f the clip distances, the buffer holds
    z = n (f - d) / (d (f - n)), 1 at the near plane and 0 at the far one; so d = f n / (z (f - n) + n).
    """
    extent = model.stat.extent
    near, far = model.vis.map.znear * extent, model.vis.map.zfar * extent
    z = buffer.astype(np.float64)  # a copy, worked on in place: the same operations, fewer arrays
    z *= far - near
    z += near
    return np.divide(far * near, z, out=z)


def luma(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 RGB -> uint8 gray, BT.601 in integer math: (77 R + 150 G + 29 B + 128) >> 8.
    Three products into one uint16 array: half the time of a matmul over the channel axis."""
    acc = np.multiply(rgb[..., 0], LUMA[0], dtype=np.uint16)
    acc += np.multiply(rgb[..., 1], LUMA[1], dtype=np.uint16)
    acc += np.multiply(rgb[..., 2], LUMA[2], dtype=np.uint16)
    acc += 128
    acc >>= 8
    return acc.astype(np.uint8)


class PlainFloor:
    """The floor in a scene drawn without its texture, in the texture's mean colour: a flat plane costs the
    rasteriser less than a textured one. Only the scene is changed, so other views keep the texture."""

    def __init__(self, model: mujoco.MjModel, name: str = "floor"):
        self.geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        mat = model.geom_matid[self.geom] if self.geom >= 0 else -1
        if mat < 0:
            raise ValueError(f"the model has no geom {name!r} with a material to draw plain")
        tex = model.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB]
        rgb = model.mat_rgba[mat, :3].copy()
        if tex >= 0:
            adr, size, channels = model.tex_adr[tex], model.tex_width[tex] * model.tex_height[tex], model.tex_nchannel[tex]
            texels = model.tex_data[adr:adr + size * channels].reshape(size, channels)[:, :3]
            rgb *= texels.mean(axis=0) / 255.0
        self.rgb = rgb.astype(np.float32)
        self._slot = 0  # where mjv_updateScene put the floor last time: static geoms keep their order

    def apply(self, scene: mujoco.MjvScene) -> None:
        if self._slot >= scene.ngeom or not self._is_floor(scene.geoms[self._slot]):
            self._slot = next((j for j in range(scene.ngeom) if self._is_floor(scene.geoms[j])), None)
            if self._slot is None:  # not in this view
                self._slot = 0
                return
        geom = scene.geoms[self._slot]
        geom.matid = -1  # no texture
        geom.rgba[:3] = self.rgb

    def _is_floor(self, geom: mujoco.MjvGeom) -> bool:
        return geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid == self.geom


class DroneCameras:
    """Gray (N,H,K*W) and depth (N,Hd,K*Wd) uint8 images from every drone's K cameras (K = 1: `eye`
    alone), each camera's image beside the next in strip order (left to right).

    Depth byte = round(255 * min(d, depth_max) / depth_max), d metric along the optical axis.
    Images are top row first.
    """

    def __init__(self, model: mujoco.MjModel, gray_hw, depth_hw, depth_max: float, plain_floor: bool = False,
                 cull: bool = True):
        self.model = model
        self.gray_hw, self.depth_hw = tuple(gray_hw), tuple(depth_hw)
        self.depth_max = float(depth_max)
        self.cam_ids = drone_camera_ids(model)
        self.n, self.ring = self.cam_ids.shape
        width = max(self.gray_hw[1], self.depth_hw[1])
        height = max(self.gray_hw[0], self.depth_hw[0])
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(f"camera size {height}x{width} exceeds the model's off-screen buffer "
                             f"{model.vis.global_.offheight}x{model.vis.global_.offwidth} (arena.xml <global>)")
        self._one_pass = self.gray_hw == self.depth_hw
        if self._one_pass:  # the tiled buffer: N rows of K camera tiles
            width, height = self.ring * width, self.n * height
        self._gl = gl_context(width, height)
        self._con = self._context(model, width, height)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # reversed Z: precise far away
        self._scene = mujoco.MjvScene(model, maxgeom=max(256, 2 * model.ngeom))
        self._option = drone_view_option()
        # EnvConfig.camera_floor "plain": the floor drawn untextured in its texture's mean colour.
        self._floor = PlainFloor(model) if plain_floor else None
        # Each camera draws only the geoms it can see (swarm_mj.sim.culling): the same pixels, fewer passes.
        # Its horizontal view is the widest of the images it renders (fovy is vertical).
        aspect = max(self.gray_hw[1] / self.gray_hw[0], self.depth_hw[1] / self.depth_hw[0])
        self._cull = FrustumCull(model, self.cam_ids, aspect) if cull else None
        self._cams = []
        for cid in self.cam_ids.ravel():  # drone-major, strip order within a drone
            cam = mujoco.MjvCamera()
            cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, int(cid)
            self._cams.append(cam)
        gh, gw = self.gray_hw
        dh, dw = self.depth_hw
        if self._one_pass:
            self._rgb = np.empty((self.n * gh, self.ring * gw, 3), dtype=np.uint8)
            self._zbuf = np.empty((self.n * gh, self.ring * gw), dtype=np.float32)
            self._whole_rect = mujoco.MjrRect(0, 0, self.ring * gw, self.n * gh)
            # OpenGL's rows count from the bottom: drone 0's row of tiles is the top one.
            self._tiles = [mujoco.MjrRect(k * gw, (self.n - 1 - i) * gh, gw, gh)
                           for i in range(self.n) for k in range(self.ring)]
        else:  # each camera rendered and read twice, gray and depth at their own sizes
            self._rgb = np.empty((self.n * self.ring, gh, gw, 3), dtype=np.uint8)
            self._zbuf = np.empty((self.n * self.ring, dh, dw), dtype=np.float32)
            self._gray_rect = mujoco.MjrRect(0, 0, gw, gh)
            self._depth_rect = mujoco.MjrRect(0, 0, dw, dh)

    @staticmethod
    def _context(model: mujoco.MjModel, width: int, height: int) -> mujoco.MjrContext:
        """An MjrContext whose off-screen buffer is just the image size: the renderer clears and
        resolves the whole buffer every frame, so the arena's 1024x768 would cost ~10% at 64x64.
        The size is read at creation only, so the model's value is restored right after."""
        glob = model.vis.global_
        saved = glob.offwidth, glob.offheight
        glob.offwidth, glob.offheight = width, height
        try:
            con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        finally:
            glob.offwidth, glob.offheight = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
        return con

    def _draw(self, data: mujoco.MjData, drones: np.ndarray | None = None) -> None:
        """Render every camera (of the `drones` (N,) bool listed, if given) and read its pixels into the
        raw (bottom-row-first) buffers."""
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._cams[0],
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        if self._floor is not None:
            self._floor.apply(self._scene)
        if self._cull is not None:
            self._cull.plan(self._scene, data)
        for i, cam in enumerate(self._cams):
            if drones is not None and not drones[i // self.ring]:
                continue
            if i:
                mujoco.mjv_updateCamera(self.model, data, cam, self._scene)
            if self._cull is not None:
                self._cull.show(i)
            if self._one_pass:
                mujoco.mjr_render(self._tiles[i], self._scene, self._con)
                continue
            mujoco.mjr_render(self._gray_rect, self._scene, self._con)
            mujoco.mjr_readPixels(self._rgb[i], None, self._gray_rect, self._con)
            mujoco.mjr_render(self._depth_rect, self._scene, self._con)
            mujoco.mjr_readPixels(None, self._zbuf[i], self._depth_rect, self._con)
        if self._cull is not None:
            self._cull.restore()
        if self._one_pass:
            mujoco.mjr_readPixels(self._rgb, self._zbuf, self._whole_rect, self._con)

    def _images(self, raw: np.ndarray) -> np.ndarray:
        """Raw (bottom-row-first) buffer -> (N, H, K*W) top-row-first images, strip order."""
        if self._one_pass:  # the tiles already lie as the observation does
            return raw[::-1].reshape(self.n, raw.shape[0] // self.n, *raw.shape[1:])
        images = raw[:, ::-1]
        if self.ring == 1:
            return images
        _, h, w = images.shape[:3]
        return images.reshape(self.n, self.ring, h, w, *images.shape[3:]).swapaxes(1, 2).reshape(
            self.n, h, self.ring * w, *images.shape[3:])

    def render(self, data: mujoco.MjData, drones: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(N, H, K*W) uint8 gray and depth of every drone's cameras; with `drones` (N,) bool only the
        listed drones' are drawn, the others' images are 0 (absent drones: EnvConfig.swarm_size_mix)."""
        self._gl.make_current()
        self._draw(data, drones)
        gray = luma(self._images(self._rgb))
        metres = depth_to_metres(self._images(self._zbuf), self.model)
        np.minimum(metres, self.depth_max, out=metres)
        metres *= 255.0 / self.depth_max
        metres += 0.5
        depth = metres.astype(np.uint8)
        if drones is not None:
            gray[~drones], depth[~drones] = 0, 0
        return gray, depth

    def render_metric_depth(self, data: mujoco.MjData) -> np.ndarray:
        """(N,Hd,K*Wd) float depth in metres, unclipped (diagnostics and tests)."""
        self._gl.make_current()
        self._draw(data)
        return depth_to_metres(self._images(self._zbuf), self.model)

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()
            self._con.free()
            self._gl.free()
            self._gl = None

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: GL may already be gone
            pass


class OverviewRenderer:
    """RGB frames (H,W,3) of the arena's overview camera, for render_mode="rgb_array" and videos."""

    def __init__(self, model: mujoco.MjModel, height: int = 480, width: int = 640):
        self._renderer = renderer(model, height, width)
        self._camera = OVERVIEW_CAMERA

    def render(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.update_scene(data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
