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
        extent = model.stat.extent
        self.near, self.far = model.vis.map.znear * extent, model.vis.map.zfar * extent
        # The view volume's six planes in camera axes (x right, y up, the view along -z), each as an outward
        # unit normal (columns of `normals`, (C, 3, 6)) and an offset: a point p lies outside by p.n + offset.
        normals = np.zeros((len(self.cam_ids), 3, 6))
        for axis, tan in ((0, aspect * tan_y), (1, tan_y)):
            sec = np.sqrt(1.0 + tan ** 2)
            for side in (0, 1):
                normals[:, axis, 2 * axis + side] = (1.0, -1.0)[side] / sec
                normals[:, 2, 2 * axis + side] = tan / sec
        normals[:, 2, 4], normals[:, 2, 5] = 1.0, -1.0  # near and far
        self.normals, self.offsets = normals, np.array([0.0, 0.0, 0.0, 0.0, self.near, -self.far])
        self.radius = model.geom_rbound + MARGIN
        self.cullable = ~np.isin(model.geom_type, NEVER_CULLED) & (model.geom_rbound > 0)
        self._geoms: list = []  # the cullable geoms of the scene
        self._ids = self._types = np.zeros(0, dtype=int)  # each one's model geom and its type
        self._outside = np.zeros((len(self.cam_ids), 0), dtype=bool)
        # Row 0 of _rows hides nothing, row c + 1 what camera c cannot see, the last row nothing again;
        # _steps[j] lists the (geom, type) writes from row j to row j + 1; _row is the row the scene is in.
        self._rows = np.zeros((len(self.cam_ids) + 2, 0), dtype=bool)
        self._steps: list[list] = []
        self._row = 0

    def plan(self, scene: mujoco.MjvScene, data: mujoco.MjData) -> None:
        """Which of the scene's geoms each camera cannot see, from the data's geom and camera poses, and the
        writes that take the scene from one camera's view to the next."""
        self._geoms = [geom for geom in scene.geoms[:scene.ngeom]
                       if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and self.cullable[geom.objid]]
        self._ids, self._types = np.array([(g.objid, g.type) for g in self._geoms], dtype=int).reshape(-1, 2).T
        ids = self._ids
        offset = data.geom_xpos[ids][None] - data.cam_xpos[self.cam_ids][:, None]  # (C, G, 3), world axes
        # The planes' normals in world axes (cam_xmat's columns are the camera's axes); a geom is outside
        # when its bounding sphere lies wholly beyond one plane.
        normals = data.cam_xmat[self.cam_ids].reshape(-1, 3, 3) @ self.normals
        beyond = offset @ normals + self.offsets  # (C, G, 6)
        self._outside = (beyond > self.radius[ids][:, None]).any(axis=-1)
        none = np.zeros((1, len(ids)), dtype=bool)
        self._rows = np.concatenate([none, self._outside, none])
        # Every write of the whole sequence from one numpy pass: per camera, a Python list to walk.
        step, k = np.nonzero(self._rows[1:] != self._rows[:-1])
        types = np.where(self._rows[step + 1, k], NONE, self._types[k]).tolist()
        bounds = np.searchsorted(step, np.arange(len(self._rows))).tolist()
        writes = [(self._geoms[g], t) for g, t in zip(k.tolist(), types)]
        self._steps = [writes[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
        self._row = 0

    def show(self, camera: int) -> None:
        """Hide what camera `camera` (its index in cam_ids) cannot see, show the rest: only the geoms whose
        state changes since the previous camera drawn are written."""
        self._go(camera + 1)

    def restore(self) -> None:
        self._go(len(self._rows) - 1)
        self._row = 0  # the same state as the first row

    def _go(self, row: int) -> None:
        if row == self._row + 1:  # the next camera in draw order: its writes are listed
            for geom, kind in self._steps[self._row]:
                geom.type = kind
        else:  # a camera skipped (an absent drone's): write what differs
            for k in np.flatnonzero(self._rows[row] != self._rows[self._row]).tolist():
                self._geoms[k].type = NONE if self._rows[row, k] else int(self._types[k])
        self._row = row
