"""The from-pixels comparison: its observation, its evaluation, one tiny run of every method, the report."""
import copy
import dataclasses
import json
import os

import gymnasium as gym
import numpy as np
import pytest
import torch

from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.rri import RRIConfig
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.experts import LaneExpert
from igrl_edu.envs.wrappers import CameraFrames, newest_frame
from igrl_edu.experiments import from_pixels
from igrl_edu.experiments.from_pixels import report, runs
from igrl_edu.experiments.from_pixels.preset import METRICS, ibrl_method
from igrl_edu.experiments.lane_task import DemoSpec
from igrl_edu.policies import make_policy

TINY = from_pixels.PRESETS["tiny"]


def camera_env(k=2, shape=(3, 12, 24)):
    env = gym.make(CAR_WORLD_ID, observation="camera", reward="lane", image_shape=shape)
    return CameraFrames(env, k)


def test_camera_frames_stack_the_newest_last():
    env = camera_env(k=3)
    assert env.observation_space.shape == (9, 12, 24)
    obs, _ = env.reset(seed=0, options={"spawn_index": 0})
    assert obs.shape == (9, 12, 24) and env.observation_space.contains(obs)
    assert np.array_equal(obs[0:3], obs[6:9])  # at a reset the first frame fills every slot
    first = obs[6:9].copy()
    frames = [first]
    for _ in range(3):
        obs, *_ = env.step(np.array([0.0, 0.0, 1.0], dtype=np.float32))
        frames.append(obs[6:9].copy())
    assert np.array_equal(obs[0:3], frames[1]) and np.array_equal(obs[3:6], frames[2])  # oldest first
    assert np.array_equal(newest_frame(obs), np.moveaxis(frames[3], 0, -1))
    assert not np.array_equal(frames[0], frames[3])  # the car moved


def test_camera_frames_refuse_vectors():
    with pytest.raises(ValueError, match="stacks images"):
        CameraFrames(gym.make(CAR_WORLD_ID, observation="lane"), 2)
    with pytest.raises(ValueError, match="k >= 1"):
        camera_env(k=0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(ppo=dataclasses.replace(TINY.ppo, epochs=5),
          rri=RRIConfig(ppo=dataclasses.replace(TINY.ppo, epochs=1), value_warmup_epochs=5)), "warmup"),
    (dict(ppo=dataclasses.replace(TINY.ppo, lr=3e-4)), "rl_configs"),  # RRI and IBRL left on the other PPO run
    (dict(imitation=dataclasses.replace(TINY.imitation, epochs=7)), "dagger.imitation"),
    (dict(demos=DemoSpec(3, (0,))), "bc_sizes"),
    (dict(lambda_sweep=(0.05,)), "repeats"),
])
def test_preset_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(TINY, **kwargs)


def test_presets_differ_only_where_stated():
    paper, quick = from_pixels.PRESETS["paper"], from_pixels.PRESETS["quick"]
    assert paper.image_shape == (3, 88, 200) and paper.arch == "cil" and paper.env_steps == 100_000
    ours, theirs = from_pixels.preset_values(paper), from_pixels.preset_values(quick)
    differ = {k for k in ours if ours[k] != theirs[k]}
    assert differ == {"name", "image_shape", "arch", "epochs", "env_steps"}
    assert "ibrl" in quick.methods and ibrl_method(5e-4) in quick.methods


def test_preset_values_read_back_from_json_are_equal():
    # reproduce compares them with run.json's to resume a run: a tuple must not differ from its list
    for preset in from_pixels.PRESETS.values():
        values = from_pixels.preset_values(preset)
        assert json.loads(json.dumps(values)) == values


