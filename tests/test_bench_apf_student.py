"""bench/apf_student.py: DAgger from the scripted ring into the state preset's SAC actor."""

import dataclasses
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import torch


os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from apf_student import Args, teach  # noqa: E402

from swarm_mj.evaluate import resolve_policy  # noqa: E402
from swarm_mj.training import presets  # noqa: E402
from swarm_mj.training.checkpoint import load_checkpoint  # noqa: E402


@pytest.mark.parametrize("reassign", [False, True])
def test_the_student_learns_the_apfs_actions_and_is_saved_as_a_state_sac_policy(tmp_path, reassign):
    result = teach(Args(rounds=2, steps_per_round=300, updates_per_round=300, reassign=reassign,
                        out=str(tmp_path / "student")))
    assert result["reassign"] is reassign
    first, second = result["rounds"]
    assert (first["flown_by"], second["flown_by"]) == ("apf", "student")
    assert second["decisions"] > first["decisions"] > 0
    ckpt = load_checkpoint(tmp_path / "student" / "policy.pt")
    assert ckpt["algo"] == "sac" and ckpt["observation"] == "state"
    assert ckpt["counters"]["env_steps"] == first["env_steps"] + second["env_steps"]
    # Fitted, the actor matches the APF far better than the untrained one did on the same kind of decisions.
    assert second["bc_loss"] < 0.5 * first["untrained_loss"]
    spec = resolve_policy(str(tmp_path / "student"))
    assert spec.algo == "sac" and spec.env_kwargs["observation"] == "state"


def test_the_rounds_fly_the_scenarios_asked_for(tmp_path):
    result = teach(Args(rounds=1, steps_per_round=200, updates_per_round=10, scenarios=("static", "dynamic"),
                        out=str(tmp_path / "student")))
    env = load_checkpoint(tmp_path / "student" / "policy.pt")["env_kwargs"]
    assert result["scenarios"] == ["static", "dynamic"] and tuple(env["scenario_mix"]) == ("static", "dynamic")


def test_a_swarm_size_mix_flies_every_size_and_labels_only_the_drones_that_fly(tmp_path):
    """With --swarm-size-mix the env holds the largest swarm and each episode flies one of the sizes; the
    decisions stored are those of the flying drones only, so a round's count is below what the full
    swarm would give, and the saved policy's env keeps the mix (distillation reads it from there)."""
    result = teach(Args(rounds=1, steps_per_round=1200, updates_per_round=5, swarm_size_mix=(3, 6),
                        out=str(tmp_path / "student")))
    env = load_checkpoint(tmp_path / "student" / "policy.pt")["env_kwargs"]
    assert env["num_drones"] == 6 and tuple(env["swarm_size_mix"]) == (3, 6)
    assert result["swarm_size_mix"] == [3, 6]
    (round_0,) = result["rounds"]
    repeat = presets.preset("state").action_repeat  # a decision every `repeat` steps of an episode
    decision_steps = round_0["env_steps"] / repeat + round_0["episodes"]  # at most, each episode rounded up
    # Seed 0 draws both sizes among these few episodes: fewer decisions than six drones would give.
    assert 0 < round_0["decisions"] < 6 * decision_steps - 3 * repeat
    assert round_0["decisions"] < 5.5 * round_0["env_steps"] / repeat


def test_a_student_of_the_pixels_presets_env_is_a_teacher_for_its_cameras(tmp_path):
    from swarm_mj.training.distill import DistillConfig, load_teacher, student_config

    teach(Args(preset="pixels", rounds=1, steps_per_round=100, updates_per_round=5, out=str(tmp_path / "student")))
    teacher = load_teacher(str(tmp_path / "student"))  # refused unless a shared-pool state SAC policy
    env = student_config(teacher, DistillConfig(teacher=str(tmp_path / "student"))).env
    # The student read only the neighbours the ring of cameras can see, and its cameras are the preset's.
    assert env.observation == "pixels" and env.visible_neighbours and env.num_cameras == 3


