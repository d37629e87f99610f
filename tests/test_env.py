"""The joint Gymnasium env and the PettingZoo adapter against their APIs and the task's contract."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import swarm_mj
from swarm_mj.envs.roundup import CRASH_OBSTACLE, CRASH_REGION, RoundUpEnv

RING = [[-5 + 1.4 * np.cos(a), 3 + 1.4 * np.sin(a)] for a in np.arange(5) * 2 * np.pi / 5]
FAR_OBSTACLES = [[-15, -15], [5, -15], [-15, 5], [5, 5]]


def make(**kw):
    kw.setdefault("dynamics", "point_mass")
    return gym.make(swarm_mj.ENV_ID, **kw)


@pytest.mark.parametrize("observation", ["state", "pixels"])
@pytest.mark.parametrize("dynamics", ["point_mass", "quadrotor"])
def test_gymnasium_check_env(observation, dynamics):
    env = make(observation=observation, dynamics=dynamics, max_steps=30)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_a_camera_ring_gives_strip_images_and_passes_the_env_checker():
    env = make(observation="pixels", num_cameras=3, camera_fovy_deg=120.0, camera_size=(16, 16), max_steps=30)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space["gray"].shape == obs["gray"].shape == obs["depth"].shape == (5, 16, 48)
    env.close()


@pytest.mark.filterwarnings("ignore:reset options .* are ignored")  # the API test passes arbitrary options
def test_pettingzoo_parallel_api():
    env = swarm_mj.parallel_env(dynamics="point_mass", max_steps=40)
    parallel_api_test(env, num_cycles=60)


def test_pettingzoo_agents_are_the_drones_that_fly_this_episode():
    env = swarm_mj.parallel_env(dynamics="point_mass", max_steps=40, num_drones=6, swarm_size_mix=(2, 4))
    parallel_api_test(env, num_cycles=60)
    sizes = set()
    for seed in range(8):
        obs, infos = env.reset(seed=seed)
        present = env.unwrapped.batch.present[0]
        assert env.agents == [f"uav_{i}" for i in np.flatnonzero(present)] and set(obs) == set(infos) == set(env.agents)
        sizes.add(len(env.agents))
        flying = list(env.agents)
        obs, rewards, *_ = env.step({a: env.action_space(a).sample() for a in flying})
        assert set(rewards) == set(obs) == set(flying)  # the parked drones are never stepped as agents
    assert sizes == {2, 4}
    env.close()


def test_neighbour_velocities_widen_the_state_and_pass_the_env_checker():
    env = make(neighbour_velocities=True, max_steps=30)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert env.observation_space["state"].shape == obs["state"].shape == (5, 24)
    env.close()


def test_proprio_neighbours_give_the_pixel_actor_the_neighbour_entries_of_the_state():
    env = make(observation="pixels", camera_size=(16, 16), proprio_neighbours=True, neighbour_velocities=True)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    assert env.observation_space["proprio"].shape == obs["proprio"].shape == (5, 8 + 12)
    np.testing.assert_array_equal(obs["proprio"][:, :8], obs["state"][:, :8])
    np.testing.assert_array_equal(obs["proprio"][:, 8:], obs["state"][:, 12:])  # positions, then velocities
    env.close()


def test_spaces_match_contract_in_pixel_mode():
    env = make(observation="pixels", camera_size=(32, 48))
    obs, info = env.reset(seed=0)
    assert obs["state"].shape == (5, 18) and obs["proprio"].shape == (5, 8)
    assert obs["gray"].shape == (5, 32, 48) and obs["gray"].dtype == np.uint8
    assert obs["depth"].shape == (5, 32, 48) and env.unwrapped.depth_max == 10.0
    assert env.action_space.shape == (5, 2)
    env.close()


def test_seeded_determinism():
    def rollout():
        env = make(dynamics="quadrotor")
        env.reset(seed=7)
        env.action_space.seed(3)
        out = [env.step(env.action_space.sample())[1] for _ in range(20)]
        return out, env.unwrapped.sim.positions.copy()

    (r1, p1), (r2, p2) = rollout(), rollout()
    assert r1 == r2
    np.testing.assert_array_equal(p1, p2)


def test_team_reward_is_sum_of_agent_rewards_which_is_sum_of_terms():
    env = make()
    env.reset(seed=1)
    for _ in range(10):
        _, reward, _, _, info = env.step(env.action_space.sample())
        total = sum(info["reward_terms"].values())
        np.testing.assert_allclose(info["agent_rewards"], total)
        assert reward == pytest.approx(info["agent_rewards"].sum())
    env.close()


def fly_drone_0_into_an_obstacle(env):
    """Drone 0 starts 2 m from an obstacle's surface and is pushed into it, the others hover far off;
    returns the push and the crash step's obs and info."""
    drones = [[-10, -5], [-12, -18], [-9, -18], [-6, -18], [-3, -18]]
    env.reset(seed=0, options={"drones": drones, "obstacles": [[-7, -5], [-15, 5], [5, 5], [5, -10]], "target": [5, -5]})
    push = np.zeros((5, 2), np.float32)
    push[0] = [1, 0]
    for _ in range(100):
        obs, _, _, _, info = env.step(push)
        if info["crashed"][0]:
            break
    return push, obs, info


