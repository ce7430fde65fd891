"""The igrl command line: train, evaluate, and what it records; every mistake is one line, not a traceback.

Commands that succeed run in this process (``main``); the mistakes run as a user meets them, in
a child process (``tests.cli_helpers.igrl``), so that a traceback, an exit status or a stray
line on stderr would show.
"""
import json
import os
import shutil

import pytest
import torch

from igrl_edu.cli.main import main
from tests.cli_helpers import FAKE, SMALL, assert_one_line_error, igrl

CAR = "igrl_edu/CarWorld-v0"
QUICK_RL = ["--epochs", "2", "--steps-per-epoch", "200", "--quiet"]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """A finished two-epoch PPO run in the car world."""
    out_dir = str(tmp_path_factory.mktemp("runs") / "ppo")
    assert main(["train", "ppo", "--env", CAR, *QUICK_RL, "--out", out_dir]) == 0
    return out_dir


@pytest.fixture(scope="module")
def il_run(tmp_path_factory):
    """A one-epoch clone of the Fake CARLA expert (3 x 11 x 25 images)."""
    out_dir = str(tmp_path_factory.mktemp("runs") / "il")
    assert main(["train", "il", "--env", FAKE, "--env-kwargs", SMALL, "--epochs", "1", "--demonstrations", "200",
                 "--quiet", "--out", out_dir]) == 0
    return out_dir


def copy_run(run_dir, tmp_path, name="copy"):
    target = tmp_path / name
    shutil.copytree(run_dir, target)
    return target


def test_train_and_evaluate_ppo(ppo_run, capsys):
    assert sorted(os.listdir(ppo_run)) == ["config.json", "history.json", "policy.pt", "trainer.pt", "value.pt"]
    history = json.load(open(os.path.join(ppo_run, "history.json")))
    assert len(history["epochs"]) == 2 and history["interrupted"] is False and history["stage"] is None
    code, out, _ = run(capsys, "evaluate", ppo_run, "--episodes", "1")
    res = json.loads(out)
    assert code == 0 and set(res) >= {"mean_return", "std_return", "mean_reward_per_step", "mean_action", "deterministic"}


@pytest.mark.parametrize("algo", ["il", "pg", "rri", "ibrl"])
def test_train_every_algorithm(tmp_path, capsys, algo):
    out_dir = tmp_path / algo
    length = ["--demonstrations", "200"] if algo == "il" else ["--steps-per-epoch", "200"]
    code, out, err = run(capsys, "train", algo, "--env", FAKE, "--env-kwargs", SMALL, "--epochs", "1", *length,
                         "--out", str(out_dir), "--quiet")
    assert code == 0, err
    assert json.loads(out)["epochs"] == 1
    if algo in ("rri", "ibrl"):  # cloned first, into a run of its own, which the run's config records
        assert (out_dir / "clone" / "policy.pt").is_file()
        assert json.loads((out_dir / "clone" / "config.json").read_text())["cli_algorithm"] == "il"
        clone = json.loads((out_dir / "config.json").read_text())["clone"]
        # image observations: the clone's defaults for images (10 epochs over 1000 pairs)
        assert clone["dir"] == "clone" and clone["epochs"] == 10 and clone["interrupted"] is False
        assert clone["config"]["algorithm"] == "ImitationConfig" and clone["demonstrations"]["count"] == 1000


def test_train_dagger(tmp_path, capsys):
    out_dir = tmp_path / "dagger"
    code, out, err = run(capsys, "train", "dagger", "--env", CAR, "--env-kwargs", '{"observation": "lane", "reward": "lane"}',
                         "--rounds", "1", "--steps-per-round", "200", "--out", str(out_dir), "--quiet")
    assert code == 0, err
    res = json.loads(out)
    assert res["epochs"] == 2 and res["round"] == 1 and res["dataset_size"] == 400
    history = json.loads((out_dir / "history.json").read_text())["epochs"]
    assert [row["beta"] for row in history] == [1.0, 0.0] and history[1]["expert_share"] == 0.0
    config = json.loads((out_dir / "config.json").read_text())
    assert config["algorithm"] == "DAggerConfig" and config["cli_algorithm"] == "dagger" and config["rounds"] == 1


