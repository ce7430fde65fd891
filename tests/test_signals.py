"""Ctrl-C and SIGTERM in a real ``igrl`` process: what finished is saved, the exit status says
"interrupted" (130 for SIGINT, 143 for SIGTERM), one line says what was kept, and the same
command with ``--resume`` goes on.

Each test starts igrl in its own process group, waits for a known point (a progress bar's epoch,
a line, a saved file), sends the signal -- to the whole group, as a terminal's Ctrl-C does, or
to igrl alone, as ``timeout`` does -- and checks the process and its files afterwards.
"""
import json
import re
import signal

import pytest

from igrl_edu.cli.main import main
from tests.cli_helpers import FAKE, SMALL, Child

EPOCHS = 20
RL = ["--env", FAKE, "--env-kwargs", SMALL, "--epochs", str(EPOCHS), "--steps-per-epoch", "100"]


def epochs_shown(child: Child, bar: str) -> int:
    """The last epoch count a tqdm bar named ``bar`` printed (0 before it appears)."""
    counts = re.findall(rf"{bar}:.*?(\d+)/\d+", child.stderr)
    return int(counts[-1]) if counts else 0


def last_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else ""


def read(path):
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def il_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("il") / "clone"
    assert main(["train", "il", "--env", FAKE, "--env-kwargs", SMALL, "--epochs", "2", "--demonstrations", "300",
                 "--quiet", "--out", str(out)]) == 0
    return out


def interrupt_rl(tmp_path, argv, bar, signum, group, status):
    """Start an RL run, stop it after 3 epochs, check what it saved; returns (out dir, epochs saved)."""
    out = tmp_path / "run"
    child = Child(tmp_path, "train", *argv, "--out", out)
    try:
        child.wait_for(lambda: epochs_shown(child, bar) >= 3)
        assert child.interrupt(signum, group=group) == status
    finally:
        child.kill()
    history = read(out / "history.json")
    done = len(history["epochs"])
    assert history["interrupted"] is True and history["stage"] == "rl" and 3 <= done < EPOCHS
    assert sorted(p.name for p in out.iterdir() if p.name != "clone") == [
        "config.json", "history.json", "policy.pt", "trainer.pt", "value.pt"]
    assert "Traceback" not in child.stderr
    assert last_line(child.stderr) == (f"igrl train: interrupted in stage 'rl' after {done} of {EPOCHS} epochs; saved in {out}; "
                                       f"to go on, repeat the command with --resume {out} in place of --out")
    assert json.loads(child.stdout)["interrupted"] is True
    return out, done


def resume_rl(out, argv, done):
    assert main(["train", *map(str, argv), "--quiet", "--resume", str(out)]) == 0  # in this process: no signal here
    history = read(out / "history.json")
    assert history["interrupted"] is False and [row["epoch"] for row in history["epochs"]] == list(range(EPOCHS))
    resumed = read(out / "config.json")["resumed"]
    assert len(resumed) == 1 and resumed[0]["after_epochs"] == done and "--resume" in resumed[0]["command"]


def test_ctrl_c_stops_ppo_saves_it_and_resume_finishes_it(tmp_path):
    argv = ["ppo", *RL]
    out, done = interrupt_rl(tmp_path, argv, "PPO", signal.SIGINT, group=True, status=130)
    resume_rl(out, argv, done)


def test_sigterm_is_ctrl_c_for_ibrl(tmp_path, il_dir):
    argv = ["ibrl", *RL, "--il-dir", il_dir]
    out, done = interrupt_rl(tmp_path, argv, "IBRL", signal.SIGTERM, group=False, status=143)  # as `timeout` sends it
    resume_rl(out, argv, done)


def test_ctrl_c_stops_rri_and_resume_finishes_it(tmp_path, il_dir):
    argv = ["rri", *RL, "--il-dir", il_dir]
    out, done = interrupt_rl(tmp_path, argv, "RRI", signal.SIGINT, group=True, status=130)
    resume_rl(out, argv, done)