@pytest.mark.parametrize("dynamics", ["point_mass", "quadrotor"])
def test_flying_into_an_obstacle_crashes_and_freezes_the_drone(dynamics):
    env = make(dynamics=dynamics)
    push, _, info = fly_drone_0_into_an_obstacle(env)
    assert info["crashed"][0] and info["crash_kind"][0] == CRASH_OBSTACLE and not info["crashed"][1:].any()
    frozen = info["positions"][0].copy()
    for _ in range(5):
        _, _, _, _, info = env.step(push)
    np.testing.assert_allclose(info["positions"][0], frozen, atol=1e-6)
    assert info["agent_rewards"][0] == 0.0
    env.close()


def test_leaving_the_region_is_a_crash():
    env = make()
    env.reset(seed=0, options={"drones": [[9, -5], [-12, -18], [-9, -18], [-6, -18], [-3, -18]],
                               "obstacles": [[-15, 5], [-3, 5], [5, 5], [-15, -10]], "target": [-5, -5]})
    push = np.zeros((5, 2), np.float32)
    push[0] = [1, 0]
    for _ in range(40):
        _, _, _, _, info = env.step(push)
    assert info["crashed"][0] and info["crash_kind"][0] == CRASH_REGION
    env.close()


def test_rounded_up_after_hold_steps_terminates():
    env = make(hold_steps=10)
    env.reset(seed=0, options={"drones": RING, "obstacles": FAR_OBSTACLES, "target": [-5, 3]})
    still = np.zeros((5, 2), np.float32)
    flags = []
    for _ in range(10):
        _, _, term, trunc, info = env.step(still)
        flags.append((info["rounded_up"], term))
    assert flags[:9] == [(False, False)] * 9 and flags[9] == (True, True)
    assert (info["reward_terms"]["goal"] == 100.0).all()
    env.close()


def test_truncated_at_max_steps():
    env = make(max_steps=5)
    env.reset(seed=0)
    for _ in range(5):
        _, _, term, trunc, _ = env.step(np.zeros((5, 2), np.float32))
    assert trunc and not term