def test_a_standstill_stays_on_the_road_but_neither_completes_nor_succeeds():
    preset = dataclasses.replace(TINY, eval_max_steps=60)
    env = camera_env()
    stop = make_policy(env.observation_space, env.action_space, arch="small_cnn")
    with torch.no_grad():
        stop.mu_head.bias.copy_(torch.tensor([0.0, 1.0, 0.0]))  # full brake
        stop.mu_head.weight.zero_()
    metrics = runs.evaluate(stop, preset, seed=0)
    assert metrics["on_road_rate"] == 1.0 and metrics["success_rate"] == 0.0
    assert metrics["route_completion"] < 0.05 and metrics["mean_distance"] < 2.0
    assert metrics["mean_abs_offset"] != metrics["mean_abs_offset"]  # NaN: no car moved, no offset to rank by
    expert = runs.evaluate(LaneExpert(), preset, seed=0)
    assert expert["success_rate"] == expert["route_completion"] == expert["on_road_rate"] == 1.0


def test_every_method_of_a_seed_is_scored_on_its_starts_and_seeds_differ():
    a, b = runs.starts(TINY, 0), runs.starts(TINY, 0)
    assert a == b and a[0] == list(TINY.eval_spawn_indices)
    assert not set(runs.starts(TINY, 1)[1]) & set(a[1])


def off_road_policy():
    env = camera_env()
    policy = make_policy(env.observation_space, env.action_space, arch="small_cnn")
    with torch.no_grad():
        policy.mu_head.weight.zero_()
        policy.mu_head.bias.copy_(torch.tensor([1.0, 0.0, 1.0]))  # full right lock, full throttle
    return policy


def test_failure_frames_show_the_view_as_the_car_leaves_the_road():
    preset = dataclasses.replace(TINY, eval_max_steps=100, failure_frames=3)
    policy = off_road_policy()
    final = runs.evaluate(policy, preset, seed=0, views=True)
    assert final["success_rate"] == 0.0 and final["on_road_rate"] == 0.0
    failure = runs.failure_frames(final, preset, seed=0)
    assert failure["spawn_index"] == preset.eval_spawn_indices[0] and len(failure["frames"]) == 3
    assert failure["eval_seed"] == runs.starts(preset, 0)[1][0]
    assert np.asarray(failure["frames"][0]).shape == (12, 24, 3)
    assert failure["first_step"] == failure["steps"] - 3
    offsets = np.abs(failure["offsets"])
    # each frame with the offset of the state it shows: drifting out, still on the road before the last step
    assert np.all(np.diff(offsets) > 0) and offsets[-1] <= 3.5


def test_the_views_are_the_evaluations_own_episodes_each_frame_with_the_offset_of_its_state():
    # the frames come from the very episodes the evaluation scored (all cars driven together), and
    # the entry of step t pairs the frame the policy saw before acting with the offset of that state:
    # the reset's for t = 0, then the one step t - 1 returned
    preset = dataclasses.replace(TINY, eval_max_steps=40)
    policy = off_road_policy()
    spawns, seeds = runs.starts(preset, 0)
    sink = runs.Views(preset.image_shape[0])
    trajectories = runs.drive_many(policy, spawns, seeds, preset.env_kwargs, preset.eval_max_steps,
                                   wrapper=preset.vector_wrapper, sink=sink)
    for traj, frames, offsets, steps in zip(trajectories, sink.frames, sink.offsets, sink.steps):
        assert steps == len(frames) == len(offsets) == traj.steps
        assert offsets[1:] == traj.offsets[:-1].tolist() and np.isfinite(offsets[0])
        assert np.asarray(frames[0]).shape == (12, 24, 3)
    final = runs.evaluate(policy, preset, seed=0, views=True)
    assert final["distance"] == np.round([t.final_distance for t in trajectories], 2).tolist()
    for view, offsets in zip(final["views"], sink.offsets):  # it keeps the last failure_frames of each episode
        kept = min(preset.failure_frames, len(offsets))
        assert len(view["offsets"]) == kept and view["offsets"] == offsets[-kept:]  # the evaluation's own episodes