def test_a_student_goes_on_from_an_earlier_one(tmp_path):
    """--init loads an earlier student's actor, so every round is flown by it (none by the APF): at a
    vanishing learning rate the saved actor is the earlier one."""
    import torch

    teach(Args(rounds=1, steps_per_round=200, updates_per_round=50, out=str(tmp_path / "first")))
    result = teach(Args(rounds=1, steps_per_round=200, updates_per_round=1, lr=1e-12, seed=1,
                        init=str(tmp_path / "first"), out=str(tmp_path / "next")))
    (round_0,) = result["rounds"]
    assert round_0["flown_by"] == "student" and "init_loss" in round_0
    first, after = (load_checkpoint(tmp_path / name / "policy.pt")["agent"]["actor"] for name in ("first", "next"))
    assert all(torch.allclose(first[k], after[k], atol=1e-6) for k in first)


def test_init_from_a_run_directory_learns_from_its_decisions_again(tmp_path):
    """A run keeps every decision it labelled (decisions.npz); --init RUN starts its set with them, so a
    continuation does not fit its first round's few decisions alone."""
    from swarm_mj.training.loop_parts import load_arrays

    first = teach(Args(rounds=1, steps_per_round=200, updates_per_round=1, out=str(tmp_path / "first")))
    kept = first["rounds"][-1]["decisions"]
    assert len(load_arrays(tmp_path / "first" / "decisions.npz")["action"]) == kept
    result = teach(Args(rounds=1, steps_per_round=200, updates_per_round=1, seed=1, init=str(tmp_path / "first"),
                        out=str(tmp_path / "next")))
    (round_0,) = result["rounds"]
    assert result["init_decisions"] == kept and round_0["decisions"] > kept
    again = load_arrays(tmp_path / "next" / "decisions.npz")
    assert np.array_equal(again["state"][:kept], load_arrays(tmp_path / "first" / "decisions.npz")["state"])
    bare = teach(Args(rounds=1, steps_per_round=100, updates_per_round=1, init=str(tmp_path / "first" / "policy.pt"),
                      out=str(tmp_path / "bare")))
    assert bare["init_decisions"] == 0


def test_an_obstacle_count_mix_gives_the_env_the_largest_count_and_is_kept_in_the_policy(tmp_path):
    result = teach(Args(rounds=1, steps_per_round=100, updates_per_round=1, obstacle_count_mix=(0, 6),
                        out=str(tmp_path / "student")))
    env = load_checkpoint(tmp_path / "student" / "policy.pt")["env_kwargs"]
    assert result["obstacle_count_mix"] == [0, 6]
    assert env["num_obstacles"] == 6 and tuple(env["obstacle_count_mix"]) == (0, 6)


def test_an_approach_range_sets_the_rounds_starts_and_is_kept_in_the_policy(tmp_path):
    teach(Args(rounds=1, steps_per_round=100, updates_per_round=1, approach_range=(16.0, 21.0),
               out=str(tmp_path / "far")))
    assert tuple(load_checkpoint(tmp_path / "far" / "policy.pt")["env_kwargs"]["approach_range"]) == (16.0, 21.0)
    with pytest.raises(ValueError, match="approach_range"):
        teach(Args(rounds=1, steps_per_round=100, updates_per_round=1, approach_range=(21.0, 16.0),
                   out=str(tmp_path / "bad")))


def test_init_goes_on_from_a_student_of_another_swarm_size_and_refuses_other_observations(tmp_path):
    teach(Args(preset="pixels", rounds=1, steps_per_round=100, updates_per_round=1, swarm_size_mix=(3, 6),
               out=str(tmp_path / "six")))
    # The actor is one drone's: a student of a mix of up to 6 drones goes on with 5.
    result = teach(Args(preset="pixels", rounds=1, steps_per_round=100, updates_per_round=1,
                        init=str(tmp_path / "six"), out=str(tmp_path / "five")))
    assert result["rounds"][0]["flown_by"] == "student"
    # A student that read another observation per drone is refused, naming both shapes.
    ckpt = torch.load(tmp_path / "six" / "policy.pt", weights_only=False)
    ckpt["obs_shapes"] = {"state": [6, 18]}
    torch.save(ckpt, tmp_path / "other.pt")
    with pytest.raises(SystemExit, match=r"observation shapes per drone \{'state': \[18\]\} are not this env's "
                                         r"\{'state': \[24\]\}"):
        teach(Args(rounds=1, steps_per_round=100, updates_per_round=1, init=str(tmp_path / "other.pt"),
                   out=str(tmp_path / "refused")))


