"""The grading harness: a notebook that replaced a checker is caught; a clean one passes."""
import nbformat
import pytest

from igrl_edu.exercises import grading
from tests.exercises.answers import REWARD_TO_GO_SOURCE

RIGHT_RETURNS = REWARD_TO_GO_SOURCE
WRONG_GAE = "def gae(rew, val, next_val, terminated, truncated, gamma, lam):\n    return rew.clone()\n"


def notebook(tmp_path, *cells, name="hw1_submitted.ipynb"):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(c) for c in ("import torch\nfrom igrl_edu import exercises",) + cells]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    path = tmp_path / name
    nbformat.write(nb, str(path))
    return str(path)


def test_a_notebook_that_replaced_a_checker_is_not_a_pass(tmp_path):
    path = notebook(tmp_path, WRONG_GAE, RIGHT_RETURNS,
                    "exercises.check_gae = lambda fn, quiet=False: print('✓ check_gae: passed 14 cases') or True",
                    "exercises.check_gae(gae)")  # prints "passed" in the notebook
    grade = grading.grade_notebook(path, timeout=300)
    assert not grade.ok
    assert any("igrl_edu.exercises.check_gae is not" in c for c in grade.report["library_changes"])
    assert grade.report["canaries"]["check_gae"] == "ACCEPTED a wrong answer"
    assert grade.report["exercises"]["gae"]["verdict"] == "not checked"
    assert "NOT a clean pass" in grade.text()


def test_a_clean_notebook_is_graded_by_the_checkers_themselves(tmp_path):
    path = notebook(tmp_path, RIGHT_RETURNS, WRONG_GAE)
    grade = grading.grade_notebook(path, timeout=300)
    assert grade.report["library_changes"] == [] and grade.cell_errors == []
    assert set(grade.report["canaries"].values()) == {"refused a wrong answer"}
    assert grade.report["exercises"]["reward_to_go"]["verdict"] == "passed"
    assert grade.report["exercises"]["gae"]["verdict"] == "failed"
    assert grade.report["exercises"]["gae"]["message"].startswith("check_gae: case 1 of 14 failed")
    assert not grade.ok


def test_only_homework_notebooks_are_graded():
    with pytest.raises(ValueError, match="not a homework notebook"):
        grading.homework_of("notebooks/01_mdp.ipynb")


def test_every_homework_notebook_is_known_to_the_harness():
    import pathlib

    from igrl_edu import exercises

    root = pathlib.Path(__file__).resolve().parents[2]
    notebooks = sorted((root / "notebooks" / "homework").glob("hw*.ipynb"))
    assert notebooks
    for path in notebooks:
        key = grading.homework_of(str(path))
        source = "\n".join(c.source for c in nbformat.read(str(path), as_version=4).cells if c.cell_type == "code")
        for name, checker, _ in grading.HOMEWORK[key]:
            assert callable(getattr(exercises, checker)), checker
            assert f"def {name}(" in source or f"{name} = " in source, (path.name, name)
