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
