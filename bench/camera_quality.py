"""What the drones' cameras cost to draw, scene choice by scene choice: the `pixels` preset's ring of
three 40 x 40 cameras on 5 drones, colour + depth of every camera each step, drawn by the env's own
DroneCameras, in alternating rounds. Beside each rate, how many pixels it changes against what the env
draws now, and the bare render loop of the plain scene (bench/references.py) in the same run. Writes JSON.

    MUJOCO_GL=egl python bench/camera_quality.py [--rounds 2] [--steps 200]

Cases: `before` is what the cameras drew until sites were hidden (every drone's five 5 mm site spheres,
and the airframe mesh inside the opaque hull); `sites_hidden` keeps the airframe; `checker` hides both
but keeps the floor's checker texture (the `pixels` preset's cameras); `now` is the cheapest the env
draws, the same with the floor in one flat colour (camera_floor="plain"); `stacks_4` (now with spheres
of 4 stacks, cylinders keep their 24 slices) is a candidate measured, not adopted (BENCHMARKS.md says why).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from common import emit  # noqa: E402
from references import plain_scene, render_rate  # noqa: E402

import swarm_mj  # noqa: E402
from swarm_mj.training.presets import pixels  # noqa: E402
from swarm_mj.sim import arena  # noqa: E402
from swarm_mj.sim.cameras import DroneCameras, drone_camera_ids  # noqa: E402


def model_with_airframe(cfg) -> mujoco.MjModel:
    """The env's model as it was built before: hulls visible AND the airframe mesh kept inside them."""
    model = arena.build_model(cfg.replace(visible_hulls=False))
    for i in range(cfg.num_drones):
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{arena.drone_name(i)}/hull")
        model.geom_group[g], model.geom_rgba[g] = 1, arena.HULL_RGBA
    return model


@contextlib.contextmanager
def stacks(model: mujoco.MjModel, numstacks: int):
    """The rendering context reads the quality when it is made: set it for that moment only."""
    quality = model.vis.quality
    saved = quality.numstacks
    quality.numstacks = numstacks
    try:
        yield
    finally:
        quality.numstacks = saved


def cameras_for(case: str, models: dict[str, mujoco.MjModel], cfg) -> DroneCameras:
    model = models.get(case, models["now"])
    with stacks(model, 4 if case == "stacks_4" else model.vis.quality.numstacks):
        cams = DroneCameras(model, cfg.gray_hw, cfg.depth_hw, cfg.depth_max, plain_floor=case in ("now", "stacks_4"))
    if case == "before":
        cams._option.sitegroup[:] = (1, 1, 1, 0, 0, 0)  # MjvOption's default
    return cams


def rate_and_frames(cams: DroneCameras, data: mujoco.MjData, steps: int):
    gray, depth = cams.render(data)
    cams._gl.make_current()
    start = time.perf_counter()
    for _ in range(steps):
        cams._draw(data)
    return steps / (time.perf_counter() - start), gray, depth


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args()
    env_kwargs = pixels().env_kwargs()
    env = gym.make(swarm_mj.ENV_ID, **env_kwargs)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.zeros(env.action_space.shape, np.float32))
    u = env.unwrapped
    cfg, model, data = u.config, u.model, u.data
    old_model = model_with_airframe(cfg)
    models = {"before": old_model, "sites_hidden": old_model, "now": model}
    datas = {old_model: mujoco.MjData(old_model), model: data}
    for m, d in datas.items():  # every model in the env's state
        d.qpos[:], d.mocap_pos[:] = data.qpos, data.mocap_pos
        mujoco.mj_forward(m, d)
    ids = drone_camera_ids(model)
    plain = mujoco.MjModel.from_xml_string(plain_scene(model, data, ids, u.obstacle_xy, cfg.obstacle_radius,
                                                       cfg.obstacle_height))
    plain_data = mujoco.MjData(plain)
    mujoco.mj_forward(plain, plain_data)
    cases = ["before", "sites_hidden", "checker", "now", "stacks_4"]
    rates: dict[str, list[float]] = {c: [] for c in [*cases, "plain_scene"]}
    frames = {}
    for r in range(args.rounds):
        for case in cases if r % 2 == 0 else cases[::-1]:
            cams = cameras_for(case, models, cfg)
            rate, gray, depth = rate_and_frames(cams, datas[cams.model], args.steps)
            cams.close()
            rates[case].append(rate)
            frames[case] = gray, depth
        rates["plain_scene"].append(render_rate(plain, plain_data, np.arange(plain.ncam).reshape(ids.shape),
                                                cfg.gray_hw, args.steps))
    now = statistics.median(rates["now"])
    gray_now, depth_now = frames["now"]
    results = []
    for case, runs in rates.items():
        row = {"case": case, "render_steps_per_s": round(statistics.median(runs), 1), "runs": [round(x, 1) for x in runs],
               "ratio_to_now": round(statistics.median(runs) / now, 3)}
        if case in frames:
            gray, depth = frames[case]
            row |= {"gray_pixels_changed": round(float(np.mean(gray != gray_now)), 5),
                    "depth_pixels_changed": round(float(np.mean(depth != depth_now)), 5)}
        results.append(row)
    env.close()
    emit({"benchmark": "camera_quality", "cameras": "ring of 3, 40 x 40, 5 drones, hulls visible",
          "now_of_plain_scene": round(now / statistics.median(rates["plain_scene"]), 3), "results": results})


if __name__ == "__main__":
    main()
