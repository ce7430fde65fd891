"""Files written atomically, through a temporary file no one else can have planted, and JSON read back."""
import json
import os
import stat

from igrl_edu.runs.files import write_json, write_text
from tests.cli_helpers import igrl


def test_a_write_leaves_no_temporary_file_and_the_usual_permissions(tmp_path):
    path = tmp_path / "run.json"
    write_json(str(path), {"a": 1})
    assert json.loads(path.read_text()) == {"a": 1} and os.listdir(tmp_path) == ["run.json"]
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask


def test_a_symlink_at_the_target_is_replaced_not_written_through(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "out").mkdir()
    os.symlink(victim, tmp_path / "out" / "report.md")
    write_text(str(tmp_path / "out" / "report.md"), "the report")
    assert victim.read_text() == "precious"
    assert not os.path.islink(tmp_path / "out" / "report.md") and (tmp_path / "out" / "report.md").read_text() == "the report"


def test_a_symlink_planted_at_the_old_predictable_temporary_name_is_not_followed(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    os.symlink(victim, tmp_path / f"run.json.tmp-{os.getpid()}")  # PATH.tmp-<pid>: what a writer used to open
    write_json(str(tmp_path / "run.json"), {"a": 1})
    assert victim.read_text() == "precious"


def test_lessons_overwrite_replaces_a_symlinked_notebook_instead_of_writing_through_it(tmp_path):
    dest, victim = tmp_path / "course", tmp_path / "victim.txt"
    victim.write_text("precious")
    dest.mkdir()
    os.symlink(victim, dest / "01_driving_mdp.ipynb")
    proc = igrl("lessons", dest, "--overwrite")
    assert proc.returncode == 0, proc.stderr
    assert victim.read_text() == "precious"
    assert not os.path.islink(dest / "01_driving_mdp.ipynb") and json.loads((dest / "01_driving_mdp.ipynb").read_text())["cells"]


def _strict(text: str):
    """JSON as JSON.parse reads it: no NaN, no Infinity."""
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_nan_and_infinities_are_written_as_null_so_that_any_json_reader_takes_the_file(tmp_path):
    path = tmp_path / "history.json"
    write_json(str(path), {"loss": float("nan"), "curve": [1.0, float("inf"), -float("inf")], "n": 3, "s": None})
    assert _strict(path.read_text()) == {"loss": None, "curve": [1.0, None, None], "n": 3, "s": None}


def test_a_task_result_with_a_nan_reads_back_with_its_nan_and_its_checksum_holds(tmp_path):
    import math
    from dataclasses import dataclass

    from igrl_edu.reproduce.store import ResultStore

    @dataclass(frozen=True)
    class Task:
        key: str = "fake-carla-ppo-seed0"

    store = ResultStore(str(tmp_path))
    os.makedirs(store.tasks_dir)
    store.save(Task(), {"curve": [0.5, float("nan")], "final": 0.5})
    _strict((tmp_path / "tasks" / "fake-carla-ppo-seed0.json").read_text())
    back = store.load(Task())
    assert back["curve"][0] == 0.5 and math.isnan(back["curve"][1]) and back["final"] == 0.5 and store.damaged == {}


def test_every_saved_run_records_its_torch_thread_count(tmp_path):
    import torch

    from igrl_edu.algorithms.imitation import ImitationConfig
    from igrl_edu.algorithms.training import TrainResult
    from igrl_edu.policies import GaussianPolicy

    policy = GaussianPolicy((3,), [-1.0, -1.0], [1.0, 1.0], hidden=(4,))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        TrainResult(policy, [{"epoch": 0}], ImitationConfig()).save(str(tmp_path / "run"))  # the Python API, no CLI
    finally:
        torch.set_num_threads(before)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["torch_threads"] == 2