def test_ctrl_c_while_cloning_stops_the_whole_rri_run(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["rri", "--env", "igrl_edu/CarWorld-v0", "--epochs", "2", "--steps-per-epoch", "100"]
    child = Child(tmp_path, "train", *argv, "--out", out)
    try:
        child.wait_for(lambda: epochs_shown(child, "Imitation") >= 2)
        assert child.interrupt(signal.SIGINT) == 130
    finally:
        child.kill()
    # the run stopped in its first stage: no RL, and the record says so
    assert read(out / "history.json") == {"interrupted": True, "stage": "cloning", "epochs": []}
    assert not (out / "policy.pt").exists()
    clone = read(out / "clone" / "history.json")
    assert clone["interrupted"] is True and clone["stage"] == "cloning" and 2 <= len(clone["epochs"]) < 50
    assert read(out / "config.json")["clone"]["interrupted"] is True
    n = len(clone["epochs"])
    assert "Traceback" not in child.stderr
    assert last_line(child.stderr) == (f"igrl train: interrupted while cloning, after {n} of 50 epochs; the partial clone "
                                       f"is in {out / 'clone'} and nothing was trained from it; repeat the command with "
                                       f"--resume {out} in place of --out to go on")
    assert main(["evaluate", str(out)]) == 2
    assert "interrupted while cloning, before any RL" in capsys.readouterr().err
    # going on clones again from the start, then trains
    assert main(["train", *argv, "--quiet", "--resume", str(out)]) == 0
    assert len(read(out / "clone" / "history.json")["epochs"]) == 50
    history = read(out / "history.json")
    assert history["interrupted"] is False and len(history["epochs"]) == 2
    assert read(out / "config.json")["clone"]["interrupted"] is False


def test_ctrl_c_while_collecting_demonstrations_says_what_was_lost(tmp_path):
    out = tmp_path / "run"
    child = Child(tmp_path, "train", "il", "--env", "igrl_edu/CarWorld-v0", "--demonstrations", "10000000", "--out", out)
    try:
        child.wait_for(lambda: "collecting 10000000 expert demonstrations" in child.stderr)
        assert child.interrupt(signal.SIGINT) == 130
    finally:
        child.kill()
    assert child.stderr.splitlines() == [
        f"igrl train: il on igrl_edu/CarWorld-v0: 50 epochs over 10000000 expert pairs; saving in {out}",
        "igrl train: collecting 10000000 expert demonstrations on igrl_edu/CarWorld-v0",
        "igrl train: interrupted while collecting the expert demonstrations; nothing was saved (no epoch had finished)",
    ]
    assert not out.exists()  # the empty --out it had made is gone


def interrupt_reproduction(tmp_path, argv, signum, group, status):
    out = tmp_path / "results"
    child = Child(tmp_path, *argv, "--out", out)
    try:
        child.wait_for(lambda: (out / "tasks").is_dir() and any((out / "tasks").glob("*.json")))
        assert child.interrupt(signum, group=group) == status
    finally:
        child.kill()
    saved = sorted((out / "tasks").glob("*.json"))
    # one line: no worker tracebacks, no leaked semaphores
    assert child.stderr.splitlines() == [
        f"igrl reproduce: interrupted: {len(saved)} of 4 tasks are saved in {out / 'tasks'}; "
        f"the same command runs the other {4 - len(saved)} and writes the report"]
    assert all(read(p)["result"]["method"] in ("bc", "ppo", "ibrl", "rri") for p in saved)
    assert not (out / "report.md").exists()
    return out, len(saved)


REPRODUCE = ["reproduce", "fake-carla", "--preset", "tiny", "--seeds", "1"]


def test_ctrl_c_to_a_reproduction_keeps_its_tasks_and_the_same_command_resumes(tmp_path, capsys):
    out, saved = interrupt_reproduction(tmp_path, [*REPRODUCE, "--workers", "2"], signal.SIGINT, group=True, status=130)
    # the same command goes on (here in this process; the number of workers is no setting of the results)
    assert main([*REPRODUCE, "--workers", "1", "--out", str(out)]) == 0
    stdout, stderr = capsys.readouterr()
    assert stderr == ""
    assert stdout.splitlines()[0] == (f"resuming {out}: {saved} of 4 tasks (fake-carla; preset tiny; 1 seeds) "
                                      f"already saved; running the other {4 - saved} on 1 worker(s)")
    assert stdout.count(" done (") == 4 - saved
    assert (out / "report.md").is_file() and len(list((out / "tasks").glob("*.json"))) == 4
    sessions = read(out / "run.json")["sessions"]
    assert [s["interrupted"] for s in sessions] == [True, False] and sum(s["tasks_run"] for s in sessions) == 4


def test_sigterm_to_a_reproduction_is_ctrl_c(tmp_path):
    interrupt_reproduction(tmp_path, [*REPRODUCE, "--workers", "1"], signal.SIGTERM, group=False, status=143)


def test_a_resumed_run_matches_an_uninterrupted_one_through_the_cli(tmp_path):
    argv = ["ppo", *RL]
    out, done = interrupt_rl(tmp_path, argv, "PPO", signal.SIGINT, group=True, status=130)
    resume_rl(out, argv, done)
    assert main(["train", *argv, "--quiet", "--out", str(tmp_path / "whole")]) == 0
    rows = lambda d: [{k: v for k, v in row.items() if k != "wall_time"} for row in read(d / "history.json")["epochs"]]  # noqa: E731
    assert rows(out) == rows(tmp_path / "whole")


def test_sighup_from_a_closed_terminal_saves_ppo_and_resume_finishes_it(tmp_path):
    argv = ["ppo", *RL]
    out, done = interrupt_rl(tmp_path, argv, "PPO", signal.SIGHUP, group=True, status=129)  # the terminal's whole group
    resume_rl(out, argv, done)


def test_sighup_to_a_reproduction_records_its_session(tmp_path):
    out, saved = interrupt_reproduction(tmp_path, [*REPRODUCE, "--workers", "1"], signal.SIGHUP, group=True, status=129)
    sessions = read(out / "run.json")["sessions"]
    assert [s["interrupted"] for s in sessions] == [True] and sessions[0]["tasks_run"] == saved
