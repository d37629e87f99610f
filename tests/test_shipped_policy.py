"""The policies shipped in results/ still round up: a change to the cameras, the observation layout,
the dynamics or the checkpoint format that would silently break one fails here."""

from pathlib import Path

import pytest
import torch

from swarm_mj import eval_cli
from swarm_mj import evaluate as ev

RESULTS = Path(__file__).resolve().parents[1] / "results"
# file -> what it must be: observation, dynamics, cameras per drone, and the fixed layouts it rounds up
# with no crash, flown with one torch thread (the float sums, and so a marginal episode, depend on the
# thread count; results/eval_pixels_quadrotor/layouts).
ALL = ("up", "down", "left", "right")
SHIPPED = {
    "pixels_quadrotor.pt": ("pixels", "quadrotor", 3, ALL),  # `python train.py --agent.encoder-channels 32 64 64`, seed 0
    # `python train.py --seed 0` / `1` / `2`, the default preset with its teacher pick (RESULTS.md's camera-only
    # row); seeds 1 and 2 crash drones into each other on one layout each (`down`, `left`)
    "pixels_preset_seed0.pt": ("pixels", "quadrotor", 3, ALL),
    "pixels_preset_seed1.pt": ("pixels", "quadrotor", 3, ("up", "left", "right")),
    "pixels_preset_seed2.pt": ("pixels", "quadrotor", 3, ("up", "down", "right")),
    "state_quadrotor.pt": ("state", "quadrotor", None, ALL),  # `python train.py state`, seed 0
    "sac_pixels_ring_aux_336k.pt": ("pixels", "point_mass", 3, ALL),  # camera-only asymmetric SAC from scratch
    "state_ring_student.pt": ("state", "quadrotor", None, ALL),  # bench/apf_student.py --reassign, 16 rounds
    # bench/apf_student.py --preset pixels --reassign --swarm-size-mix 3 4 5 6 8, 30 rounds: its layouts fly 8 drones
    "state_ring_sizes_student.pt": ("state", "quadrotor", None, ALL),
    # its camera student, then 6 rounds on a mix of obstacle counts too (BENCHMARKS.md, "A mix of obstacle
    # counts too"): with five drones among the layouts' 4 obstacles it rounds up two of the four
    "pixels_sizes_fields.pt": ("pixels", "quadrotor", 3, ("up", "down")),
    # the mixed-size ring student, 10 + 15 more rounds on 3-8 drones and 0-8 obstacles
    "state_ring_fields_student.pt": ("state", "quadrotor", None, ALL),
    # that student, 14 + 10 + 10 + 10 + 10 + 10 more rounds on static, dynamic and evasive targets (BENCHMARKS.md,
    # "The fleeing target" for the first three stages, "A fresh decision set" for the last three)
    "state_ring_targets_student.pt": ("state", "quadrotor", None, ALL),
    # its camera student (from the mixed-size cameras, 6 + 6 rounds on moving targets): `down` crashes a drone
    "pixels_targets.pt": ("pixels", "quadrotor", 3, ("up", "left", "right")),
    # the path planner taught by DAgger, each drone told its mission slot and its route's next corner (BENCHMARKS.md,
    # "The route as a mission order"), 20 rounds from state_ring_targets_student.pt; then its camera student
    # (6 + 6 rounds from pixels_targets.pt)
    "state_route_student.pt": ("state", "quadrotor", None, ALL),
    "pixels_route.pt": ("pixels", "quadrotor", 3, ALL),
    # both again, trained to decide every 2 steps (BENCHMARKS.md, "Trained to decide every 2 steps"): 8 state rounds
    # from state_route_student.pt's run, 6 camera rounds from pixels_route.pt's
    "state_route_10hz_student.pt": ("state", "quadrotor", None, ALL),
    "pixels_route_10hz.pt": ("pixels", "quadrotor", 3, ALL),
    # both again from those, taught the planner that feeds a moving target's velocity forward near the slot only
    # (planner:feed_within=2; BENCHMARKS.md, "The moving target's velocity fed forward near the slot only")
    "state_route_ff_student.pt": ("state", "quadrotor", None, ALL),
    "pixels_route_ff.pt": ("pixels", "quadrotor", 3, ALL),
}
# Trained to decide every 2 steps (10 Hz), their cameras rendering for each decision; the rest decide every 4.
TEN_HZ = ("state_route_10hz_student.pt", "pixels_route_10hz.pt", "state_route_ff_student.pt", "pixels_route_ff.pt")
# The default `pixels` preset's policies: they see the drones as their colliders.
DEFAULT_PRESET = ("pixels_quadrotor.pt", "pixels_preset_seed0.pt", "pixels_preset_seed1.pt", "pixels_preset_seed2.pt")
# The swarm and field a policy trained on a mix flies its layouts with (it holds the mix's largest: 8 and 8).
FLOWN = {name: {"num_drones": 5, "num_obstacles": 4} for name in ("pixels_sizes_fields.pt", "state_ring_fields_student.pt")}


