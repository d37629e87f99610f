"""bench/apf_student.py: DAgger from the scripted ring into the state preset's SAC actor."""

import os
import sys
from pathlib import Path

import pytest


os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from apf_student import Args, teach  # noqa: E402

from swarm_mj.evaluate import resolve_policy  # noqa: E402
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


def test_a_student_of_the_pixels_presets_env_is_a_teacher_for_its_cameras(tmp_path):
    from swarm_mj.training.distill import DistillConfig, load_teacher, student_config

    teach(Args(preset="pixels", rounds=1, steps_per_round=100, updates_per_round=5, out=str(tmp_path / "student")))
    teacher = load_teacher(str(tmp_path / "student"))  # refused unless a shared-pool state SAC policy
    env = student_config(teacher, DistillConfig(teacher=str(tmp_path / "student"))).env
    # The student read only the neighbours the ring of cameras can see, and its cameras are the preset's.
    assert env.observation == "pixels" and env.visible_neighbours and env.num_cameras == 3
