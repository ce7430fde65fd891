"""--tensorboard: a history written as TensorBoard event files reads back as the same numbers."""
import json
import sys

import pytest

from igrl_edu.cli.main import main
from igrl_edu.reproduce.events import write_task
from igrl_edu.runs import tensorboard as tb
from tests.cli_helpers import FAKE, SMALL, assert_one_line_error, igrl

#: Two PPO-like epochs as a trainer's history holds them (numbers picked by hand).
HISTORY = [
    {"epoch": 0, "phase": "rl", "env_steps": 200, "reward_per_step": 0.25, "episode_return": float("nan"), "episodes": 0,
     "mean_action": [0.5, 0.0, 0.125], "policy_std": [1.0, 1.0, 1.0], "approx_kl": 0.01, "clip_frac": 0.0, "wall_time": 1.5},
    {"epoch": 1, "phase": "rl", "env_steps": 400, "reward_per_step": 0.5, "episode_return": 40.0, "episodes": 1,
     "mean_action": [0.25, 0.0, 0.25], "policy_std": [0.5, 0.75, 1.0], "approx_kl": 0.02, "clip_frac": 0.5, "wall_time": 3.0},
]


def test_a_row_gives_one_tag_per_number():
    assert tb.scalars(HISTORY[0], ("steer", "brake", "throttle")) == {
        "reward_per_step": 0.25, "episodes": 0.0, "approx_kl": 0.01, "clip_frac": 0.0,
        "mean_action/steer": 0.5, "mean_action/brake": 0.0, "mean_action/throttle": 0.125,
        "policy_std/steer": 1.0, "policy_std/brake": 1.0, "policy_std/throttle": 1.0,
    }  # no epoch, env_steps or wall_time (the step and the clock), no phase (text), no NaN
    assert tb.scalars({"epoch": 3, "policy_std": [0.5, 2.0], "done": True}) == {"policy_std/0": 0.5, "policy_std/1": 2.0}
    assert tb.step_of(HISTORY[1]) == 400 and tb.step_of({"epoch": 7, "train_loss": 1.0}) == 7


def test_written_events_read_back_as_the_history(tmp_path):
    written = tb.write_history(str(tmp_path / "run"), HISTORY, ("steer", "brake", "throttle"))
    events = tb.read_scalars(str(tmp_path / "run"))
    # epoch 0 has no episode_return (NaN); each epoch has its throughput
    assert written == (10 + 1) + (11 + 1) == sum(len(v) for v in events.values())
    assert events["train/reward_per_step"] == [(200, 0.25), (400, 0.5)]
    assert events["train/episode_return"] == [(400, 40.0)]
    assert events["train/policy_std/brake"] == [(200, 1.0), (400, 0.75)]
    assert events["train/approx_kl"] == [(200, pytest.approx(0.01)), (400, pytest.approx(0.02))]  # float32 in the file


def test_throughput_is_env_steps_per_second_so_far_as_sb3_and_cleanrl_log_it(tmp_path):
    tb.write_history(str(tmp_path / "run"), HISTORY)
    events = tb.read_scalars(str(tmp_path / "run"))
    # 200 steps in 1.5 s, then 400 in 3.0 s (the clock runs on over the update): 133.3 and 133.3 steps per second
    assert events["time/env_steps_per_second"] == [(200, pytest.approx(200 / 1.5)), (400, pytest.approx(400 / 3.0))]
    assert tb.throughput({"epoch": 0, "train_loss": 1.0, "wall_time": 2.0}) is None  # cloning steps no env


def test_a_run_without_a_bonus_does_not_log_one(tmp_path):
    plain = [dict(row, bonus_per_step=0.0) for row in HISTORY]  # plain PPO: a zero in every epoch
    tb.write_history(str(tmp_path / "ppo"), plain)
    assert not [tag for tag in tb.read_scalars(str(tmp_path / "ppo")) if "bonus" in tag]
    ibrl = [dict(row, bonus_per_step=b) for row, b in zip(HISTORY, (0.0, -0.25))]
    tb.write_history(str(tmp_path / "ibrl"), ibrl)
    assert tb.read_scalars(str(tmp_path / "ibrl"))["train/bonus_per_step"] == [(200, 0.0), (400, -0.25)]