@pytest.fixture(scope="module", params=sorted(SHIPPED))
def shipped(request):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the same sums whatever ran before and whatever the machine's cores
    spec = ev.resolve_policy(str(RESULTS / request.param))
    spec.env_kwargs = spec.env_kwargs | FLOWN.get(request.param, {})
    yield request.param, spec
    torch.set_num_threads(threads)


def test_shipped_policy_is_what_its_name_says(shipped):
    name, spec = shipped
    observation, dynamics, cameras, _ = SHIPPED[name]
    assert spec.algo == "sac" and spec.env_kwargs["observation"] == observation
    assert spec.env_kwargs["dynamics"] == dynamics
    if cameras:
        assert spec.env_kwargs["num_cameras"] == cameras and spec.env_kwargs["camera_fovy_deg"] == 120.0
    if name in DEFAULT_PRESET:
        assert spec.env_kwargs["visible_hulls"] and spec.env_kwargs["visible_neighbours"]
    assert spec.policy.action_repeat == (2 if name in TEN_HZ else 4)
    if cameras:
        assert spec.env_kwargs["render_every"] == spec.policy.action_repeat


def test_shipped_policy_still_rounds_up_its_layouts(shipped):
    name, spec = shipped
    layouts = SHIPPED[name][3]
    result = ev.evaluate(spec, "static", ev.episode_plan(None, list(layouts), seed=0))
    outcomes = [(e["layout"], e["success"], sum(e["collisions"].values())) for e in result.per_episode]
    assert all(success and crashes == 0 for _, success, crashes in outcomes), outcomes


def clearances(policies: tuple[str, ...], scenario: str, plan: list) -> dict[str, float]:
    """Each shipped policy's obstacle clearance on the one-episode `plan`, which every one of them must round up."""
    clearance = {}
    for name in policies:
        (episode,) = ev.evaluate(ev.resolve_policy(str(RESULTS / name)), scenario, plan).per_episode
        assert episode["success"], name
        clearance[name] = episode["min_obstacle_clearance"]
    return clearance


def test_told_its_route_the_camera_policy_keeps_the_planners_berth_where_the_ring_student_skims_the_obstacles(
        one_torch_thread):
    """On the `up` layout the route's camera student keeps about 2 m from the cylinders, the three-target camera
    policy that was never told a route about 1 m (BENCHMARKS.md, "The route as a mission order")."""
    clearance = clearances(("pixels_route.pt", "pixels_targets.pt"), "static", ev.episode_plan(None, ["up"], seed=0))
    assert clearance["pixels_route.pt"] > 1.9 > 1.5 > clearance["pixels_targets.pt"], clearance


def test_deciding_every_2_steps_the_route_policy_keeps_the_hold_its_held_decisions_broke(one_torch_thread):
    """On the `left` layout, deciding every 4 steps as trained, a drone of the route's camera policy overshoots its slot
    out of the capture radius and the round-up comes 16 steps late; deciding every 2 (evaluate.py --action-repeat 2)
    it holds (BENCHMARKS.md, "Deciding every 2 steps")."""
    steps = {}
    for repeat in (4, 2):
        spec = ev.resolve_policy(str(RESULTS / "pixels_route.pt"))
        eval_cli.decide_every(repeat, [spec])  # evaluate.py --action-repeat: a fresh frame at each decision
        (episode,) = ev.evaluate(spec, "static", ev.episode_plan(None, ["left"], seed=0)).per_episode
        assert episode["success"], repeat
        steps[repeat] = episode["efficiency_steps"]
    assert steps[2] + 10 < steps[4], steps


def test_taught_to_lead_a_moving_target_only_near_the_ring_the_camera_policy_keeps_off_the_cylinders(one_torch_thread):
    """A moving target (seed 208700): the camera policy taught the planner with planner:feed_within=2 keeps more than
    2.2 m from the cylinders; pixels_route_10hz.pt, taught the planner that fed the target's velocity forward all the
    way in, is pushed off its route round them to under 1.9 m (BENCHMARKS.md, "The moving target's velocity fed
    forward near the slot only": the same on 97 of 100 held-out episodes)."""
    clearance = clearances(("pixels_route_ff.pt", "pixels_route_10hz.pt"), "dynamic", ev.episode_plan(1, None, seed=208700))
    assert clearance["pixels_route_ff.pt"] > 2.2 and clearance["pixels_route_10hz.pt"] < 1.9, clearance