def test_the_planner_labels_the_decisions_and_bad_planner_gains_are_refused_by_name(tmp_path):
    from apf_student import make_teacher
    from planner_bars import Planner

    from swarm_mj.evaluate import EvalError
    from swarm_mj.train import make_env

    result = teach(Args(teacher="planner", gains="radius=1.95", rounds=1, steps_per_round=200, updates_per_round=10,
                        reassign=True, out=str(tmp_path / "student")))
    assert result["teacher"] == "planner:radius=1.95" and result["rounds"][0]["decisions"] > 0
    assert result["rounds"][0]["flown_by"] == "planner"  # round 0: the teacher flies
    env = make_env("swarm_mj/RoundUp-v0", {"observation": "state"})
    try:
        planner = make_teacher(env, "planner", "radius=1.95")
        assert isinstance(planner, Planner) and planner.plan_gains.radius == 1.95
        with pytest.raises(EvalError, match="'ring_radius=1.9'.*radius"):
            make_teacher(env, "planner", "ring_radius=1.9")
    finally:
        env.close()


def test_the_planner_refuses_a_swarm_size_mix_and_the_fleeing_target(tmp_path):
    for args in (Args(teacher="planner", swarm_size_mix=(3, 5)), Args(teacher="planner", scenarios=("static", "evasive"))):
        with pytest.raises(SystemExit, match="--teacher planner"):
            teach(dataclasses.replace(args, out=str(tmp_path / "x")))


def test_keeping_the_planners_slots_needs_the_planner_without_reassign(tmp_path):
    for args in (Args(keep_slots=True), Args(teacher="planner", keep_slots=True, reassign=True)):
        with pytest.raises(SystemExit, match="--keep-slots"):
            teach(dataclasses.replace(args, out=str(tmp_path / "x")))



class _StillStudent:
    """A student whose every action is zero acceleration: drones it flies alone hover where they start."""

    def act(self, obs, eval_mode=True):
        return np.zeros((len(obs["state"]), 2), np.float32)


def test_a_teacher_share_flies_that_part_of_the_students_decisions_by_the_teacher():
    from apf_student import fly, make_teacher

    from swarm_mj.train import make_env
    from swarm_mj.training.decision_set import DecisionSet

    env = make_env("swarm_mj/RoundUp-v0", {"observation": "state", "max_steps": 60})
    travel = {}
    try:
        for share in (0.0, 0.5):
            data = DecisionSet(400, {"state": env.observation_space["state"].shape[1:]}, 2, keys=("state",),
                               labels=("action",))
            stats = fly(env, make_teacher(env, "apf", None), _StillStudent(), data, 60, 4, True, False,
                        np.random.default_rng(3), share)
            assert stats["episodes"] == 1 and data.size == 15 * 5  # every decision labelled, whoever flew it
            travel[share] = float(np.linalg.norm(np.asarray(env.unwrapped.sim.velocities)[:, :2], axis=1).mean())
    finally:
        env.close()
    assert travel[0.0] < 0.05 < 0.3 < travel[0.5]  # hovering alone; the teacher's decisions set the drones going


def test_a_teacher_share_of_one_or_more_is_refused_by_name(tmp_path):
    with pytest.raises(SystemExit, match=r"--teacher-share 1.0 is not allowed; it must be in \[0, 1\)"):
        teach(Args(teacher_share=1.0, out=str(tmp_path / "x")))


