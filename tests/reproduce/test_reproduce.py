"""A tiny version of `igrl reproduce` end to end: the files and fields it writes, stopping and going on."""
import json
import os
import re

import pytest

from igrl_edu.experiments import paper_car_world, paper_fake_carla
from igrl_edu.reproduce import driver, registry, store


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("results"))
    summaries = driver.reproduce(("fake-carla", "real-carla"), preset="tiny", seeds=2, out_dir=out, workers=1, log=lambda s: None)
    return out, summaries


def test_files_written(tiny_run):
    out, _ = tiny_run
    assert os.path.isfile(os.path.join(out, "report.md"))
    for f in ("summary.json", "figure2.png", "methods.png"):
        assert os.path.getsize(os.path.join(out, "fake-carla", f)) > 0
    for f in ("summary.json", "figure3.png"):
        assert os.path.getsize(os.path.join(out, "real-carla", f)) > 0


def test_fake_carla_summary_fields(tiny_run):
    out, _ = tiny_run
    s = json.load(open(os.path.join(out, "fake-carla", "summary.json")))
    preset = paper_fake_carla.PRESETS["tiny"]
    assert s["seeds"] == 2 and s["settings"]["epochs"] == preset.ppo.epochs
    assert set(s["methods"]) == {"bc", "ppo", "ibrl", "rri"}
    for method in ("ppo", "ibrl", "rri"):
        e = s["methods"][method]
        assert len(e["curves"]["reward_per_step"]) == 2 and len(e["curves"]["reward_per_step"][0]) == preset.ppo.epochs
        assert len(e["final_mean_action"]["mean"]) == 3 and len(e["final_mean_action"]["per_seed"]) == 2
        assert set(e["epochs_to_threshold"]) >= {"threshold", "per_seed", "reached"}
        assert e["wall_time"]["mean"] > 0
    assert all(v == 0.0 for run in s["methods"]["ppo"]["curves"]["bonus_per_step"] for v in run)
    assert any(v != 0.0 for run in s["methods"]["ibrl"]["curves"]["bonus_per_step"] for v in run)


def test_real_carla_summary_and_report(tiny_run):
    out, _ = tiny_run
    s = json.load(open(os.path.join(out, "real-carla", "summary.json")))
    e = s["methods"]["ppo"]
    assert len(e["curves"]["reward_per_step"][0]) == paper_car_world.PRESETS["tiny"].ppo.epochs
    report = open(os.path.join(out, "report.md")).read()
    for needle in ("0.07, 0.31, 0.52", "0.003, 0.24, 0.37", "0.28, ±0.003, 0.42", "≈ 0.84", "36 h", "CARLA is not available"):
        assert needle in report


def test_same_seed_same_result():
    a = paper_fake_carla.run_method("ppo", 3, paper_fake_carla.PRESETS["tiny"])
    b = paper_fake_carla.run_method("ppo", 3, paper_fake_carla.PRESETS["tiny"])
    assert a["reward_per_step"] == b["reward_per_step"] and a["final_mean_action"] == b["final_mean_action"]


def _without_times(text: str) -> str:
    """A report with its wall times taken out (they differ between any two runs)."""
    text = re.sub(r"Total wall time \d+ s( \(in \d+ sessions[^)]*\))?", "Total wall time", text)
    return re.sub(r"\| wall time per run \|[^\n]*", "| wall time per run |", text)


def _summary_without_times(path: str) -> dict:
    s = json.load(open(path))
    s.pop("machine")
    for entry in s["methods"].values():
        entry.pop("wall_time")
    return s