def test_the_ring_student_surrounds_the_target_where_rl_policies_clump(one_torch_thread):
    """On the four layouts its largest bearing gap averages 88° and its ring spacing 1.96 m (the RL
    policies': 150-200°, under 1.2 m; a ring of five has 72°)."""
    spec = ev.resolve_policy(str(RESULTS / "state_ring_student.pt"))
    result = ev.evaluate(spec, "static", ev.episode_plan(None, list(ALL), seed=0))
    gaps = [e["max_bearing_gap_deg"] for e in result.per_episode]
    spacing = [e["ring_inter_uav_distance"] for e in result.per_episode]
    assert sum(gaps) / len(gaps) <= 110.0 and sum(spacing) / len(spacing) >= 1.6, (gaps, spacing)


def bare_and_guarded(policy: str, scenario: str, seed: int, **guards) -> tuple[dict, dict]:
    """One episode's metrics flown bare and behind `guards` (PolicySpec fields: geofence, depth_shield); the
    tests that call it run on one torch thread."""
    bare, guarded = (ev.resolve_policy(str(RESULTS / policy)) for _ in range(2))
    for name, margin in guards.items():
        setattr(guarded, name, margin)
    plan = ev.episode_plan(1, None, seed=seed)
    return tuple(ev.evaluate(spec, scenario, plan).per_episode[0] for spec in (bare, guarded))


def test_the_geofence_keeps_the_camera_policy_on_a_fleeing_target_it_loses_without(one_torch_thread):
    """Held-out evasive episode 204045 (BENCHMARKS.md, "A braking geofence"): without the fence two drones of
    `results/pixels_targets.pt` leave the field and the episode times out; behind it none does, and the swarm
    rounds the target up."""
    without, behind = bare_and_guarded("pixels_targets.pt", "evasive", 204045, geofence=0.5)
    assert without["collisions"]["region"] >= 1 and not without["success"], without["collisions"]
    assert behind["success"] and behind["collisions"]["region"] == 0, behind["collisions"]


def test_behind_the_geofence_the_route_policy_rounds_up_a_fleeing_target_it_was_never_trained_on(one_torch_thread):
    """Held-out evasive episode 208900 (BENCHMARKS.md, "The fleeing target, flown by the route's camera policy"):
    bare, a drone of `results/pixels_route_ff.pt` follows the target out of the field and the episode times out;
    behind the geofence none leaves and the swarm rounds it up, with no crash."""
    without, behind = bare_and_guarded("pixels_route_ff.pt", "evasive", 208900, geofence=0.5)
    assert without["collisions"]["region"] >= 1 and not without["success"], without["collisions"]
    assert behind["success"] and not any(behind["collisions"].values()), behind["collisions"]


def test_the_depth_shield_keeps_a_preset_student_from_the_collisions_it_loses_an_episode_to(one_torch_thread):
    """Held-out static episode 204302 (BENCHMARKS.md, "A braking shield from the depth cameras"): bare, four drones
    of the `pixels` preset's seed-2 student collide and the episode is lost; behind the shield none does, and the
    swarm rounds the target up."""
    without, behind = bare_and_guarded("pixels_preset_seed2.pt", "static", 204302, depth_shield=0.3)
    assert without["collisions"]["drone"] >= 2 and not without["success"], without["collisions"]
    assert behind["success"] and sum(behind["collisions"].values()) == 0, behind["collisions"]


def test_planned_wider_of_the_cylinders_the_route_policy_flies_wider_of_them(one_torch_thread):
    """Moving-target episode 908900 behind the depth shield (BENCHMARKS.md, "The mission route's planned clearance"):
    with its route planned 2.4 m clear, as trained, a drone of `results/pixels_route_ff.pt` passes 1.7 m from a
    cylinder; planned 2.5 m clear (evaluate.py --route-clearance 2.5) the swarm keeps more than 2.4 m, and rounds the
    target up either way."""
    episode = {}
    for clearance in (2.4, 2.5):
        spec = ev.resolve_policy(str(RESULTS / "pixels_route_ff.pt"))
        spec.depth_shield, spec.env_kwargs = 0.3, spec.env_kwargs | {"mission_clearance": clearance}
        (episode[clearance],) = ev.evaluate(spec, "dynamic", ev.episode_plan(1, None, seed=908900)).per_episode
        assert episode[clearance]["success"], clearance
    assert episode[2.4]["min_obstacle_clearance"] < 1.9 < 2.4 < episode[2.5]["min_obstacle_clearance"], episode