def test_reproduce_takes_several_experiments(monkeypatch, capsys, tmp_path):
    from igrl_edu.reproduce import driver, registry

    asked = []
    monkeypatch.setattr(driver, "reproduce", lambda experiments, *a, **k: asked.append(tuple(experiments)))
    for argv, expected in ((["pixels"], ("pixels",)), (["fake-carla", "real-carla", "fake-carla"], ("fake-carla", "real-carla")),
                           ([], tuple(registry.EXPERIMENTS)), (["pixels", "all"], tuple(registry.EXPERIMENTS))):
        assert main(["reproduce", *argv, "--out", str(tmp_path / "r")]) == 0
        assert asked[-1] == expected
    assert "pixels" in registry.EXPERIMENTS and registry.PAPER_EXPERIMENTS == ("fake-carla", "real-carla")


# ---------------------------------------------------------------------------------------------
# Runs explain themselves
# ---------------------------------------------------------------------------------------------


def test_config_records_versions_device_and_command(ppo_run):
    import gymnasium
    import pymunk

    import igrl_edu

    saved = json.load(open(os.path.join(ppo_run, "config.json")))
    assert saved["versions"]["igrl_edu"] == igrl_edu.__version__
    assert saved["versions"]["torch"] == torch.__version__ and saved["versions"]["gymnasium"] == gymnasium.__version__
    assert saved["versions"]["pymunk"] == pymunk.version and saved["versions"]["python"].count(".") == 2
    assert saved["device"] == "cpu"
    assert saved["command"] == f"igrl train ppo --env {CAR} " + " ".join(QUICK_RL) + f" --out {ppo_run}"
    assert saved["env_id"] == CAR and saved["cli_algorithm"] == "ppo" and saved["algorithm"] == "PPOConfig"


def test_il_records_its_demonstrations(il_run):
    saved = json.load(open(os.path.join(il_run, "config.json")))
    assert saved["demonstrations"]["count"] == 200
    assert saved["demonstrations"]["source"] == {"expert": "GaussianExpert", "pairs": 200, "num_envs": 1, "seed": 0,
                                                 "exec_noise_std": 0.0}


def test_rri_records_the_clone_it_started_from(il_run, tmp_path, capsys):
    out_dir = tmp_path / "rri"
    code, _, err = run(capsys, "train", "rri", "--env", FAKE, "--env-kwargs", SMALL, *QUICK_RL, "--il-dir", il_run,
                       "--out", str(out_dir))
    assert code == 0, err
    clone = json.loads((out_dir / "config.json").read_text())["clone"]
    assert clone["dir"] == os.path.abspath(il_run) and clone["interrupted"] is False
    assert clone["config"]["algorithm"] == "ImitationConfig" and clone["config"]["demonstrations"]["count"] == 200


# ---------------------------------------------------------------------------------------------
# evaluate: one default, said in both places
# ---------------------------------------------------------------------------------------------


def test_evaluate_is_deterministic_by_default_like_evaluate_policy(ppo_run, capsys):
    import inspect

    from igrl_edu.algorithms.runner import evaluate_policy
    from igrl_edu.policies import load_policy

    assert inspect.signature(evaluate_policy).parameters["deterministic"].default is True
    _, out, _ = run(capsys, "evaluate", ppo_run, "--episodes", "1", "--seed", "3")
    cli = json.loads(out)
    api = evaluate_policy(CAR, load_policy(os.path.join(ppo_run, "policy.pt")), episodes=1, seed=3)
    assert cli["deterministic"] is True and cli["mean_return"] == api["mean_return"]
    _, out, _ = run(capsys, "evaluate", ppo_run, "--episodes", "1", "--seed", "3", "--stochastic")
    assert json.loads(out)["deterministic"] is False
    assert "(the default" in igrl("evaluate", "--help").stdout


def test_evaluate_a_run_of_another_version_works_and_says_so(ppo_run, tmp_path):
    run_dir = copy_run(ppo_run, tmp_path)
    saved = json.loads((run_dir / "config.json").read_text())
    saved["versions"]["igrl_edu"] = "0.0.1"
    (run_dir / "config.json").write_text(json.dumps(saved))
    proc = igrl("evaluate", run_dir, "--episodes", "1")
    assert proc.returncode == 0 and json.loads(proc.stdout)["episodes"] == 1
    assert "was written by igrl_edu 0.0.1; this is igrl_edu" in proc.stderr and proc.stderr.count("\n") == 1
    # a policy file of a format this version cannot read: the error says which version wrote it
    torch.save({"spec": {"kind": "GaussianPolicy"}, "state_dict": {}}, run_dir / "policy.pt")
    assert_one_line_error(igrl("evaluate", run_dir), "cannot load", "it has no entry 'obs_shape'",
                          "the run was written by igrl_edu 0.0.1")


