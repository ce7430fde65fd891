"""The results folder against what users and accidents do to it, through ``igrl`` as a child process:
two reproductions at once, task files edited, emptied or holding a NaN, a seed count without bound."""
import fcntl
import json
import os
import time

import pytest

from tests.cli_helpers import assert_one_line_error, igrl

TINY = ["reproduce", "fake-carla", "--preset", "tiny", "--seeds", "1", "--workers", "1"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny reproduction: its folder and its report."""
    out = tmp_path_factory.mktemp("finished") / "results"
    proc = igrl(*TINY, "--out", out, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out, (out / "report.md").read_text()


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def _numbers(report: str) -> str:
    """The report without its timings (each session's wall time differs)."""
    return "\n".join(line for line in report.splitlines() if " s" not in line and "wall" not in line)


def test_a_folder_another_reproduction_is_writing_to_is_refused_in_one_line(tmp_path):
    out = tmp_path / "results"
    out.mkdir()
    fd = os.open(out, os.O_RDONLY)  # what a running igrl reproduce holds
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        proc = igrl(*TINY, "--out", out)
    finally:
        os.close(fd)
    assert_one_line_error(proc, f"--out {str(out)!r} is in use by another igrl reproduce", "wait for it")
    assert os.listdir(out) == []


def test_two_reproductions_started_together_on_one_folder_do_not_both_write_it(tmp_path):
    import subprocess
    import sys

    from tests.cli_helpers import ENV

    out = tmp_path / "results"
    procs = [subprocess.Popen([sys.executable, "-m", "igrl_edu.cli", "reproduce", "fake-carla", "--preset", "tiny",
                               "--seeds", str(n), "--workers", "1", "--out", str(out)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=ENV) for n in (2, 1)]
    outcomes = [(p.wait(timeout=600), p.stderr.read()) for p in procs]
    assert sorted(rc for rc, _ in outcomes) == [0, 2], outcomes  # one ran; the other was refused, whichever came second
    refused = next(err for rc, err in outcomes if rc == 2)
    assert "in use by another igrl reproduce" in refused or "holds a reproduction with other settings" in refused
    run = json.loads((out / "run.json").read_text())
    assert f"{run['settings']['seeds']} seeds" in (out / "report.md").read_text()


@pytest.mark.parametrize("damage, why", [
    (lambda rec: {**rec, "result": {**rec["result"], "final_reward_per_step": 999.0}}, "does not match the SHA-256"),
    (lambda rec: {}, "holds no record of this task"),
    (lambda rec: {**rec, "result": {**rec["result"], "final_reward_per_step": None}}, "does not match the SHA-256"),
    (lambda rec: "NaN", None),
])
def test_an_edited_or_damaged_task_file_is_named_and_its_task_runs_again(finished, tmp_path, damage, why):
    out = _copy(finished[0], tmp_path / "results")
    task = sorted((out / "tasks").iterdir())[0]
    record = json.loads(task.read_text())
    damaged = damage(record)
    task.write_text(damaged if isinstance(damaged, str) else json.dumps(damaged))
    proc = igrl(*TINY, "--out", out, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    line = next(l for l in (proc.stdout + proc.stderr).splitlines() if str(task) in l)
    assert line.endswith("running that task again") and (why is None or why in line), line
    assert _numbers((out / "report.md").read_text()) == _numbers(finished[1])
    assert json.loads(task.read_text())["result"]["final_reward_per_step"] == record["result"]["final_reward_per_step"]


def test_a_seed_count_past_the_bound_is_one_line_at_once(tmp_path):
    start = time.monotonic()
    proc = igrl("reproduce", "--seeds", "100000000", "--out", tmp_path / "results")
    assert_one_line_error(proc, "--seeds must be an integer in [1, 1000]; got 100000000")
    assert time.monotonic() - start < 60 and not (tmp_path / "results").exists()
