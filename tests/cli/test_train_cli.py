"""``igrl train`` as a user types it, in child processes: a total-timesteps budget, the default
output folder, negative numbers after an option, the clone's settings, the thread count."""
import json
import os
import signal
import subprocess
import sys

import pytest

from tests.cli_helpers import ENV, FAKE, SMALL, Child, assert_one_line_error, igrl

CAR = "igrl_edu/CarWorld-v0"


def read(path):
    return json.loads(open(path).read())


def igrl_in(cwd, *argv, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "igrl_edu.cli", *map(str, argv)], capture_output=True, text=True,
                          env=ENV, cwd=cwd, timeout=timeout)


def test_a_total_timesteps_budget_sets_the_epochs(tmp_path):
    out = tmp_path / "run"
    proc = igrl("train", "ppo", "--env", CAR, "--total-timesteps", 250, "--steps-per-epoch", 100, "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert "ppo on igrl_edu/CarWorld-v0: 3 epochs of 100 env steps (300 in all)" in proc.stderr
    assert read(out / "config.json")["epochs"] == 3 and len(read(out / "history.json")["epochs"]) == 3


def test_a_dagger_budget_counts_round_0():
    proc = igrl("train", "dagger", "--env", CAR, "--total-timesteps", 100, "--rounds", 2, "--out", "never")
    assert_one_line_error(proc, "give --rounds or --total-timesteps, not both")


def test_budget_and_epochs_together_are_refused(tmp_path):
    proc = igrl("train", "ppo", "--env", CAR, "--total-timesteps", 1000, "--epochs", 2, "--out", tmp_path / "x")
    assert_one_line_error(proc, "give --epochs or --total-timesteps, not both")
    assert not (tmp_path / "x").exists()


def test_without_out_the_run_goes_to_a_new_folder_under_runs_said_at_the_start(tmp_path):
    proc = igrl_in(tmp_path, "train", "pg", "--env", CAR, "--epochs", 1, "--steps-per-epoch", 50, "--quiet")
    assert proc.returncode == 0, proc.stderr
    (made,) = os.listdir(tmp_path / "runs")
    assert made.startswith("pg-CarWorld-v0-")
    first = proc.stderr.splitlines()[0]
    assert first == f"igrl train: writing the run to {os.path.join('runs', made)} (--out DIR to choose)"
    assert json.loads(proc.stdout)["out"] == os.path.join("runs", made)
    assert (tmp_path / "runs" / made / "policy.pt").is_file()


def test_an_empty_out_is_refused_and_the_current_folder_untouched(tmp_path):
    (tmp_path / "report.md").write_text("mine")
    for argv in (["train", "ppo", "--env", CAR, "--out", ""], ["reproduce", "--preset", "tiny", "--out", ""]):
        proc = igrl_in(tmp_path, *argv)
        assert_one_line_error(proc, "--out '' names no directory")
    assert sorted(os.listdir(tmp_path)) == ["report.md"] and (tmp_path / "report.md").read_text() == "mine"


def test_a_negative_number_after_an_option_is_its_value(tmp_path):
    out = tmp_path / "run"
    proc = igrl("train", "ppo", "--env", CAR, "--epochs", 1, "--steps-per-epoch", 100, "--network.init-log-std", "-1e-1",
                "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    assert read(out / "config.json")["network"]["init_log_std"] == -0.1
    # and a negative learning rate reaches the config, which says what it expects
    assert_one_line_error(igrl("train", "ppo", "--env", CAR, "--lr", "-1e-3", "--out", tmp_path / "x"),
                          "PPOConfig.lr must be a finite number > 0; got -0.001")


def test_every_generated_option_reaches_the_config(tmp_path):
    out = tmp_path / "run"
    proc = igrl("train", "ppo", "--env", CAR, "--epochs", 1, "--steps-per-epoch", 64, "--clip-eps", 0.1,
                "--gae-lambda", 0.9, "--ent-coef", 0.01, "--minibatch-size", 32, "--no-norm-adv", "--target-kl", 0.05,
                "--network.hidden", 16, 8, "--network.activation", "relu", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    config = read(out / "config.json")
    assert (config["clip_eps"], config["gae_lambda"], config["ent_coef"], config["minibatch_size"], config["norm_adv"],
            config["target_kl"]) == (0.1, 0.9, 0.01, 32, False, 0.05)
    assert config["network"]["hidden"] == [16, 8] and config["network"]["activation"] == "relu"


def test_argument_mistakes_are_one_line_naming_the_help_to_read():
    assert_one_line_error(igrl("train", "ppo", "--env", CAR, "--clip-eps", "wide"),
                          "argument --clip-eps: invalid float value: 'wide'", "(see igrl train ppo --help)")
    assert_one_line_error(igrl("train", "il", "--env", CAR, "--steps-per-epoch", 10),
                          "unrecognized arguments: --steps-per-epoch 10 (see igrl train il --help)")
    assert_one_line_error(igrl("train", "ppo", "--env", CAR, "--clip-eps", 2.0), "PPOConfig.clip_eps must be")


def test_the_clone_of_rri_takes_its_own_settings(tmp_path):
    out = tmp_path / "run"
    proc = igrl("train", "rri", "--env", CAR, "--epochs", 1, "--steps-per-epoch", 100, "--clone.epochs", 2,
                "--clone.demonstrations", 300, "--clone.lr", 0.002, "--network.hidden", 16, "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    clone = read(out / "config.json")["clone"]
    assert clone["epochs"] == 2 and clone["demonstrations"]["count"] == 300 and clone["config"]["lr"] == 0.002
    assert clone["config"]["network"]["hidden"] == [16]  # the clone is the RL run's network
    assert len(read(out / "clone" / "history.json")["epochs"]) == 2


def test_the_clone_defaults_for_images_and_the_plan_says_them(tmp_path):
    proc = igrl("train", "rri", "--env", FAKE, "--env-kwargs", SMALL, "--epochs", 1, "--steps-per-epoch", 100,
                "--clone.epochs", 1, "--out", tmp_path / "run")
    assert proc.returncode == 0, proc.stderr
    assert "after cloning 1000 expert pairs for 1 epochs" in proc.stderr
    proc = igrl("train", "rri", "--env", FAKE, "--il-dir", tmp_path / "run" / "clone", "--clone.epochs", 3)
    assert_one_line_error(proc, "--il-dir names a clone that is already trained")


def test_the_thread_count_is_recorded_and_a_resume_under_another_says_so(tmp_path):
    out = tmp_path / "run"
    argv = ["train", "ppo", "--env", FAKE, "--env-kwargs", SMALL, "--epochs", 30, "--steps-per-epoch", 100]
    child = Child(tmp_path, *argv, "--threads", 2, "--out", out)
    try:
        child.wait_for(lambda: (out / "history.json").exists() or "PPO:" in child.stderr and " 2/30" in child.stderr)
        assert child.interrupt(signal.SIGINT) == 130
    finally:
        child.kill()
    assert read(out / "config.json")["torch_threads"] == 2
    proc = igrl(*argv, "--epochs", 30, "--quiet", "--resume", out, timeout=300)
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if "torch thread" in line]
    assert notes == ["igrl train: note: the run was trained with 2 torch thread(s) and goes on with 1; its numbers "
                     "will differ in the last digits from an uninterrupted run (--threads 2 to match)"]
    config = read(out / "config.json")
    assert config["torch_threads"] == 2 and config["resumed"][0]["torch_threads"] == 1


def test_evaluate_and_reproduce_take_threads():
    assert_one_line_error(igrl("evaluate", "nowhere", "--threads", 0), "not found")
    assert_one_line_error(igrl("reproduce", "--preset", "tiny", "--threads", 0, "--out", "x"),
                          "--threads must be an integer >= 1; got 0")
