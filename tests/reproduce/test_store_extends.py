"""A results folder whose preset only gains methods keeps its saved tasks and runs only the new ones."""
import copy
import json
import os

import pytest

from igrl_edu.reproduce import store
from igrl_edu.reproduce.driver import Task


def _settings(methods, **extra):
    values = {"name": "quick", "epochs": 50, "methods": list(methods), **extra}
    return {"experiments": ["pixels"], "preset": "quick", "seeds": 2, "device": "cpu",
            "preset_values": {"pixels": values}, "igrl_edu": "0.1"}


def test_extends_by_hand():
    old = _settings(["bc", "ppo"])
    assert store.extends(old, _settings(["bc", "ppo", "guided_dapg"], guided_coef=1.0))
    assert store.extends(old, _settings(["bc", "ppo", "guided_dapg"]))
    assert not store.extends(old, copy.deepcopy(old))  # the same settings: a resume, not an extension
    assert not store.extends(old, _settings(["bc"]))  # a method gone
    assert not store.extends(old, _settings(["ppo", "bc", "guided_dapg"]))  # the old ones reordered
    changed = _settings(["bc", "ppo", "guided_dapg"])
    changed["preset_values"]["pixels"]["epochs"] = 20  # an old method's setting changed
    assert not store.extends(old, changed)
    assert not store.extends(old, {**_settings(["bc", "ppo", "x"]), "seeds": 3})
    assert not store.extends(_settings(["bc"], guided_coef=1.0), _settings(["bc", "x"]))  # a value gone


def test_a_folder_whose_preset_gains_methods_keeps_its_tasks(tmp_path):
    results = store.ResultStore(str(tmp_path / "r"))
    old_tasks = [Task("pixels", m, s, "quick") for m in ("bc", "ppo") for s in range(2)]
    assert results.prepare(_settings(["bc", "ppo"]), old_tasks, resume=False, force=False) is False
    for t in old_tasks:
        results.save(t, {"method": t.method, "seed": t.seed})
    new_settings = _settings(["bc", "ppo", "guided_dapg"], guided_coef=1.0)
    new_tasks = old_tasks + [Task("pixels", "guided_dapg", s, "quick") for s in range(2)]
    assert results.prepare(new_settings, new_tasks, resume=False, force=False) is True
    assert [results.load(t) for t in old_tasks] == [{"method": t.method, "seed": t.seed} for t in old_tasks]
    assert [results.load(t) for t in new_tasks[4:]] == [None, None]
    run = json.load(open(os.path.join(str(tmp_path / "r"), "run.json")))
    assert run["settings"] == new_settings and run["extended_from"] == _settings(["bc", "ppo"])
    assert run["tasks"] == [t.key for t in new_tasks]
    # another change is still refused, and nothing is lost
    other = _settings(["bc", "ppo", "guided_dapg"], guided_coef=1.0)
    other["preset_values"]["pixels"]["epochs"] = 20
    with pytest.raises(store.ResultsExist, match="other settings"):
        results.prepare(other, new_tasks, resume=False, force=False)
    assert results.load(old_tasks[0]) == {"method": "bc", "seed": 0}