def test_the_evaluation_hook_does_not_change_training():
    preset = TINY
    config = runs.ppo_config(preset, seed=0, device="cpu")
    plain = ppo.train(runs.training_env(preset, preset.ppo.num_envs), config, quiet=True)
    hook = runs.EvaluateEvery(preset, config.epochs, seed=0)
    hooked = ppo.train(runs.training_env(preset, preset.ppo.num_envs), config, quiet=True, update_fn=hook)
    for a, b in zip(plain.history, hooked.history):
        assert a["reward_per_step"] == b["reward_per_step"] and a["policy_loss"] == b["policy_loss"]
    # before the first update, after every eval_every-th epoch and after the last
    assert [p["env_steps"] for p in hook.points] == [0, 400, 600]


@pytest.fixture(scope="module")
def tiny_runs():
    return {m: runs.run_method(m, 0, TINY) for m in TINY.methods}


def test_every_method_runs_and_counts_what_it_used(tiny_runs):
    for method, run in tiny_runs.items():
        json.dumps(run)  # JSON-ready
        assert run["method"] == method and set(METRICS) <= set(run)
        assert 0.0 <= run["success_rate"] <= run["on_road_rate"] <= 1.0 and 0.0 <= run["route_completion"] <= 1.0
        assert len(run["success"]) == len(run["completion"]) == len(TINY.eval_spawn_indices) * TINY.eval_repeats
        assert np.asarray(run["path"]).shape[1] == 2
    assert tiny_runs["bc"]["expert_labels"] == TINY.demos.pairs and tiny_runs["bc"]["env_steps"] == 0
    assert [p["expert_labels"] for p in tiny_runs["bc"]["curve"]] == [s.pairs for s in TINY.bc_sizes]
    steps = TINY.dagger.rounds * TINY.dagger.steps_per_round
    assert tiny_runs["dagger"]["expert_labels"] == TINY.demos.pairs + steps
    assert tiny_runs["dagger"]["env_steps"] == steps
    assert tiny_runs["ppo"]["expert_labels"] == 0
    rl = [m for m in TINY.methods if m not in ("bc", "dagger", "dagger_geometric")]
    assert {tiny_runs[m]["env_steps"] for m in rl} == {TINY.env_steps}  # the same budget for every RL method
    for m in rl:
        assert [p["env_steps"] for p in tiny_runs[m]["curve"]] == [0, 400, 600]
    # RRI's first point is the clone it starts from
    assert tiny_runs["rri"]["curve"][0]["success_rate"] == tiny_runs["bc"]["success_rate"]
    assert tiny_runs["rri"]["curve"][0]["mean_distance"] == pytest.approx(tiny_runs["bc"]["mean_distance"])
    assert tiny_runs["ibrl"]["bonus_lambda"] == TINY.ibrl.bonus_lambda
    assert any(b != 0.0 for b in tiny_runs["ibrl"]["train_bonus_per_step"])
    assert all(b == 0.0 for b in tiny_runs["rri"]["train_bonus_per_step"])


def test_frozen_rri_keeps_the_clones_convolutions(tiny_runs):
    clone = runs.clone(TINY.demos, TINY, 0, "cpu")
    names = runs.frozen_layers(clone)
    assert names == ("body.convs.0", "body.convs.2")


def test_same_seed_same_run():
    a = runs.run_method("rri", 1, TINY)
    b = runs.run_method("rri", 1, TINY)
    assert a["curve"] == b["curve"] and a["success"] == b["success"] and a["path"] == b["path"]


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="method must be one of"):
        runs.run_method("gail", 0, TINY)


# --------------------------------------------------------------------------- the report
def test_reaching_counts_censored_seeds():
    r = report.reaching([1000, None, 3000], budget=5000)
    assert r["reached"] == 2 and r["median"] == 3000 and r["mean"] is None
    assert report.reaching([None, None, 1000], 5000)["median"] is None  # most never got there
    r = report.reaching([1000, 2000, None, None], 5000)
    assert r["median"] is None  # the median falls between 2000 and a censored seed
    r = report.reaching([1000, 3000], 5000)
    assert r["mean"] == 2000 and r["median"] == 2000


