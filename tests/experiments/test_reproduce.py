"""A tiny version of `igrl reproduce` end to end: the files and fields it writes."""
import json
import os

import pytest

from igrl_edu.experiments import fake_carla, real_carla, reproduce
from igrl_edu.experiments.stats import first_epoch_reaching, intervals_separate, mean_ci, t_critical_95


def test_mean_ci_by_hand():
    # mean 2, s = 1, n = 3: half-width = t_{0.975,2} * 1 / sqrt(3) = 4.303 / 1.732 = 2.484
    m, h = mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and h == pytest.approx(4.303 / 3**0.5)
    assert t_critical_95(4) == 2.776
    assert first_epoch_reaching([0.1, 0.95, 0.2, 0.96, 0.97], 0.9) == 1
    assert first_epoch_reaching([0.1, 0.95, 0.2, 0.96, 0.97], 0.9, window=2) == 4
    assert first_epoch_reaching([0.1], 0.9) is None
    assert intervals_separate((1.0, 0.1), (2.0, 0.1)) and not intervals_separate((1.0, 0.6), (2.0, 0.6))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("results"))
    summaries = reproduce.reproduce(("fake-carla", "real-carla"), preset="tiny", seeds=2, out_dir=out, workers=1, log=lambda s: None)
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
    preset = fake_carla.PRESETS["tiny"]
    assert s["seeds"] == 2 and s["settings"]["epochs"] == preset.epochs
    assert set(s["methods"]) == {"bc", "ppo", "ibrl", "rri"}
    for method in ("ppo", "ibrl", "rri"):
        e = s["methods"][method]
        assert len(e["curves"]["reward_per_step"]) == 2 and len(e["curves"]["reward_per_step"][0]) == preset.epochs
        assert len(e["final_mean_action"]["mean"]) == 3 and len(e["final_mean_action"]["per_seed"]) == 2
        assert set(e["epochs_to_threshold"]) >= {"threshold", "per_seed", "reached"}
        assert e["wall_time"]["mean"] > 0
    assert all(v == 0.0 for run in s["methods"]["ppo"]["curves"]["bonus_per_step"] for v in run)
    assert any(v != 0.0 for run in s["methods"]["ibrl"]["curves"]["bonus_per_step"] for v in run)


def test_real_carla_summary_and_report(tiny_run):
    out, _ = tiny_run
    s = json.load(open(os.path.join(out, "real-carla", "summary.json")))
    e = s["methods"]["ppo"]
    assert len(e["curves"]["reward_per_step"][0]) == real_carla.PRESETS["tiny"].epochs
    report = open(os.path.join(out, "report.md")).read()
    for needle in ("0.07, 0.31, 0.52", "0.003, 0.24, 0.37", "0.28, ±0.003, 0.42", "≈ 0.84", "36 h", "CARLA is not available"):
        assert needle in report


def test_same_seed_same_result():
    a = fake_carla.run_method("ppo", 3, fake_carla.PRESETS["tiny"])
    b = fake_carla.run_method("ppo", 3, fake_carla.PRESETS["tiny"])
    assert a["reward_per_step"] == b["reward_per_step"] and a["final_mean_action"] == b["final_mean_action"]


def test_bad_arguments():
    with pytest.raises(ValueError, match="experiment"):
        reproduce.reproduce(("carla",), preset="tiny", seeds=1)
    with pytest.raises(ValueError, match="preset"):
        reproduce.reproduce(("fake-carla",), preset="huge", seeds=1)