def test_mission_slots_widen_an_init_student_that_acts_as_before_and_the_planner_flies_to_the_orders_slots(tmp_path):
    from apf_student import make_teacher

    from swarm_mj.train import make_env

    teach(Args(rounds=1, steps_per_round=100, updates_per_round=20, out=str(tmp_path / "plain")))
    result = teach(Args(teacher="planner", mission_slots=True, rounds=1, steps_per_round=100, updates_per_round=1,
                        lr=1e-12, init=str(tmp_path / "plain" / "policy.pt"), out=str(tmp_path / "ordered")))
    assert result["mission_slots"] and result["rounds"][0]["flown_by"] == "student"
    plain, ordered = (resolve_policy(str(tmp_path / name)) for name in ("plain", "ordered"))
    assert ordered.env_kwargs["mission_slots"] and not plain.env_kwargs.get("mission_slots", False)
    env = make_env("swarm_mj/RoundUp-v0", ordered.env_kwargs)
    try:
        env.reset(seed=5)
        before = torch.load(tmp_path / "plain" / "policy.pt", weights_only=False)["agent"]["actor"]["trunk.0.weight"]
        after = torch.load(tmp_path / "ordered" / "policy.pt", weights_only=False)["agent"]["actor"]["trunk.0.weight"]
        assert after.shape[1] == before.shape[1] + 2
        torch.testing.assert_close(after[:, :-2], before, atol=1e-6, rtol=0)  # lr 1e-12: the old weights as they were
        assert after[:, -2:].abs().max() < 1e-6  # the new inputs' weights start at 0
        planner = make_teacher(env, "planner", None)
        planner.act()
        np.testing.assert_allclose(planner.slots, env.unwrapped.target_xy + env.unwrapped.slot_offsets)
        with pytest.raises(SystemExit, match="--mission-slots"):
            teach(Args(mission_slots=True, out=str(tmp_path / "apf")))
    finally:
        env.close()


def test_a_mission_route_widens_the_student_by_the_corners_entries_and_needs_the_slots(tmp_path):
    teach(Args(rounds=1, steps_per_round=100, updates_per_round=20, out=str(tmp_path / "plain")))
    result = teach(Args(teacher="planner", mission_slots=True, mission_route=True, rounds=1, steps_per_round=100,
                        updates_per_round=1, lr=1e-12, init=str(tmp_path / "plain" / "policy.pt"),
                        out=str(tmp_path / "routed")))
    assert result["mission_route"] and resolve_policy(str(tmp_path / "routed")).env_kwargs["mission_route"]
    before, after = (torch.load(tmp_path / name / "policy.pt", weights_only=False)["agent"]["actor"]["trunk.0.weight"]
                     for name in ("plain", "routed"))
    assert after.shape[1] == before.shape[1] + 4 and after[:, -4:].abs().max() < 1e-6  # slot, corner: zero weights
    from swarm_mj import eval_cli

    argv = [str(tmp_path / "routed"), "--route-map", "field", "--episodes", "1", "--max-steps", "40", "--no-progress",
            "--out", str(tmp_path / "eval")]
    assert eval_cli.main(argv) == 0  # evaluate.py flies it with its route planned round the map named
    report = (tmp_path / "eval" / "report.json").read_text()
    assert "routed+route-field" in report and '"route_map": "field"' in report
    with pytest.raises(SystemExit, match="--mission-route .* needs --mission-slots"):
        teach(Args(teacher="planner", mission_route=True, out=str(tmp_path / "x")))


def test_an_action_repeat_labels_a_decision_every_k_steps_and_is_what_a_camera_student_inherits(tmp_path):
    """--action-repeat 2: the rounds decide (and label) every 2 steps, twice the preset's 4's decisions per env
    step; the saved policy decides every 2, and its camera student renders for each decision."""
    from swarm_mj.training.checkpoint import Policy
    from swarm_mj.training.distill import DistillConfig, load_teacher, student_config

    counts = {}
    for repeat in (None, 2):
        out = tmp_path / f"k{repeat}"
        (round_0,) = teach(Args(preset="pixels", rounds=1, steps_per_round=240, updates_per_round=1,
                                action_repeat=repeat, out=str(out)))["rounds"]
        counts[repeat] = round_0["decisions"] / round_0["env_steps"]
    assert 1.8 < counts[2] / counts[None] < 2.2
    assert Policy(load_checkpoint(tmp_path / "k2" / "policy.pt")).action_repeat == 2
    assert Policy(load_checkpoint(tmp_path / "kNone" / "policy.pt")).action_repeat == 4
    train = student_config(load_teacher(str(tmp_path / "k2")), DistillConfig(teacher=str(tmp_path / "k2")))
    assert (train.action_repeat, train.env.render_every) == (2, 2)
    for bad in (0, -3):
        with pytest.raises(SystemExit, match=f"--action-repeat {bad} is not allowed"):
            teach(Args(rounds=1, steps_per_round=10, action_repeat=bad, out=str(tmp_path / "bad")))