def fake_run(method, seed, completion, distance, steps=None):
    """A run as run_method returns it, with chosen numbers."""
    lam = {"ibrl": TINY.ibrl.bonus_lambda}.get(method, float(method.split("_", 1)[1]) if method.startswith("ibrl_") else None)
    curve = [{"env_steps": 0, "expert_labels": 200, **{k: completion for k in METRICS}}]
    for point in curve:
        point["mean_distance"] = distance
    return {"method": method, "seed": seed, "expert_labels": 200, "env_steps": 600, "success_rate": completion,
            "route_completion": completion, "on_road_rate": 1.0, "mean_distance": distance, "reward_per_step": 0.5,
            "mean_abs_offset": 0.3, "success": [1, 0], "completion": [1.0, 0.4], "on_road": [1, 1],
            "distance": [distance, distance], "curve": curve,
            "steps_to_threshold": steps, "labels_to_threshold": None, "path": [[0.0, 0.0], [1.0, 1.0]],
            "failure": None, "policy_std": [0.1, 0.1, 0.1], "wall_time": 1.0, "bonus_lambda": lam}


def fake_summary(dagger_completion):
    runs = []
    for seed, jitter in enumerate((-0.02, 0.0, 0.02)):
        runs.append(fake_run("bc", seed, 0.2 + jitter, 50.0 + 10 * jitter))
        runs.append(fake_run("dagger", seed, dagger_completion + jitter, 150.0 + 10 * jitter))
    expert = {"success_rate": 1.0, "route_completion": 1.0, "on_road_rate": 1.0, "mean_distance": 160.0, "reward_per_step": 0.99,
              "mean_abs_offset": 0.1, "path": [[0.0, 0.0]], "frames": [], "frame_steps": []}
    return from_pixels.summarise(runs, from_pixels.preset_values(TINY), 3, {"device": "cpu"}, expert)


def test_comparisons_are_computed_from_the_data():
    better = " ".join(report.findings(fake_summary(0.9)))
    assert "DAgger has the higher route completion" in better
    worse = " ".join(report.findings(fake_summary(0.05)))
    assert "π_IL has the higher route completion" in worse
    tied = " ".join(report.findings(fake_summary(0.2)))
    assert "cannot be told apart with 3 seeds" in tied
    assert ("Aim: DAgger ≥ 0.95 within 3 rounds from the small clone — after 1 rounds, route completion 0.90 "
            "[0.85, 0.95]: not met") in better


def test_rates_are_printed_with_intervals_clipped_to_0_and_1():
    s = fake_summary(0.9)
    # a t interval of 0.42 ± 1.10 would leave [0, 1]
    s["methods"]["bc"]["success_rate"] = report.metric_stat("success_rate", [0.0, 1.0, 0.25])
    cell = report._ci(s["methods"]["bc"]["success_rate"])
    assert cell == "0.42 [0.00, 1.00]" and "±" not in cell


def test_summary_keys_per_method():
    s = fake_summary(0.9)
    for method in ("bc", "dagger"):
        e = s["methods"][method]
        for key in ("route_completion", "success_rate", "mean_distance", "reward_per_step"):
            assert len(e[key]["per_seed"]) == 3 and e[key]["ci95"] is not None
        assert 0.0 <= e["route_completion"]["low"] <= e["route_completion"]["high"] <= 1.0
        assert len(e["curves"]["route_completion"]) == 3


def test_summary_figures_and_section_of_tiny_runs(tiny_runs, tmp_path):
    runs = list(tiny_runs.values()) + [dict(copy.deepcopy(r), seed=1) for r in tiny_runs.values()]
    summary = from_pixels.summarise(runs, from_pixels.preset_values(TINY), 2, {"device": "cpu"})
    json.dumps(summary)
    assert set(summary["methods"]) == set(TINY.methods)
    paths = from_pixels.figures(summary, str(tmp_path))
    assert {os.path.basename(p) for p in paths} == {"learning_curves.png", "expert_labels.png", "paths.png", "camera.png"}
    assert all(os.path.getsize(p) > 0 for p in paths)
    text = from_pixels.section(summary)
    assert "| scripted expert |" in text and "What this run shows" in text
    for method in TINY.methods:
        assert f"| {summary['methods'][method]['label']} |" in text


