"""What a user, an accident or a crafted file can hand ``igrl train`` and ``igrl evaluate``, through a
child process: each is one line (exit status 2, no traceback) and leaves no --out behind."""
import json
import shutil

import pytest
import torch

from tests.cli_helpers import FAKE, SMALL, assert_one_line_error, igrl

CAR = "igrl_edu/CarWorld-v0"
QUICK = ["--epochs", 2, "--steps-per-epoch", 100, "--quiet"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """Two finished two-epoch PPO runs in the car world, of the same settings but other network widths."""
    runs = {}
    for name, hidden in (("a", [64, 64, 64]), ("b", [8])):
        out = tmp_path_factory.mktemp("runs") / name
        proc = igrl("train", "ppo", "--env", CAR, *QUICK, "--network.hidden", *hidden, "--out", out, timeout=300)
        assert proc.returncode == 0, proc.stderr
        runs[name] = out
    return runs


def _interrupted_copy(run, tmp_path, epochs_done: int):
    """``run`` as if it had been stopped after ``epochs_done`` epochs (its history.json says so)."""
    out = tmp_path / "stopped"
    shutil.copytree(run, out)
    history = json.loads((out / "history.json").read_text())
    history.update(interrupted=True, stage="rl", epochs=history["epochs"][:epochs_done])
    (out / "history.json").write_text(json.dumps(history))
    return out


def test_env_kwargs_nested_ten_thousand_deep(tmp_path):
    deep = '{"a": ' * 10_000 + "1" + "}" * 10_000
    proc = igrl("train", "ppo", "--env", FAKE, "--env-kwargs", deep, "--out", tmp_path / "o")
    assert_one_line_error(proc, "--env-kwargs is nested too deeply to read")
    assert not (tmp_path / "o").exists()


def test_an_image_shape_that_would_take_gigabytes(tmp_path):
    proc = igrl("train", "ppo", "--env", FAKE, "--env-kwargs", '{"image_shape": [3, 60000, 60000]}', "--out", tmp_path / "o")
    assert_one_line_error(proc, "image_shape must be at most 16 channels and 1024 x 1024 pixels")
    assert not (tmp_path / "o").exists()


def test_a_network_width_that_would_take_gigabytes(tmp_path):
    proc = igrl("train", "ppo", "--env", CAR, "--network.hidden", "1000000", "--out", tmp_path / "o")
    assert_one_line_error(proc, "hidden widths must be at most 4096")
    assert not (tmp_path / "o").exists()


def test_steps_per_epoch_of_a_terabyte(tmp_path):
    proc = igrl("train", "ppo", "--env", CAR, "--steps-per-epoch", 10**12, "--out", tmp_path / "o")
    assert_one_line_error(proc, "--steps-per-epoch 1000000000000", "would not fit in this machine's")
    assert not (tmp_path / "o").exists()


def test_a_trainer_pt_copied_from_a_finished_run_does_not_resume(finished, tmp_path):
    out = _interrupted_copy(finished["a"], tmp_path, epochs_done=1)  # its trainer.pt is after epoch 2 of 2
    proc = igrl("train", "ppo", "--env", CAR, *QUICK, "--network.hidden", 64, 64, 64, "--resume", out)
    assert_one_line_error(proc, "is a snapshot after epoch 2, but the run's history.json has 1 epochs",
                          "not this run's trainer.pt")
    assert json.loads((out / "history.json").read_text())["interrupted"] is True  # nothing marked finished


def test_a_trainer_pt_of_another_architecture_is_one_line(finished, tmp_path):
    out = _interrupted_copy(finished["a"], tmp_path, epochs_done=2)
    shutil.copy(finished["b"] / "trainer.pt", out / "trainer.pt")  # the same epoch, an 8-wide network
    proc = igrl("train", "ppo", "--env", CAR, *QUICK, "--network.hidden", 64, 64, 64, "--resume", out)
    assert_one_line_error(proc, "the snapshot's policy does not fit this run's network", "another architecture")


def test_a_crafted_policy_pt_cannot_choose_a_huge_network(finished, tmp_path):
    out = tmp_path / "crafted"
    shutil.copytree(finished["a"], out)
    ckpt = torch.load(out / "policy.pt", weights_only=True)
    ckpt["spec"]["hidden"] = [100_000, 100_000]  # 10^10 weights: 40 GB if it were built
    torch.save(ckpt, out / "policy.pt")
    proc = igrl("evaluate", out)
    assert_one_line_error(proc, "policy.pt", "hidden widths must be at most 4096")


def test_evaluate_gives_any_number_of_episodes_the_time_they_need(finished, monkeypatch):
    # 501 car-world episodes of 200 steps are 100,200 steps: past the fixed cap of 100,000 steps that
    # used to stop them with "does the environment have a time limit?". The cap is now the episodes
    # times the env's own time limit (checked here without driving the 100,200 steps).
    from igrl_edu.algorithms import runner
    from igrl_edu.policies import load_policy

    caps = []
    monkeypatch.setattr(runner.Runner, "run", lambda self, actor, sink, episodes_per_env=None, max_steps=None:
                        caps.append(max_steps) or (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        runner.evaluate_policy(CAR, load_policy(finished["a"] / "policy.pt"), episodes=501)
    assert caps == [501 * 200 + 1]