def test_an_interrupted_reproduction_resumes_to_the_same_report(tiny_run, tmp_path, monkeypatch):
    out = str(tmp_path / "results")
    real_task, started = driver.run_task, []

    def stop_at_the_fourth(task):
        started.append(task.key)
        if len(started) == 4:
            raise KeyboardInterrupt  # as Ctrl-C does, in the middle of a task
        return real_task(task)

    monkeypatch.setattr(driver, "run_task", stop_at_the_fourth)
    args = dict(experiments=("fake-carla", "real-carla"), preset="tiny", seeds=2, out_dir=out, workers=1)
    with pytest.raises(driver.Interrupted, match="interrupted: 3 of 10 tasks are saved"):
        driver.reproduce(**args, log=lambda s: None)
    assert sorted(os.listdir(os.path.join(out, "tasks"))) == sorted(f"{k}.json" for k in started[:3])
    assert not os.path.exists(os.path.join(out, "report.md"))
    monkeypatch.setattr(driver, "run_task", real_task)
    lines = []
    driver.reproduce(**args, log=lines.append)
    assert lines[0].startswith(f"resuming {out}: 3 of 10 tasks") and sum(" done (" in line for line in lines) == 7
    # same seeds, same numbers: the report and summaries of the uninterrupted run, but for the times
    report_of = lambda d: open(os.path.join(d, "report.md")).read()  # noqa: E731
    assert "in 2 sessions: the run was stopped and resumed" in report_of(out)
    assert _without_times(report_of(out)) == _without_times(report_of(tiny_run[0]))
    for exp in ("fake-carla", "real-carla"):
        ours, theirs = (_summary_without_times(os.path.join(d, exp, "summary.json")) for d in (out, tiny_run[0]))
        assert ours == theirs


def test_a_folder_with_other_settings_is_never_overwritten(tiny_run):
    out = tiny_run[0]
    before = open(os.path.join(out, "report.md")).read()
    with pytest.raises(store.ResultsExist, match=r"holds a reproduction with other settings \(seeds 2 there, 1 here\)"):
        driver.reproduce(("fake-carla", "real-carla"), preset="tiny", seeds=1, out_dir=out, workers=1, log=lambda s: None)
    with pytest.raises(store.ResultsExist, match="preset 'tiny' there, 'lesson' here"):
        driver.reproduce(("fake-carla", "real-carla"), preset="lesson", seeds=2, out_dir=out, workers=1, log=lambda s: None)
    assert open(os.path.join(out, "report.md")).read() == before


def test_a_finished_folder_of_the_same_settings_only_rewrites_the_report(tiny_run, monkeypatch):
    def must_not_run(task):
        raise AssertionError(f"{task.key} ran again")

    monkeypatch.setattr(driver, "run_task", must_not_run)
    lines = []
    driver.reproduce(("fake-carla", "real-carla"), preset="tiny", seeds=2, out_dir=tiny_run[0], workers=1, log=lines.append)
    assert lines[0] == f"{tiny_run[0]} holds all 10 tasks (fake-carla, real-carla; preset tiny; 2 seeds); writing the report"


def _earlier_results(folder) -> None:
    """A results folder as an earlier igrl_edu left it: a report and summaries, no run.json."""
    os.makedirs(folder / "fake-carla")
    (folder / "report.md").write_text("# Reproduction report\n\nTotal wall time 560 s ...\n")
    (folder / "fake-carla" / "summary.json").write_text(json.dumps({"settings": {"name": "quick"}, "seeds": 5}))
    (folder / "notes.txt").write_text("mine")


def test_a_folder_that_is_not_a_reproduction_is_refused_even_when_forced(tmp_path):
    _earlier_results(tmp_path / "results")
    before = {p: p.read_text() for p in (tmp_path / "results").rglob("*") if p.is_file()}
    for force in (False, True):
        with pytest.raises(store.ResultsExist, match=r"holds no reproduction \(no readable run.json\) \(it holds an "
                                                         r"earlier report: preset quick, 5 seeds\); .*not even with --force"):
            driver.reproduce(("fake-carla",), preset="tiny", seeds=1, out_dir=str(tmp_path / "results"), workers=1,
                             force=force)
    assert {p: p.read_text() for p in (tmp_path / "results").rglob("*") if p.is_file()} == before