def test_igrl_reproduce_pixels_writes_its_summary_figures_and_section(tiny_runs, tmp_path, monkeypatch):
    from igrl_edu.reproduce import driver, store

    tasks = driver.tasks_for(("pixels",), 2, "tiny")
    assert {t.method for t in tasks} == set(TINY.methods) and len(tasks) == 2 * len(TINY.methods)
    assert tasks[-1].method in ("bc", "dagger", "dagger_geometric")  # the RL runs start first

    def from_the_fixture(task):  # the tiny runs, not run again
        return {**copy.deepcopy(tiny_runs[task.method]), "seed": task.seed, "experiment": task.experiment}

    monkeypatch.setattr(driver, "run_task", from_the_fixture)
    out = str(tmp_path / "results")
    summaries = driver.reproduce(("pixels",), preset="tiny", seeds=2, out_dir=out, workers=1, log=lambda s: None)
    for name in ("summary.json",) + from_pixels.FIGURES:
        assert os.path.getsize(os.path.join(out, "pixels", name)) > 0
    saved = json.load(open(os.path.join(out, "pixels", "summary.json")))
    assert saved["methods"]["dagger"]["seeds"] == [0, 1] == summaries["pixels"]["methods"]["dagger"]["seeds"]
    report = open(os.path.join(out, "report.md")).read()
    assert "## From pixels" in report and "| scripted expert |" in report
    store.ResultStore(out).clear()  # what the reproduction wrote goes, every figure included
    assert os.listdir(os.path.join(out, "pixels")) == []


def test_an_interrupted_igrl_reproduce_pixels_goes_on_with_the_missing_tasks(tiny_runs, tmp_path, monkeypatch):
    from igrl_edu.reproduce import driver

    started = []

    def stop_at_the_fourth(task):
        started.append(task.key)
        if len(started) == 4:
            raise KeyboardInterrupt  # as Ctrl-C does, in the middle of a task
        return {**copy.deepcopy(tiny_runs[task.method]), "seed": task.seed, "experiment": task.experiment}

    monkeypatch.setattr(driver, "run_task", stop_at_the_fourth)
    n = 2 * len(TINY.methods)
    args = dict(experiments=("pixels",), preset="tiny", seeds=2, out_dir=str(tmp_path / "results"), workers=1)
    with pytest.raises(driver.Interrupted, match=f"interrupted: 3 of {n} tasks are saved"):
        driver.reproduce(**args, log=lambda s: None)
    lines = []
    driver.reproduce(**args, log=lines.append)  # the same settings, read back from run.json: resumed
    assert lines[0].startswith(f"resuming {args['out_dir']}: 3 of {n} tasks") and sum(" done (" in s for s in lines) == n - 3
    assert len(set(started)) == n  # every task ran once, but the interrupted one, which ran again
    saved = json.load(open(os.path.join(args["out_dir"], "pixels", "summary.json")))
    assert saved["methods"]["ppo"]["seeds"] == [0, 1]


def test_dagger_curve_says_who_drove_and_how_much_the_expert_corrected(tiny_runs):
    curve = tiny_runs["dagger"]["curve"]
    assert curve[0]["expert_share"] is None and curve[0]["label_gap"] is None  # round 0: the given expert frames
    for point in curve[1:]:  # beta = 0: the learner drove every step, the expert only labelled
        assert point["expert_share"] == 0.0 and point["label_gap"] > 0.0
    per_round = TINY.dagger.steps_per_round
    assert [p["expert_labels"] for p in curve] == [TINY.demos.pairs + i * per_round for i in range(len(curve))]
