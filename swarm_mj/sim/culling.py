"""Frustum culling for the drones' cameras: each camera draws only the geoms that can reach its image.

On llvmpipe every drawn geom costs its vertices and triangle setup even where none of it lands in the
image, and in the `pixels` preset's ring (three 120-degree cameras a drone) most of the scene's geoms lie
behind or beside any one camera. MuJoCo draws every geom of a scene for every camera, so here, per
camera, the geoms whose bounding sphere lies wholly outside the camera's view volume are set to
mjGEOM_NONE, which mjr_render skips, and put back afterwards. A geom outside the volume has no pixel in
the image, so the images are the same bytes (tests/test_culling.py checks it).

Planes, height fields and anything not a model geom (decorations) are always drawn. Culling is only
exact without reflections (a mirror floor shows what is behind the camera) and for pinhole cameras set
by fovy, whose view volume is computed here: other models are refused.
"""

from __future__ import annotations

import mujoco
import numpy as np

NONE = mujoco.mjtGeom.mjGEOM_NONE
MARGIN = 0.05  # m added to every bounding sphere: float32 rasterisation never reaches that far out
NEVER_CULLED = (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD)


class FrustumCull:
    """For cameras `cam_ids` (in draw order) whose images have width / height `aspect`: `plan` once a frame,
    after mjv_updateScene, then `show(i)` before drawing camera i and `restore()` after the last."""

    def __init__(self, model: mujoco.MjModel, cam_ids: np.ndarray, aspect: float):
        if np.any(model.mat_reflectance > 0):
            raise ValueError("frustum culling needs a model without reflective materials "
                             f"(mat_reflectance {model.mat_reflectance.tolist()}); a mirror shows culled geoms")
        self.cam_ids = np.asarray(cam_ids, dtype=int).ravel()
        pinhole = (model.cam_projection[self.cam_ids] == mujoco.mjtProjection.mjPROJ_PERSPECTIVE) & (
            model.cam_sensorsize[self.cam_ids] == 0).all(axis=-1)
        if not pinhole.all():
            bad = [model.camera(int(c)).name for c in self.cam_ids[~pinhole]]
            raise ValueError(f"frustum culling needs perspective cameras set by fovy; {bad} are not "
                             "(orthographic, fisheye, or a sensorsize and focal length)")
        tan_y = np.tan(np.radians(model.cam_fovy[self.cam_ids]) / 2.0)
        self.tan = np.stack([aspect * tan_y, tan_y], axis=-1)[:, None, :]  # (C, 1, 2): x, y half-widths a metre out
        self.sec = np.sqrt(1.0 + self.tan ** 2)  # a side plane's distance is (|x| - tan depth) / sec
        extent = model.stat.extent
        self.near, self.far = model.vis.map.znear * extent, model.vis.map.zfar * extent
        self.radius = model.geom_rbound + MARGIN
        self.cullable = ~np.isin(model.geom_type, NEVER_CULLED) & (model.geom_rbound > 0)
        self._geoms: tuple = ()
        self._slots = self._ids = self._types = np.zeros(0, dtype=int)  # scene slot, model geom, its type
        self._hidden = np.zeros(0, dtype=bool)  # the slots set to mjGEOM_NONE now
        self._outside = np.zeros((len(self.cam_ids), 0), dtype=bool)

    def plan(self, scene: mujoco.MjvScene, data: mujoco.MjData) -> None:
        """Which of the scene's geoms each camera cannot see, from the data's geom and camera poses."""
        self._geoms = scene.geoms
        rows = [(slot, geom.objid, geom.type) for slot, geom in enumerate(self._geoms[:scene.ngeom])
                if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and self.cullable[geom.objid]]
        self._slots, self._ids, self._types = np.array(rows, dtype=int).reshape(-1, 3).T
        ids = self._ids
        self._hidden = np.zeros(len(ids), dtype=bool)
        offset = data.geom_xpos[ids][None] - data.cam_xpos[self.cam_ids][:, None]  # (C, G, 3), world axes
        # In camera axes (cam_xmat's columns): x right, y up, the view along -z.
        local = np.einsum("cgi,cij->cgj", offset, data.cam_xmat[self.cam_ids].reshape(-1, 3, 3))
        depth, radius = -local[..., 2], self.radius[ids]
        beside = ((np.abs(local[..., :2]) - self.tan * depth[..., None]) / self.sec > radius[:, None]).any(axis=-1)
        self._outside = beside | (depth + radius < self.near) | (depth - radius > self.far)

    def show(self, camera: int) -> None:
        """Hide what camera `camera` (its index in cam_ids) cannot see, show the rest: only the slots
        whose state changes since the previous camera are written."""
        self._set(self._outside[camera])

    def restore(self) -> None:
        self._set(np.zeros_like(self._hidden))

    def _set(self, hide: np.ndarray) -> None:
        for k in np.flatnonzero(hide != self._hidden):
            self._geoms[self._slots[k]].type = NONE if hide[k] else self._types[k]
        self._hidden = hide.copy()
