"""The scripted APF's ring: slots for the drones that fly."""

import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from swarm_mj.baselines.apf import APFController, APFGains  # noqa: E402
from swarm_mj.envs.roundup import RoundUpEnv  # noqa: E402


def bearings(offsets: np.ndarray) -> np.ndarray:
    return np.sort(np.degrees(np.arctan2(offsets[:, 1], offsets[:, 0])) % 360.0)


def test_a_swarm_of_three_in_an_eight_drone_model_takes_a_ring_of_three():
    env = RoundUpEnv(num_drones=8, swarm_size_mix=(3,), observation="state")
    env.reset(seed=3)
    apf = APFController(env, APFGains())
    apf.act()
    present = env.present
    assert present.sum() == 3
    gaps = np.diff(bearings(apf._slots_offset[present]), append=bearings(apf._slots_offset[present])[0] + 360.0)
    # Three slots 120 degrees apart on the ring, not three of eight slots 45 degrees apart.
    np.testing.assert_allclose(gaps, 120.0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(apf._slots_offset[present], axis=1), APFGains().ring_radius)
    env.close()


def last_info(env, apf: APFController) -> dict:
    """The info of the last step of one episode the APF flies from the env's current state."""
    over, info = False, {}
    while not over:
        _, _, terminated, truncated, info = env.step(apf.act())
        over = terminated or truncated
    env.close()
    return info


def test_the_apf_rounds_up_three_of_eight_drones():
    env = RoundUpEnv(num_drones=8, swarm_size_mix=(3,), observation="state")
    env.reset(seed=4)
    info = last_info(env, APFController(env, APFGains(ring_radius=1.85, v_cap=1.95, drone_range=2.1)))
    assert info["rounded_up"] and not info["crashed"].any()


def test_eight_or_more_drones_take_the_assignment_of_least_total_travel():
    from itertools import permutations

    from swarm_mj.baselines.apf import _best_permutation

    rng = np.random.default_rng(0)
    perms = np.array(list(permutations(range(8))))
    for _ in range(5):
        cost = rng.uniform(0.0, 20.0, (8, 8))
        best = cost[np.arange(8)[None, :], perms].sum(axis=1).min()
        perm = _best_permutation(cost)
        assert sorted(perm) == list(range(8))
        np.testing.assert_allclose(cost[np.arange(8), perm].sum(), best)


def test_chord_range_keeps_the_drone_repulsion_inside_the_ring_s_slot_spacing():
    from swarm_mj.baselines.apf import for_ring

    gains = APFGains(ring_radius=1.85, drone_range=2.1, chord_range=0.92)
    eight = 2 * 1.85 * np.sin(np.pi / 8)  # 1.42 m between neighbouring slots
    np.testing.assert_allclose(for_ring(gains, 8).drone_range, 0.92 * eight)
    assert for_ring(gains, 3).drone_range == 2.1  # 3.2 m apart: the range is drone_range's
    assert for_ring(APFGains(drone_range=2.1), 8).drone_range == 2.1  # chord_range 0: off


def test_the_apf_rounds_up_eight_drones_with_the_chord_range():
    env = RoundUpEnv(num_drones=8, observation="state")
    env.reset(seed=5)
    info = last_info(env, APFController(env, APFGains(ring_radius=1.85, v_cap=1.95, drone_range=2.1, chord_range=0.92)))
    assert info["rounded_up"] and not info["crashed"].any()
