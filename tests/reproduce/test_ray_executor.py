"""--executor ray on a Ray instance of this machine: the numbers of the local executor, stopping and going on.

One Ray instance (2 CPUs) serves the whole module, as a cluster's head node would: the executor
in this process uses it as it is, and ``igrl reproduce --address`` connects to it from a child
process, as a driver on a cluster's head node does.
"""
import json
import logging
import os
import signal
import sys
import time

import pytest
import ray

from igrl_edu.cli.main import main
from igrl_edu.reproduce import driver, registry
from igrl_edu.reproduce.events import task_events_dir
from igrl_edu.reproduce.executors import ExecutorUnavailable, make_executor
from igrl_edu.reproduce.executors.ray import RayExecutor
from igrl_edu.runs import tensorboard as tb
from tests import cli_helpers
from tests.cli_helpers import Child, igrl
from tests.reproduce.test_executors import describe
from tests.reproduce.test_reproduce import _summary_without_times

# One worker runs this module (`make unit` distributes with --dist loadgroup): one Ray instance, not two.
pytestmark = pytest.mark.xdist_group("ray")


@pytest.fixture(scope="module")
def ray_address():
    """A Ray instance of 2 CPUs on this machine; its address (HOST:PORT), as ``ray start --head`` prints it."""
    handler = signal.getsignal(signal.SIGTERM)
    for attempt in range(2):  # on a busy machine Ray can miss its fixed 30 s start-up deadline once
        try:
            ray.init(address="local", num_cpus=2, include_dashboard=False, object_store_memory=100 * 2**20,
                     logging_level=logging.WARNING, log_to_driver=False)
            break
        except Exception:
            if attempt:
                raise
    signal.signal(signal.SIGTERM, handler)  # ray.init puts its own in place
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


def test_each_task_runs_once_in_a_ray_worker_with_one_torch_thread(ray_address):
    with RayExecutor() as ex:  # the Ray this process already runs: used, and left running
        for task in (0, 1, "fail"):
            ex.submit(describe, task)
        done = {d.task: d for d in ex.results()}
        assert ex.where() == {"executor": "ray", "address": None, "cpu_count": 2, "workers": 2, "gpus": []}
    assert ray.is_initialized()
    assert sorted(done, key=str) == [0, 1, "fail"]
    assert {done[t].result["threads"] for t in (0, 1)} == {1} and done[0].result["pid"] != os.getpid()
    assert "ValueError: boom" in done["fail"].error and "Traceback" in done["fail"].error


def test_workers_caps_the_tasks_at_once_and_keeps_their_order(ray_address):
    with RayExecutor(workers=1) as ex:
        for task in (3, 1, 2):
            ex.submit(describe, task)
        assert [d.task for d in ex.results()] == [3, 1, 2]


def test_a_gpu_task_on_a_cluster_without_gpus_is_refused_at_once(ray_address, tmp_path):
    with pytest.raises(ExecutorUnavailable, match=r"--device cuda: the Ray cluster on this machine has no GPU \(2 CPUs\)"):
        make_executor("ray", device="cuda", gpus_per_task=0.5)
    assert ray.is_initialized()
    # reproduce refuses it before any task, and leaves no results folder that would pin device 'cuda'
    with pytest.raises(ExecutorUnavailable, match="has no GPU"):
        driver.reproduce(("real-carla",), preset="tiny", seeds=1, device="cuda", out_dir=str(tmp_path / "out"),
                            executor="ray", log=lambda s: None)
    assert not (tmp_path / "out").exists()


def _without_wall_times(obj):
    """A task's result with its clock readings taken out (they differ between any two runs)."""
    if isinstance(obj, dict):
        return {k: _without_wall_times(v) for k, v in obj.items() if k != "wall_time"}
    if isinstance(obj, list):
        return [_without_wall_times(v) for v in obj]
    return obj


