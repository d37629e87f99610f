"""Path planners for the ring, scripted references beside the learned policies (`evaluate.py planner`,
`evaluate.py planner-depth`; bench/planner_bars.py flies them beside issue 17 item 1's bars, and
bench/apf_student.py --teacher planner teaches one). They read the state, as the APF does.

A plan picks a ring of slots at `radius` round the target (its rotation and the drone-to-slot assignment minimise
the latest arrival along clear paths, then the total; or with assign="total", the total alone) and each drone's
shortest path that keeps `clearance` from every cylinder's surface (swarm_mj.task.paths' grown obstacles; with
nearest=k, round its k nearest only). With the env's mission order (EnvConfig.mission_slots) the slots are the
order's, the paths its own. It plans once at reset, or afresh every `replan_every` steps. Each step a drone flies
toward a point `look` metres further along its path at up to v_cap, slowing to stop at its slot, with a moving
target's velocity fed forward (with feed_within, only near its slot); neighbours nearer than d_rep push it away,
and harder when closing in (two paths through one gap), but near the ring never outward, out of capture. The action
tracks that velocity. The path keeps more than the bar because pursuit cuts the corners a little.

MappedPlanner plans round the obstacles the drones' depth cameras have shown so far (swarm_mj.depth_map) instead
of the layout's; SeenPlanner round the layout's once within a range of a drone (a perfect sensor of that range).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from swarm_mj.baselines.apf import APFController, assign_slots
from swarm_mj.depth_map import MIN_COLUMNS, DepthMap, remapped
from swarm_mj.task.mission import soonest_ring
from swarm_mj.task.paths import GrownObstacles, outside

# How a plan picks the ring's rotation and who takes which slot: the soonest latest arrival (then the least total,
# among those), or the least total clear path.
ASSIGN = ("latest", "total")


@dataclass(frozen=True)
class PlannerGains:
    clearance: float = 2.4  # m from every obstacle surface, planned
    radius: float = 1.9  # m: the ring of slots (the ring bound's)
    v_cap: float = 1.95  # m/s
    look: float = 0.5  # m along the path to the point flown at
    k_v: float = 3.0  # 1/s: velocity error -> acceleration
    a_brake: float = 1.6  # m/s^2: the deceleration planned into the slot
    k_slot: float = 1.5  # 1/s: the speed cap per metre still to the slot (the last metre's approach)
    room: float = 0.0  # m past its slot that a drone coming in from outside the ring may carry on (0: it stops there)
    d_rep: float = 1.3  # m centre to centre: neighbours nearer push
    k_rep: float = 1.5  # 1/s
    d_close: float = 2.5  # m centre to centre: neighbours nearer that close in push harder (two paths through one gap)
    k_close: float = 1.0  # push per m/s of closing speed, fading to 0 at d_close
    feed_within: float = math.inf  # m from its slot: a moving target's velocity fed forward in full, fading to none
    # at twice this (inf: everywhere). Far out it only pushes a drone off its path, round a cylinder, toward it.


class Planner(APFController):
    """Flies each drone along its planned path into its slot (the APF's state access, its own rule)."""

    algo = "planner"

    def __init__(self, env, gains: PlannerGains = PlannerGains(), replan_every: int = 0, rotations: int = 24,
                 assign: str = "latest", nearest: int = 0, hold: int = 1, keep_slots: bool = False):
        super().__init__(env)
        if assign not in ASSIGN:
            raise ValueError(f"assign={assign!r} is not allowed; choose one of {list(ASSIGN)}")
        self.plan_gains, self.paths, self.slots, self.assign, self.nearest = gains, None, None, assign, nearest
        self.hold, self.held = hold, None  # act every `hold` steps, the action held between (a learner's decisions)
        self.replan_every, self.rotations, self.age, self.layout, self.grown = replan_every, rotations, 0, None, {}
        # keep_slots: a replan keeps the episode's first ring (its slots' offsets from the target), paths only anew
        self.keep_slots, self.offsets = keep_slots, None

    def reset(self) -> None:
        """Plan afresh at the next act (a DAgger label read from the state alone replans at every decision)."""
        self.paths = self.slots = self.held = self.offsets = None
        self.age = 0

    def obstacle_centres(self) -> np.ndarray:
        """(M, 2) the obstacles planned round: the layout's (MappedPlanner: what the depth cameras have shown)."""
        return np.asarray(self.env.obstacle_xy, float).reshape(-1, 2)

    def grown_obstacles(self, indices: tuple[int, ...] | None = None) -> GrownObstacles:
        """The obstacles (all, or those at `indices`) grown by the clearance: built once per layout and set (the
        cylinders stand still)."""
        cfg, centres = self.env.config, self.obstacle_centres()
        if self.layout is None or not np.array_equal(self.layout, centres):
            self.layout, self.grown = centres, {}
        if indices not in self.grown:
            chosen = centres if indices is None else centres[list(indices)]
            self.grown[indices] = GrownObstacles(chosen, cfg.obstacle_radius + self.plan_gains.clearance)
        return self.grown[indices]

    def seen_obstacles(self, pos: np.ndarray) -> list[GrownObstacles]:
        """Per drone, the grown obstacles its plan goes round: all of them, or with `nearest` k its k nearest
        (what its observation lists), so that its label depends on what it knows."""
        if not self.nearest:
            return [self.grown_obstacles()] * len(pos)
        centres = self.obstacle_centres()
        near = np.argsort(np.linalg.norm(pos[:, None] - centres[None], axis=-1), axis=1)[:, :self.nearest]
        return [self.grown_obstacles(tuple(sorted(int(j) for j in row))) for row in near]

    def plan(self, pos: np.ndarray, target: np.ndarray) -> None:
        seen = self.seen_obstacles(pos)
        pos = np.array([outside(p[None], g)[0] for p, g in zip(pos, seen)])  # a corner cut: plan from the edge

        def path_length(starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
            if not self.nearest:  # one set of obstacles for every drone: one call for all
                return seen[0].path_length(starts, goals)
            return np.vstack([g.path_length(s[None], goals) for s, g in zip(starts, seen)])

        self.slots = self.choose_slots(pos, target, path_length)
        self.paths = [g.path(p, slot) for p, slot, g in zip(pos, self.slots, seen)]

    def choose_slots(self, pos: np.ndarray, target: np.ndarray, path_length) -> np.ndarray:
        """Each drone's slot (N, 2): the env's mission order's, the episode's kept ring (keep_slots), or the ring
        chosen now along `path_length`, which is then the ring kept."""
        if self.env.config.mission_slots:  # the env's mission order names each drone's slot: fly to that one
            return target + self.env.slot_offsets
        if self.keep_slots and self.offsets is not None:
            return target + self.offsets
        ring = self.shortest_ring if self.assign == "total" else self.soonest_ring
        slots = ring(pos, target, path_length)
        self.offsets = slots - target
        return slots

    def soonest_ring(self, pos: np.ndarray, target: np.ndarray, path_length) -> np.ndarray:
        """The slots (N, 2), drone by drone, of the ring whose latest arrival along clear paths is soonest (the
        mission order's rule, task/mission.py)."""
        cfg = self.env.config
        return soonest_ring(pos, target, v_max=cfg.v_max, a_max=cfg.a_max, radius=self.plan_gains.radius,
                            rotations=self.rotations, path_length=path_length)

    def shortest_ring(self, pos: np.ndarray, target: np.ndarray, path_length) -> np.ndarray:
        """The slots (N, 2), drone by drone, of the ring and assignment of least total clear path (the APF's rule
        along clear paths): it moves little as the drones do, so a plan made afresh at every decision keeps it."""
        return assign_slots(pos, target, self.plan_gains.radius, self.rotations,
                            distance=lambda a, b: np.nan_to_num(path_length(a, b), posinf=1e3))

    def _velocity_along(self, i: int, here: np.ndarray, target: np.ndarray) -> np.ndarray:
        g, path = self.plan_gains, self.paths[i]
        legs = path[1:] - path[:-1]
        lengths = np.maximum(np.linalg.norm(legs, axis=1), 1e-9)
        along = np.clip(((here - path[:-1]) * legs).sum(1) / lengths**2, 0.0, 1.0)
        k = int(np.argmin(np.linalg.norm(path[:-1] + along[:, None] * legs - here, axis=1)))
        travelled, total = lengths[:k].sum() + along[k] * lengths[k], lengths.sum()
        aim_at = min(travelled + g.look, total)
        leg = min(int(np.searchsorted(np.cumsum(lengths), aim_at)), len(legs) - 1)
        carrot = path[leg] + legs[leg] / lengths[leg] * min(aim_at - lengths[:leg].sum(), lengths[leg])
        heading = (self.slots[i] if total - travelled < 0.3 else carrot) - here
        speed = self.speed(total - travelled, float(np.linalg.norm(self.slots[i] - here)),
                           outside=bool(np.linalg.norm(here - target) > g.radius))
        return speed * heading / max(np.linalg.norm(heading), 1e-9)

    def speed(self, left: float, to_slot: float, outside: bool = False) -> float:
        """m/s with `left` metres still to fly and the slot `to_slot` away: v_cap, braking at a_brake to stop there,
        and at most k_slot per metre to the slot. A drone still `outside` the ring may plan to stop `room` metres
        past its slot: inside the capture disc rather than short of it."""
        g = self.plan_gains
        room = g.room if outside else 0.0
        return min(g.v_cap, math.sqrt(2 * g.a_brake * max(left + room, 0.0)), g.k_slot * (to_slot + room))

    def feed_weight(self, to_slot: float) -> float:
        """How much of a moving target's velocity a drone `to_slot` metres from its slot adds: 1 within
        feed_within, falling linearly to 0 at twice it."""
        return float(np.clip(2.0 - to_slot / self.plan_gains.feed_within, 0.0, 1.0))

    def _repulsion(self, i: int, pos: np.ndarray, vel: np.ndarray, target: np.ndarray) -> np.ndarray:
        g, push = self.plan_gains, np.zeros(2)
        for j in range(len(pos)):
            if j == i:
                continue
            offset = pos[i] - pos[j]
            d = np.linalg.norm(offset)
            away = offset / max(d, 1e-9)
            if d < g.d_rep:
                push += g.k_rep * (g.d_rep - d) * away
            closing = (vel[j] - vel[i]) @ away
            if d < g.d_close and closing > 0:
                push += g.k_close * closing * (1 - d / g.d_close) * away
        radial = pos[i] - target
        r = np.linalg.norm(radial)
        if r < 2.3:  # near the ring a neighbour may slide a drone round it, never push it out of capture
            outward = radial / max(r, 1e-9)
            push -= max(push @ outward, 0.0) * outward
        return push

    def act(self, obs=None, eval_mode: bool = True) -> np.ndarray:
        if self.held is not None and self.age % self.hold:
            self.age += 1
            return self.held
        pos, vel, target = self.read_state()
        if self.paths is None or (self.replan_every and self.age % self.replan_every == 0):
            self.plan(pos, target)
        self.age += 1
        # A moving target's velocity is fed forward: the slots, planned where it is now, move with it.
        ahead = np.asarray(self.env.target_velocity, float)[:2]
        wanted = np.array([self._velocity_along(i, pos[i], target) + self._repulsion(i, pos, vel, target)
                           + self.feed_weight(float(np.linalg.norm(self.slots[i] - pos[i]))) * ahead
                           for i in range(len(pos))])
        action = self.plan_gains.k_v * (wanted - vel) / self.env.config.a_max
        action[np.asarray(self.env.crashed, bool)] = 0.0
        self.held = np.clip(action, -1.0, 1.0)
        return self.held


class MappedPlanner(Planner):
    """The planner round the obstacles the swarm's depth cameras have shown so far (swarm_mj.depth_map), not the
    layout: it flies the `pixels` preset's camera ring and maps each fresh frame from the drone's pose."""

    algo = "planner_mapped"

    def __init__(self, env, gains: PlannerGains = PlannerGains(), min_columns: int = MIN_COLUMNS, **options) -> None:
        super().__init__(env, gains, **options)
        self.map, self.frame, self.planned = DepthMap(env.config, min_columns), None, None

    def reset(self) -> None:
        super().reset()
        self.map.reset()
        self.frame = self.planned = None

    def obstacle_centres(self) -> np.ndarray:
        """The map as last planned round, until an obstacle is added or an estimate has moved REMAP metres
        (depth_map.remapped): a new set of grown obstacles costs about 0.6 s, and the estimates settle within
        centimetres."""
        mapped = self.map.centres
        if remapped(self.planned, mapped):
            self.planned = mapped
        return self.planned

    def act(self, obs=None, eval_mode: bool = True) -> np.ndarray:
        depth = np.asarray(obs["depth"])
        if self.frame is None or not np.array_equal(depth, self.frame):  # a fresh frame, drawn from this pose
            self.frame = depth.copy()
            self.see(depth, np.asarray(self.env.sim.positions)[:, :2], np.asarray(self.env.sim.yaw))
        return super().act(obs, eval_mode)

    def see(self, depth: np.ndarray, position: np.ndarray, heading: np.ndarray) -> None:
        """Map a fresh frame (bench/depth_map_accuracy.py scores it here first)."""
        self.map.update(depth, position, heading)


class SeenPlanner(Planner):
    """The planner round the layout's obstacles that have come within `seen_within` metres (surface to drone
    centre) of some drone so far: the map of a perfect sensor of that range, beside MappedPlanner's cameras."""

    algo = "planner_seen"

    def __init__(self, env, gains: PlannerGains = PlannerGains(), seen_within: float = 10.0, **options) -> None:
        super().__init__(env, gains, **options)
        self.seen_within, self.seen = float(seen_within), None

    def reset(self) -> None:
        super().reset()
        self.seen = None

    def obstacle_centres(self) -> np.ndarray:
        layout = super().obstacle_centres()
        drones = np.asarray(self.env.sim.positions)[:, :2]
        near = (np.linalg.norm(layout[:, None] - drones[None], axis=-1) - self.env.config.obstacle_radius
                < self.seen_within).any(axis=1)
        self.seen = near if self.seen is None else self.seen | near
        return layout[self.seen]


def camera_env(scenario: str, mission_slots: bool = False, depth_max: float | None = None) -> dict:
    """The env kwargs of the `pixels` preset's camera ring, issue 17's 16-21 m starts (`depth_max`: the depth
    cameras' range, the preset's unless given)."""
    from swarm_mj.training.presets import pixels

    cfg = dataclasses.replace(pixels().env, approach_range=(16.0, 21.0), scenario=scenario,
                              mission_slots=mission_slots)
    if depth_max is not None:
        cfg = dataclasses.replace(cfg, depth_max=depth_max)
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}