# ---------------------------------------------------------------------------------------------
# One line, not a traceback
# ---------------------------------------------------------------------------------------------


DAMAGED_POLICIES = {
    "empty": (b"", "is empty (a save or copy that did not finish?)"),
    "text": (b"hello, this is not a policy\n", "is not a complete torch file"),
    "half-written": (None, "is not a complete torch file (truncated"),
}


@pytest.mark.parametrize("kind", DAMAGED_POLICIES)
def test_evaluate_a_damaged_policy_file(ppo_run, tmp_path, kind):
    run_dir = copy_run(ppo_run, tmp_path)
    content, message = DAMAGED_POLICIES[kind]
    policy = run_dir / "policy.pt"
    policy.write_bytes(policy.read_bytes()[:500] if content is None else content)
    assert_one_line_error(igrl("evaluate", run_dir), message, "expected a policy.pt written by 'igrl train'")


DAMAGED_CONFIGS = {
    "not JSON": ('{"env_id": ', "is not valid JSON (Expecting value at line 1, column 12)"),
    "a list": ("[1, 2]", "holds a JSON list, not an object"),
    "empty": ("", "is empty"),
    "no env_id": ("{}", "names no environment (env_id); pass --env ENV_ID"),
}


@pytest.mark.parametrize("kind", DAMAGED_CONFIGS)
def test_evaluate_a_damaged_config(ppo_run, tmp_path, kind):
    run_dir = copy_run(ppo_run, tmp_path)
    content, message = DAMAGED_CONFIGS[kind]
    (run_dir / "config.json").write_text(content)
    assert_one_line_error(igrl("evaluate", run_dir), message)


def test_evaluate_on_an_env_of_another_shape(il_run):
    assert_one_line_error(igrl("evaluate", il_run, "--env", CAR, "--episodes", "1"),
                          "the policy expects observations of shape (3, 11, 25); the environment gives (3,)",
                          f"the run was trained on {FAKE}")


def test_rri_il_dir_missing(tmp_path):
    proc = igrl("train", "rri", "--env", FAKE, "--il-dir", tmp_path / "nope", "--out", tmp_path / "out")
    assert_one_line_error(proc, "--il-dir", "not found; expected a directory written by 'igrl train il'")
    assert not (tmp_path / "out").exists()


def test_rri_il_dir_corrupt(il_run, tmp_path):
    il_dir = copy_run(il_run, tmp_path)
    (il_dir / "policy.pt").write_bytes(b"")
    proc = igrl("train", "rri", "--env", FAKE, "--env-kwargs", SMALL, "--il-dir", il_dir, "--out", tmp_path / "out")
    assert_one_line_error(proc, "--il-dir:", "policy.pt' is empty")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("algo", ["rri", "ibrl"])
def test_a_clone_of_another_env_is_refused_before_training(il_run, tmp_path, algo):
    proc = igrl("train", algo, "--env", CAR, "--il-dir", il_run, "--out", tmp_path / "out")
    assert_one_line_error(proc, f"the clone in --il-dir '{il_run}' expects observations of shape (3, 11, 25); "
                                "the environment gives (3,)")
    assert not (tmp_path / "out").exists()  # refused before anything was made, let alone trained


@pytest.mark.parametrize("algo, seed", [("il", "-1"), ("ppo", "-1"), ("ppo", "12345678901234567890"),
                                        ("il", "12345678901234567890")])
def test_a_seed_out_of_range(tmp_path, algo, seed):
    proc = igrl("train", algo, "--env", FAKE, "--seed", seed, "--out", tmp_path / "out")
    assert_one_line_error(proc, f"--seed must be an integer in [0, 4294967295] (2**32 - 1); got {seed}")
    assert not (tmp_path / "out").exists()


def test_evaluate_seed_out_of_range(ppo_run):
    assert_one_line_error(igrl("evaluate", ppo_run, "--seed", "-1"), "--seed must be an integer in [0, 4294967295]")


def test_il_with_zero_demonstrations_is_refused(tmp_path):
    proc = igrl("train", "il", "--env", FAKE, "--demonstrations", "0", "--out", tmp_path / "out")
    assert_one_line_error(proc, "--demonstrations must be an integer >= 1; got 0")


