"""The presets behind `python train.py [PRESET]`, the nested flags, and configs saved before sections."""

import json

import fake_swarm  # noqa: F401  (registers FakeSwarm-v0)
import pytest
import torch
from configs import flat_config

from swarm_mj.training.checkpoint import load_checkpoint, load_policy
from swarm_mj.training.presets import PRESETS, parse_cli, reference_minutes
from swarm_mj.training.train_config import TrainConfig
from swarm_mj.train import train


def test_plain_train_py_is_the_camera_only_quadrotor_preset():
    cfg = parse_cli([])
    assert (cfg.obs, cfg.env.dynamics, cfg.env.scenario, cfg.algo) == ("pixels", "quadrotor", "static", "sac")
    assert cfg.env.num_cameras == 3 and cfg.env.visible_neighbours and cfg.env.render_every == 4
    assert cfg.env.visible_hulls  # a level neighbour covers no pixel of the 40 x 40 ring without
    assert cfg.dagger.teacher_steps == 150_000 and cfg.total_steps == cfg.dagger.env_steps
    assert cfg.agent.encoder_channels == (16, 32, 32)
    assert cfg.dagger.rounds == 6 and cfg.dagger.num_worlds == 8 and cfg.num_worlds == 1  # the teacher: one world
    assert cfg.dagger.pick_from == 5 and cfg.dagger.pick_episodes == 100  # DAgger's teacher: the best of the last five
    assert reference_minutes(cfg) == "about 31 minutes"  # 150k at 320/s + 500 flights at 2.4/s + 120k at 100/s


def test_each_preset_is_a_valid_config_and_flags_override_it():
    state = parse_cli(["state"])
    assert (state.obs, state.env.dynamics, state.total_steps, state.agent.actor_lr, state.agent.mirror) == \
        ("state", "quadrotor", 150_000, 1e-3, True)
    # Its learner is the recipe at half the batch; the camera preset's teacher keeps the recipe's 256.
    assert state.agent.batch_size == 128 and parse_cli(["pixels"]).agent.batch_size == 256
    assert parse_cli(["paper"]) == TrainConfig()  # the paper's Table 2 and its forward camera
    assert TrainConfig().env.num_cameras == 1 and TrainConfig().agent.actor_lr == 1e-4
    cfg = parse_cli(["state", "--env.dynamics", "point_mass", "--agent.actor-lr", "3e-4", "--seed", "2"])
    assert (cfg.env.dynamics, cfg.agent.actor_lr, cfg.seed, cfg.agent.mirror) == ("point_mass", 3e-4, 2, True)
    # Flags before any preset name go to the default preset.
    assert parse_cli(["--total-steps", "5"]).total_steps == 5 and parse_cli(["--total-steps", "5"]).obs == "pixels"


def test_help_lists_the_presets_and_a_bad_flag_is_one_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        parse_cli(["--help"])
    assert exit_info.value.code == 0
    shown = capsys.readouterr().out
    assert all(name in shown for name in PRESETS) and "default: pixels" in shown
    with pytest.raises(SystemExit) as exit_info:
        parse_cli(["state", "--env.scenario", "chase"])
    assert exit_info.value.code == 2 and "chase" in capsys.readouterr().err


def test_every_knob_explains_itself_in_help(capsys):
    with pytest.raises(SystemExit):
        parse_cli(["pixels", "--help"])
    shown = capsys.readouterr().out
    for flag in ("--env.num-cameras", "--agent.mirror", "--agent.crash-penalty", "--dagger.teacher-steps",
                 "--ppo.clip", "--env.visible-neighbours"):
        assert flag in shown, flag
    assert "outweigh" in shown  # the crash penalty's reason, from its field's docstring


def test_to_dict_round_trips_through_json():
    cfg = parse_cli(["pixels", "--seed", "3"])
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_a_flat_config_of_an_older_run_loads_and_resumes(tmp_path):
    """Runs saved before the sections (one flat dict, as the shipped policy's) resume with their settings."""
    out = train(flat_config(env_id="FakeSwarm-v0", obs="state", num_drones=2, max_steps=20, total_steps=80,
                            learning_starts=40, batch_size=16, checkpoint_every=40, torch_threads=1,
                            actor_lr=5e-4, out=str(tmp_path / "run")))
    latest = out / "checkpoints" / "latest.pt"
    ckpt = torch.load(latest, weights_only=True)
    flat = {"algo": "sac", "obs": "state", "env_id": "FakeSwarm-v0", "num_drones": 2, "max_steps": 20,
            "total_steps": 80, "learning_starts": 40, "batch_size": 16, "checkpoint_every": 40,
            "torch_threads": 1, "actor_lr": 5e-4, "action_repeat": 4, "n_step": 3, "out": str(out),
            "ppo_epochs": 10, "clip_coef": 0.2}
    ckpt["train_config"] = flat
    torch.save(ckpt, latest)
    train(TrainConfig(resume=str(out), total_steps=120))
    resumed = load_checkpoint(out / "policy.pt")
    assert resumed["counters"]["env_steps"] == 120
    nested = TrainConfig.from_dict(resumed["train_config"])
    assert (nested.agent.actor_lr, nested.agent.batch_size, nested.ppo.epochs, nested.env.num_drones) == (5e-4, 16, 10, 2)
    assert load_policy(out).action_repeat == 4


def test_the_shipped_flat_checkpoint_reads_as_its_sections():
    ckpt = load_checkpoint("results/sac_pixels_ring_aux_336k.pt")
    cfg = TrainConfig.from_dict(ckpt["train_config"])
    assert (cfg.env.num_cameras, cfg.env.render_every, cfg.agent.aux_state_weight, cfg.agent.mirror) == (3, 4, 1.0, True)
    assert (cfg.env.observation, cfg.env.camera_size, cfg.action_repeat) == ("pixels", (40, 40), 4)


def test_a_plain_resume_keeps_the_runs_own_budget_and_named_flags_change_it(tmp_path):
    """`train.py --resume RUN` of a state run finishes that run; it does not take the default preset's budget."""
    out = train(flat_config(env_id="FakeSwarm-v0", obs="state", num_drones=2, max_steps=20, total_steps=80,
                            learning_starts=40, batch_size=16, checkpoint_every=40, torch_threads=1,
                            out=str(tmp_path / "run")))
    plain = parse_cli(["--resume", str(out)])
    assert (plain.total_steps, plain.workers, plain.num_envs) == (80, 0, 1)
    named = parse_cli(["--resume", str(out), "--total-steps", "120", "--workers=2"])
    assert (named.total_steps, named.workers) == (120, 2)
    assert parse_cli(["--resume", str(tmp_path / "missing")]).resume  # unreadable: left for train() to report