def test_reproduce_on_ray_stops_goes_on_and_equals_the_local_executor(ray_address, tmp_path, monkeypatch):
    # Ray's local instances ask for its token (~/.ray/auth_token); a driver that connects sends it in this mode
    monkeypatch.setitem(cli_helpers.ENV, "RAY_AUTH_MODE", "token")
    local, on_ray, events = str(tmp_path / "local"), tmp_path / "ray", tmp_path / "tb"
    SEEDS = 3  # 15 tasks, one at a time: enough left to interrupt after the first, however fast the machine
    n = len(driver.tasks_for(registry.PAPER_EXPERIMENTS, SEEDS, "tiny"))
    driver.reproduce(("fake-carla", "real-carla"), preset="tiny", seeds=SEEDS, out_dir=local, workers=1, log=lambda s: None)
    argv = ["reproduce", "fake-carla", "real-carla", "--preset", "tiny", "--seeds", str(SEEDS), "--executor", "ray", "--address", ray_address,
            "--workers", "1", "--out", on_ray, "--tensorboard", events]
    # Ctrl-C once the first task is saved: the others are cancelled on the cluster, the saved one kept
    child = Child(tmp_path, *argv)
    try:
        child.wait_for(lambda: (on_ray / "tasks").is_dir() and any((on_ray / "tasks").iterdir()), timeout=180)
        assert child.interrupt() == 130, child.stderr
    finally:
        child.kill()
    saved = len(list((on_ray / "tasks").iterdir()))
    assert 1 <= saved < n and f"interrupted: {saved} of {n} tasks are saved" in child.stderr
    deadline = time.monotonic() + 30  # the cancelled tasks give their CPUs back
    while ray.available_resources().get("CPU", 0) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ray.available_resources().get("CPU", 0) == 2
    # the same command goes on with the missing tasks
    proc = igrl(*argv, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"already saved; running the other {n - saved} on the Ray cluster at {ray_address} (2 CPUs; 1 task at a time)" in proc.stdout
    for exp in ("fake-carla", "real-carla"):
        assert _summary_without_times(on_ray / exp / "summary.json") == _summary_without_times(os.path.join(local, exp, "summary.json"))
    for task in driver.tasks_for(registry.PAPER_EXPERIMENTS, SEEDS, "tiny"):
        ours, theirs = (json.loads(open(os.path.join(d, "tasks", f"{task.key}.json")).read())["result"] for d in (on_ray, local))
        assert _without_wall_times(ours) == _without_wall_times(theirs), task.key
        # each task's history as TensorBoard events: those of the first session and of the second alike
        scalars = tb.read_scalars(task_events_dir(str(events), task))
        if task.method == "bc":
            assert [v for _, v in scalars["train/train_loss"]] == pytest.approx([r["train_loss"] for r in ours["il_history"]], rel=1e-6)
        else:
            assert scalars["train/reward_per_step"] == [(r["env_steps"], pytest.approx(r["reward_per_step"], rel=1e-6))
                                                        for r in ours["history"]]
            assert len(scalars["train/clip_frac"]) == len(scalars["train/policy_std/throttle"]) == 3
    run = json.loads((on_ray / "run.json").read_text())
    assert [(s["executor"], s["interrupted"]) for s in run["sessions"]] == [("ray", True), ("ray", False)]


def test_without_ray_the_ray_executor_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if it were not installed
    assert main(["reproduce", "--preset", "tiny", "--executor", "ray", "--out", str(tmp_path / "results")]) == 2
    err = capsys.readouterr().err
    assert err == 'igrl reproduce: error: the ray executor needs Ray, which is not installed: pip install ".[cluster]"\n'
    assert not (tmp_path / "results").exists()
    with pytest.raises(ExecutorUnavailable, match=r'pip install "\.\[cluster\]"'):
        RayExecutor()


@pytest.mark.parametrize("argv, needle", [
    (["--address", "auto"], "--address is for --executor ray"),
    (["--gpus-per-task", "0.5"], "--gpus-per-task is for --executor ray"),
    (["--executor", "ray", "--gpus-per-task", "0"], "--gpus-per-task must be in (0, 1]"),
    (["--executor", "ray", "--gpus-per-task", "0.5"], "--gpus-per-task is for --device cuda"),
])
def test_ray_options_out_of_place_are_one_line(tmp_path, capsys, argv, needle):
    assert main(["reproduce", "--preset", "tiny", *argv, "--out", str(tmp_path / "results")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert not (tmp_path / "results").exists()