def test_writing_again_shows_each_step_once(tmp_path):
    """A resumed run writes its whole history again into the same folder: TensorBoard shows the new values once."""
    run = str(tmp_path / "run")
    tb.write_history(run, HISTORY[:1])  # the session that was interrupted after epoch 0
    resumed = [dict(HISTORY[0], reward_per_step=0.375), HISTORY[1]]
    tb.write_history(run, resumed)
    assert tb.read_scalars(run)["train/reward_per_step"] == [(200, 0.375), (400, 0.5)]


def test_a_task_result_without_its_history_gives_its_curves(tmp_path):
    result = {"reward_per_step": [0.25, 0.5], "bonus_per_step": [0.0, -0.125], "approx_kl": [0.0, 0.0],
              "mean_action": [[0.0, 0.0, 0.5]] * 2, "policy_std": [[1.0] * 3] * 2, "final_std": [1.0] * 3}
    write_task(str(tmp_path), result)
    events = tb.read_scalars(str(tmp_path))
    assert events["train/bonus_per_step"] == [(0, 0.0), (1, -0.125)] and events["train/mean_action/throttle"] == [(0, 0.5), (1, 0.5)]
    assert not [tag for tag in events if "final" in tag]


def test_igrl_train_writes_the_history_it_saves(tmp_path, capsys):
    out, events_dir = tmp_path / "run", tmp_path / "tb"
    argv = ["train", "ibrl", "--env", FAKE, "--env-kwargs", SMALL, "--epochs", "2", "--steps-per-epoch", "200",
            "--clone.demonstrations", "400", "--quiet"]
    assert main([*argv, "--out", str(out), "--tensorboard", str(events_dir)]) == 0, capsys.readouterr().err
    history = json.loads((out / "history.json").read_text())["epochs"]
    events = tb.read_scalars(str(events_dir))
    for key in ("reward_per_step", "bonus_per_step", "policy_loss", "value_loss", "approx_kl", "clip_frac", "entropy"):
        assert events[f"train/{key}"] == [(row["env_steps"], pytest.approx(row[key], rel=1e-6, abs=1e-30)) for row in history], key
    assert [v for _, v in events["train/policy_std/steer"]] == pytest.approx([row["policy_std"][0] for row in history])
    assert any(v != 0.0 for _, v in events["train/bonus_per_step"])  # eq. (6) at work
    assert [step for step, _ in events["time/env_steps_per_second"]] == [row["env_steps"] for row in history]
    assert [v for _, v in events["time/env_steps_per_second"]] == pytest.approx(
        [row["env_steps"] / row["wall_time"] for row in history], rel=1e-6)
    # the clone it started from: a run of its own, beside the RL run, as in OUT/clone
    clone = json.loads((out / "clone" / "history.json").read_text())["epochs"]
    clone_events = tb.read_scalars(str(events_dir / "clone"))
    assert clone_events["train/train_loss"] == [(row["epoch"], pytest.approx(row["train_loss"], rel=1e-6)) for row in clone]
    # a new run never mixes its events with another's
    proc = igrl(*argv, "--out", tmp_path / "again", "--tensorboard", events_dir)
    assert_one_line_error(proc, f"--tensorboard {str(events_dir)!r} is not empty", "choose a new directory")
    assert not (tmp_path / "again").exists()


def test_igrl_train_ppo_logs_no_bonus(tmp_path):
    events_dir = tmp_path / "tb"
    proc = igrl("train", "ppo", "--env", FAKE, "--env-kwargs", SMALL, "--epochs", "2", "--steps-per-epoch", "100",
                "--quiet", "--out", tmp_path / "run", "--tensorboard", events_dir)
    assert proc.returncode == 0, proc.stderr
    tags = tb.read_scalars(str(events_dir))
    assert "train/reward_per_step" in tags and "time/env_steps_per_second" in tags
    assert not [tag for tag in tags if "bonus" in tag]


def test_without_tensorboard_the_option_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # as if it were not installed
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    for argv in (["train", "ppo", "--env", FAKE, "--out", str(tmp_path / "run")],
                 ["reproduce", "fake-carla", "--preset", "tiny", "--out", str(tmp_path / "results")]):
        assert main([*argv, "--tensorboard", str(tmp_path / "tb")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and 'pip install ".[tensorboard]"' in err, err
    assert not any(p.exists() for p in (tmp_path / "run", tmp_path / "results", tmp_path / "tb"))


def test_a_file_is_not_an_events_directory(tmp_path):
    (tmp_path / "afile").write_text("x")
    proc = igrl("reproduce", "--preset", "tiny", "--seeds", "1", "--out", tmp_path / "results", "--tensorboard", tmp_path / "afile")
    assert_one_line_error(proc, "--tensorboard", "is a file")