@pytest.mark.parametrize("kw, message", [
    ({"scenario": "chase"}, "scenario='chase'"), ({"observation": "rgb"}, "observation='rgb'"),
    ({"dynamics": "jet"}, "dynamics='jet'"), ({"num_drones": 0}, "num_drones=0"),
    ({"camera_size": (64,)}, "camera_size"), ({"depth_max": -1.0}, "depth_max=-1.0"),
    ({"render_mode": "human"}, "render_mode='human'"), ({"max_steps": 2.5}, "max_steps=2.5"),
    ({"neighbour_velocities": "yes"}, "neighbour_velocities='yes'"), ({"neighbour_scale": 0.0}, "neighbour_scale=0.0"),
    ({"proprio_neighbours": 1}, "proprio_neighbours=1"), ({"camera_fovy_deg": 180.0}, "camera_fovy_deg=180.0"),
    ({"visible_neighbours": "yes"}, "visible_neighbours='yes'"), ({"num_cameras": 2}, "num_cameras=2"),
    ({"scenario_mix": "static"}, "scenario_mix='static'"),
    ({"scenario_mix": ("static", "chase")}, "scenario_mix=('static', 'chase')"),
    ({"swarm_size_mix": (0, 5)}, "swarm_size_mix=(0, 5)"), ({"swarm_size_mix": (3, 6)}, "swarm_size_mix=(3, 6)"),
    ({"swarm_size_mix": 3}, "swarm_size_mix=3"), ({"camera_floor": "grass"}, "camera_floor='grass'.*'checker', 'plain'"),
    ({"obstacle_count_mix": (0, 5)}, "obstacle_count_mix=(0, 5)"), ({"obstacle_count_mix": "2"}, "obstacle_count_mix='2'"),
])
def test_bad_constructor_keywords(kw, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        RoundUpEnv(**kw)


@pytest.mark.parametrize("action, message", [
    (np.full((5, 2), np.nan, np.float32), "NaN"), (np.zeros((4, 2), np.float32), "shape"), (np.zeros(10), "shape"),
])
def test_bad_actions(action, message):
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_dynamic_target_moves_and_its_velocity_is_observed():
    env = make(scenario="dynamic", trajectory="circle")
    obs, info = env.reset(seed=0)
    start = info["target_position"].copy()
    for _ in range(40):
        obs, _, _, _, info = env.step(np.zeros((5, 2), np.float32))
    assert np.linalg.norm(info["target_position"] - start) > 0.5
    speed = np.linalg.norm(info["target_velocity"])
    assert speed == pytest.approx(env.unwrapped.config.target_speed, rel=0.02)
    np.testing.assert_allclose(obs["state"][0, 6:8], info["target_velocity"] / 2.0, atol=1e-6)


def test_a_scenario_mix_gives_each_episode_one_of_its_targets():
    env = make(scenario_mix=("static", "dynamic", "evasive"), max_steps=300)
    drawn = {}
    for seed in range(12):
        _, info = env.reset(seed=seed)
        start = info["target_position"].copy()
        scenario = env.unwrapped.batch.scenario[0]
        for t in range(240):  # straight at the target: an evasive one flees once a drone is within 6 m
            to_target = info["target_position"][:2] - info["positions"][:, :2]
            action = to_target / np.linalg.norm(to_target, axis=1, keepdims=True)
            _, _, terminated, truncated, info = env.step(action.astype(np.float32))
            if t == 20:  # the drones start 16-21 m away: only the dynamic target has moved yet
                early = np.linalg.norm(info["target_position"] - start) > 0.5
            if terminated or truncated:
                break
        moved = np.linalg.norm(info["target_position"] - start) > 0.5
        drawn.setdefault(scenario, set()).add((bool(early), bool(moved)))
    assert drawn == {"static": {(False, False)}, "dynamic": {(True, True)}, "evasive": {(False, True)}}
    plain = make(scenario="dynamic")
    plain.reset(seed=0)
    assert plain.unwrapped.batch.scenario == ["dynamic"]


@pytest.mark.parametrize("dynamics", ["point_mass", "quadrotor"])
def test_a_swarm_size_mix_flies_the_drawn_number_and_leaves_the_rest_out_of_everything(dynamics):
    env = make(num_drones=6, swarm_size_mix=(3, 6), dynamics=dynamics, neighbour_velocities=True)
    plain = make(num_drones=6, dynamics=dynamics)
    rng, flown = np.random.default_rng(0), set()
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        n = int(info["present"].sum())
        flown.add(n)
        assert info["present"].tolist() == [True] * n + [False] * (6 - n)  # the first n fly
        _, start = plain.reset(seed=seed)
        np.testing.assert_allclose(info["positions"][:n], start["positions"][:n])  # from the layout's starts
        parked = info["positions"][n:].copy()
        for _ in range(30):
            obs, _, _, _, info = env.step(rng.uniform(-1, 1, (6, 2)).astype(np.float32))
        np.testing.assert_allclose(info["positions"][n:], parked, atol=1e-6)  # held still, far away
        assert not info["crashed"][n:].any() and (info["agent_rewards"][n:] == 0).all()
        assert (info["agent_rewards"][:n] != 0).all()
        if n == 3:  # 2 others fly: the third neighbour (position state[16:18], velocity [22:24]) is missing
            np.testing.assert_allclose(obs["state"][:n, 16:18], 5.0)
            np.testing.assert_allclose(obs["state"][:n, 22:24], 0.0)
            assert (np.abs(obs["state"][:n, 12:16]) < 5.0).any()
    assert flown == {3, 6}


def test_absent_drones_cameras_are_not_drawn_and_the_others_see_as_before():
    env = make(observation="pixels", num_drones=4, swarm_size_mix=(2,), camera_size=(16, 16))
    obs, _ = env.reset(seed=0)
    assert not obs["gray"][2:].any() and not obs["depth"][2:].any()
    gray, depth = env.unwrapped.batch.cameras.render(env.unwrapped.data)  # every camera drawn
    np.testing.assert_array_equal(obs["gray"][:2], gray[:2])
    np.testing.assert_array_equal(obs["depth"][:2], depth[:2])
    assert obs["depth"][:2].std() > 0
    env.close()


def test_a_crashed_drones_cameras_are_off_and_the_others_see_as_before():
    env = make(observation="pixels", camera_size=(16, 16))
    _, obs, info = fly_drone_0_into_an_obstacle(env)
    assert info["crashed"][0] and not info["crashed"][1:].any()
    assert not obs["gray"][0].any() and not obs["depth"][0].any()  # drawn every step: off from the crash step
    gray, depth = env.unwrapped.batch.cameras.render(env.unwrapped.data)  # every camera drawn
    np.testing.assert_array_equal(obs["gray"][1:], gray[1:])
    np.testing.assert_array_equal(obs["depth"][1:], depth[1:])
    assert depth[0].std() > 0  # drawn, it would see
    env.close()


def test_an_obstacle_count_mix_stands_the_drawn_number_and_the_rest_read_as_missing():
    env, plain = make(num_obstacles=4, obstacle_count_mix=(0, 2)), make(num_obstacles=4)
    standing = set()
    for seed in range(8):
        obs, info = env.reset(seed=seed)
        _, start = plain.reset(seed=seed)
        np.testing.assert_allclose(info["positions"], start["positions"])  # the same layout
        near = np.linalg.norm(env.unwrapped.batch.sim.obstacle_xy[0], axis=1) < 100
        m = int(near.sum())
        standing.add(m)
        np.testing.assert_allclose(env.unwrapped.batch.sim.obstacle_xy[0][:m], plain.unwrapped.batch.sim.obstacle_xy[0][:m])
        if m == 0:  # both nearest-obstacle entries (state[8:12]) read as missing: the far corner
            np.testing.assert_allclose(obs["state"][:, 8:12], 5.0)
            assert (info["obstacle_clearance"] > 900).all()
    assert standing == {0, 2}


def test_the_present_drones_alone_round_up():
    env = make(num_drones=7, swarm_size_mix=(5,), hold_steps=10)
    _, info = env.reset(seed=0, options={"drones": RING + [[-15, 10], [5, -5]], "obstacles": FAR_OBSTACLES,
                                         "target": [-5, 3]})
    assert info["present"].sum() == 5
    for _ in range(10):
        _, _, terminated, _, info = env.step(np.zeros((7, 2), np.float32))
    assert info["rounded_up"] and terminated


def test_rgb_array_render_gives_an_overview_frame():
    env = make(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 1
    env.close()


@pytest.mark.parametrize("k", [1, 3, 7])
def test_nearest_lists_the_k_closest_unhidden_points_nearest_first_and_pads_the_rest(k):
    """Against a stable argsort of the distances: 4 worlds of 5 origins and 6 points, some hidden, one
    exact tie (the lower index lists first); fewer than k candidates pad with the far corner and -1."""
    from swarm_mj.task.observations import FAR, _nearest

    rng = np.random.default_rng(7)
    origin, others = rng.uniform(-9, 9, (4, 5, 2)), rng.uniform(-9, 9, (4, 6, 2))
    origin[0, 0], others[0, 1], others[0, 4] = (1.0, 2.0), (4.0, 6.0), (-2.0, -2.0)  # both exactly 5 m away
    hidden = rng.random((4, 5, 6)) < 0.3
    hidden[0, 0, [1, 4]] = False
    offsets, index = _nearest(origin, others, k, hidden)
    for w in range(4):
        for i in range(5):
            d = np.linalg.norm(others[w] - origin[w, i], axis=-1)
            listed = [j for j in np.argsort(d, kind="stable") if not hidden[w, i, j]][:k]
            np.testing.assert_array_equal(index[w, i, :len(listed)], listed)
            np.testing.assert_array_equal(offsets[w, i, :len(listed)], others[w, listed] - origin[w, i])
            assert np.all(index[w, i, len(listed):] == -1) and np.all(offsets[w, i, len(listed):] == FAR)
    one_world = _nearest(origin[2], others[2], k)  # one world's (N, 2) and (M, 2), nothing hidden
    assert one_world[0].shape == (5, k, 2) and np.all(one_world[1][:, :min(k, 6)] >= 0)