def test_force_removes_only_the_files_the_run_json_lists(tmp_path):
    out = tmp_path / "results"
    (out / "tasks").mkdir(parents=True)
    (out / "fake-carla").mkdir()
    listed = [out / "report.md", out / "fake-carla" / "summary.json", out / "tasks" / "fake-carla-ppo-seed0.json"]
    kept = [out / "notes.txt", out / "tasks" / "mine.json", out / "real-carla" / "summary.json"]
    (out / "real-carla").mkdir()
    for path in listed + kept:
        path.write_text("{}")
    settings = {"experiments": ["fake-carla"], "preset": "quick", "seeds": 1}
    (out / "run.json").write_text(json.dumps({"settings": settings, "tasks": ["fake-carla-ppo-seed0"], "sessions": []}))
    results = store.ResultStore(str(out))
    with results.locked():
        assert results.prepare({"experiments": ["fake-carla"], "preset": "tiny", "seeds": 1}, [], False, True) is False
    assert not any(p.exists() for p in listed) and all(p.read_text() == "{}" for p in kept)


def test_the_cli_refuses_to_overwrite_in_one_line(tmp_path):
    from tests.cli_helpers import assert_one_line_error, igrl

    _earlier_results(tmp_path / "results")
    for force in ([], ["--force"]):  # --force on a folder that holds no reproduction: refused, nothing removed
        proc = igrl("reproduce", "--preset", "tiny", "--seeds", "1", "--out", tmp_path / "results", *force)
        assert_one_line_error(proc, "holds no reproduction", "preset quick, 5 seeds", "nothing there is removed")
    assert (tmp_path / "results" / "report.md").read_text().startswith("# Reproduction report\n\nTotal wall time 560 s")
    assert (tmp_path / "results" / "fake-carla" / "summary.json").exists()
    assert "--force" in igrl("reproduce", "--help").stdout


def test_resume_insists_on_a_run_to_go_on_with(tmp_path):
    with pytest.raises(store.ResultsExist, match="holds no reproduction of these settings to resume"):
        driver.reproduce(("fake-carla",), preset="tiny", seeds=1, out_dir=str(tmp_path / "new"), resume=True)


def test_a_failing_task_keeps_the_others(tmp_path, monkeypatch):
    real_task = driver.run_task

    def fail_ppo(task):
        if task.method == "ppo":
            raise ValueError("boom")
        return real_task(task)

    monkeypatch.setattr(driver, "run_task", fail_ppo)
    out = str(tmp_path / "results")
    with pytest.raises(RuntimeError, match=r"(?s)1 of 4 tasks failed \(fake-carla-ppo-seed0\); the 3 others are saved.*ValueError: boom"):
        driver.reproduce(("fake-carla",), preset="tiny", seeds=1, out_dir=out, workers=1, log=lambda s: None)
    assert len(os.listdir(os.path.join(out, "tasks"))) == 3


def test_the_longest_tasks_start_first():
    order = [(t.experiment, t.method) for t in driver.tasks_for(registry.PAPER_EXPERIMENTS, 2, "quick")]
    kinds = [("fake-carla", "rl") if e == "fake-carla" and m != "bc" else (e, m) for e, m in order]
    # the Fake CARLA RL runs (cloning first for ibrl and rri), then the car world's PPO, then cloning alone
    assert kinds == [("fake-carla", "rl")] * 6 + [("real-carla", "ppo")] * 2 + [("fake-carla", "bc")] * 2
    assert [m for _, m in order[:6]] == ["ibrl", "ibrl", "rri", "rri", "ppo", "ppo"]


def test_bad_arguments():
    with pytest.raises(ValueError, match="experiment"):
        driver.reproduce(("carla",), preset="tiny", seeds=1)
    with pytest.raises(ValueError, match="preset"):
        driver.reproduce(("fake-carla",), preset="huge", seeds=1)