def test_an_image_shape_that_is_not_a_shape(tmp_path):
    proc = igrl("train", "ppo", "--env", FAKE, "--env-kwargs", '{"image_shape": "big"}', "--out", tmp_path / "out")
    assert_one_line_error(proc, "image_shape")
    assert "must be" in proc.stderr or "expected" in proc.stderr


def test_an_image_shape_with_a_fraction_is_refused(tmp_path):
    proc = igrl("train", "ppo", "--env", FAKE, "--env-kwargs", '{"image_shape": [3, 11.9, 25]}', *QUICK_RL,
                "--out", tmp_path / "out")
    assert_one_line_error(proc, "image_shape")


def test_unknown_env_is_one_line(tmp_path, capsys):
    code, _, err = run(capsys, "train", "ppo", "--env", "Nope-v0", "--out", str(tmp_path / "x"))
    assert code == 2 and err.count("\n") == 1 and "unknown environment id 'Nope-v0'" in err and "Traceback" not in err


def test_existing_out_is_never_overwritten(tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "policy.pt").write_text("keep me")
    code, _, err = run(capsys, "train", "ppo", "--env", FAKE, "--out", str(tmp_path / "taken"))
    assert code == 2 and "already exists" in err
    assert (tmp_path / "taken" / "policy.pt").read_text() == "keep me"


def test_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = run(capsys, "train", "ppo", "--env", FAKE, "--out", str(blocker / "sub"))
    assert code == 2 and "not writable" in err


def test_bad_value_is_one_line_and_leaves_no_out(tmp_path, capsys):
    code, _, err = run(capsys, "train", "ppo", "--env", FAKE, "--gamma", "1.5", "--out", str(tmp_path / "g"))
    assert code == 2 and "gamma must be a finite number >= 0 and <= 1" in err and err.count("\n") == 1
    assert not (tmp_path / "g").exists()


def test_evaluate_missing_dir(tmp_path, capsys):
    code, _, err = run(capsys, "evaluate", str(tmp_path / "none"))
    assert code == 2 and "not found" in err


def test_bad_env_kwargs(tmp_path, capsys):
    code, _, err = run(capsys, "train", "ppo", "--env", FAKE, "--env-kwargs", "[1", "--out", str(tmp_path / "k"))
    assert code == 2 and "JSON object" in err


def test_il_needs_an_expert(tmp_path, capsys):
    code, _, err = run(capsys, "train", "il", "--env", "Pendulum-v1", "--out", str(tmp_path / "p"))
    assert code == 2 and "needs an expert" in err


def test_il_dir_is_only_for_rri_and_ibrl(il_run, tmp_path, capsys):
    code, _, err = run(capsys, "train", "ppo", "--env", FAKE, "--il-dir", il_run, "--out", str(tmp_path / "o"))
    assert code == 2 and "unrecognized arguments: --il-dir" in err and "(see igrl train ppo --help)" in err


# ---------------------------------------------------------------------------------------------
# --resume refuses what it cannot continue
# ---------------------------------------------------------------------------------------------


def test_resume_refusals(ppo_run, il_run, tmp_path, capsys):
    def refused(*argv):
        code, _, err = run(capsys, "train", *argv)
        assert code == 2 and err.count("\n") == 1, err
        return err

    assert "il runs cannot be resumed" in refused("il", "--env", FAKE, "--resume", il_run)
    assert "holds a finished run (2 epochs done); nothing to resume" in refused("ppo", "--env", CAR, *QUICK_RL, "--resume", ppo_run)
    err = refused("ppo", "--env", CAR, "--epochs", "3", "--steps-per-epoch", "200", "--quiet", "--resume", ppo_run)
    assert "settings differ from the run" in err and "epochs 2 there, 3 here" in err and "repeat its command (igrl train ppo" in err
    assert "holds a 'ppo' run, not 'rri'" in refused("rri", "--env", CAR, *QUICK_RL, "--resume", ppo_run)
    assert f"was trained on {CAR}" in refused("ppo", "--env", FAKE, *QUICK_RL, "--resume", ppo_run)
    assert "leave --out out" in refused("ppo", "--env", CAR, *QUICK_RL, "--resume", ppo_run, "--out", str(tmp_path / "x"))
    assert "not found" in refused("ppo", "--env", CAR, "--resume", str(tmp_path / "none"))
