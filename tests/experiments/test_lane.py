"""The lane experiments: demonstrations, driving, scoring, and a tiny comparison end to end."""
import dataclasses

import numpy as np
import pytest
import torch

import igrl_edu  # noqa: F401
from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.imitation import ImitationConfig
from igrl_edu.algorithms.ppo import PPOConfig
from igrl_edu.algorithms.rri import RRIConfig
from igrl_edu.envs import CAR_WORLD_MAX_STEPS
from igrl_edu.envs.experts import LaneExpert
from igrl_edu.envs.observations import LANE_OBS_NAMES
from igrl_edu.experiments import driving, lane_comparison, lane_task
from igrl_edu.experiments.stats import mean_ci

#: A fast clone: one 200-step expert episode from spawn 0, a small network, few epochs.
FAST_IL = ImitationConfig(epochs=15, seed=0, network=NetworkConfig(hidden=(32, 32)))
#: Spawn points far from spawn 0's stretch of road (the chicane and the bend after it).
UNSEEN = (6, 8)


@pytest.fixture(scope="module")
def narrow_clone():
    demos = lane_task.expert_demonstrations(1, spawn_points=(0,), seed=0)
    return lane_task.clone(demos, FAST_IL)


def test_expert_demonstrations_shapes_and_spawn_cycle():
    demos = lane_task.expert_demonstrations(2, spawn_points=(0, 2), seed=0, steps_per_episode=30)
    assert len(demos) == 60
    assert demos.obs.shape == (60, len(LANE_OBS_NAMES)) and demos.act.shape == (60, 3)
    assert demos.obs.dtype == torch.float32
    # Episodes start on the centreline at spawn 0 (a straight), then 2 (in the 40 m left bend).
    assert abs(demos.obs[0, 0]) < 1e-3 and abs(demos.obs[30, 0]) < 1e-3
    assert demos.obs[0, 5:].abs().max() == 0 and demos.obs[30, 5:].min() == pytest.approx(1 / 40, rel=0.05)
    low, high = demos.action_space.low, demos.action_space.high
    assert np.all(demos.act.numpy() >= low) and np.all(demos.act.numpy() <= high)


def test_demonstrations_are_deterministic_and_noise_changes_states_not_labels():
    a = lane_task.expert_demonstrations(1, (0,), seed=3, steps_per_episode=40)
    b = lane_task.expert_demonstrations(1, (0,), seed=3, steps_per_episode=40)
    noisy = lane_task.expert_demonstrations(1, (0,), seed=3, exec_noise_std=0.3, steps_per_episode=40)
    assert torch.equal(a.obs, b.obs) and torch.equal(a.act, b.act)
    assert torch.equal(a.obs[0], noisy.obs[0]) and not torch.equal(a.obs[-1], noisy.obs[-1])


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="n_episodes"):
        lane_task.expert_demonstrations(0)
    with pytest.raises(TypeError, match="controller"):
        driving.drive(None, 42)
    with pytest.raises(ValueError, match="methods"):
        lane_comparison.compare_methods(methods=("dagger",))
    with pytest.raises(ValueError, match="budget"):
        dataclasses.replace(lane_comparison.QUICK, ppo=dataclasses.replace(lane_comparison.QUICK.ppo, epochs=5))


def test_drive_returns_a_consistent_trajectory():
    traj = driving.drive(None, LaneExpert(), spawn_index=3, seed=1, max_steps=50, record_frames=True)
    assert traj.steps == 50 and traj.horizon == 50
    assert traj.xy.shape == (51, 2) and traj.actions.shape == (50, 3)
    for arr in (traj.offsets, traj.rewards, traj.on_road, traj.distance, traj.speeds):
        assert arr.shape == (50,)
    assert traj.stayed_on_road and not traj.left_road and traj.on_road.all()
    assert traj.final_distance == traj.distance[-1] > 0
    assert traj.reward_per_step == pytest.approx(traj.rewards.sum() / 50)
    assert len(traj.frames) == 51 and traj.frames[0].shape == (300, 300, 3)
    # the start is the spawn point
    from igrl_edu.envs.road import default_road

    assert np.allclose(traj.xy[0], default_road().spawn_points[3][:2])


def test_drive_stops_when_the_car_leaves_the_road():
    full_right = lambda obs, env: np.array([1.0, 0.0, 0.6], dtype=np.float32)  # noqa: E731
    traj = driving.drive(None, full_right, spawn_index=0, seed=0)
    assert traj.left_road and not traj.stayed_on_road and traj.steps < CAR_WORLD_MAX_STEPS
    assert not traj.on_road[-1] and traj.on_road[:-1].all()
    assert abs(traj.offsets[-1]) > 3.5
    # return / horizon: the steps after leaving the road count as 0
    assert traj.reward_per_step < traj.rewards.mean()


def test_expert_succeeds_from_every_spawn_point():
    scores = driving.evaluate_lane_policy(LaneExpert(), lane_task.ALL_SPAWNS, seeds=(0,))
    assert scores.success_rate == 1.0 and scores.on_road_rate == 1.0
    assert scores.route_completion == 1.0 and np.array_equal(scores.route, scores.distance)  # its own route
    assert scores.steps.tolist() == [CAR_WORLD_MAX_STEPS] * len(lane_task.ALL_SPAWNS)
    assert scores.mean_distance > 0.9 * 8.0 * 20.0  # ~ target speed for 20 s
    assert scores.reward_per_step > 0.95
    assert scores.spawn_indices.tolist() == list(lane_task.ALL_SPAWNS)


def test_evaluation_metrics_match_the_episodes(narrow_clone):
    scores = driving.evaluate_lane_policy(narrow_clone, spawn_indices=(0, 6), seeds=(0, 1), max_steps=60)
    assert scores.spawn_indices.tolist() == [0, 6, 0, 6] and scores.seeds.tolist() == [0, 0, 1, 1]
    assert scores.success_rate == pytest.approx(scores.success.mean())
    assert scores.route_completion == pytest.approx(np.minimum(1, scores.distance / scores.route).mean())
    assert np.array_equal(scores.success, scores.on_road & (scores.completion >= driving.SUCCESS_COMPLETION))
    assert scores.mean_distance == pytest.approx(scores.distance.mean())
    assert scores.reward_per_step == pytest.approx(scores.returns.mean() / 60)
    sub = scores.subset([6])
    assert sub.spawn_indices.tolist() == [6, 6]
    assert set(scores.as_dict()) == set(driving.METRICS)


def test_narrow_clone_is_worse_than_the_expert_on_unseen_spawn_points(narrow_clone):
    expert = driving.evaluate_lane_policy(LaneExpert(), UNSEEN)
    cloned = driving.evaluate_lane_policy(narrow_clone, UNSEEN)
    assert expert.success_rate == 1.0
    assert cloned.success_rate < expert.success_rate
    assert cloned.mean_distance < expert.mean_distance
    assert cloned.reward_per_step < expert.reward_per_step


def tiny_preset():
    net = NetworkConfig(hidden=(16, 16))
    rl = dict(steps_per_epoch=200, num_envs=2, minibatch_size=100, update_epochs=2, network=net)
    return lane_comparison.LanePreset(
        name="tiny",
        seeds=(0, 1),
        demos=lane_task.DemoSpec(n_episodes=1, spawn_points=(0,)),
        imitation=ImitationConfig(epochs=3, network=net),
        ppo=PPOConfig(epochs=3, **rl),
        rri=RRIConfig(ppo=PPOConfig(epochs=2, **rl), value_warmup_epochs=1, init_log_std=-1.5),
        freeze=("body.net.0",),
        eval_spawn_indices=(0, 6),
        eval_max_steps=40,
    )


def test_tiny_comparison_end_to_end():
    preset = tiny_preset()
    result = lane_comparison.compare_methods(preset, quiet=True)
    assert result.methods == lane_comparison.METHODS
    for method in lane_comparison.METHODS:
        assert len(result.evaluations[method]) == 2 and len(result.policies[method]) == 2
        assert result.values(method, "success_rate").shape == (2,)
        mean, half = result.summary(method, "mean_distance")
        assert mean == pytest.approx(mean_ci(result.values(method, "mean_distance"))[0])
        assert np.isfinite(half)
    rows = result.table()
    assert [r["method"] for r in rows] == ["expert", *lane_comparison.METHODS]
    assert [r["env_steps"] for r in rows] == [0, 0, 600, 600, 600]
    for row in rows:
        assert set(row) == {"method", "env_steps", *lane_comparison.TABLE_METRICS}
        assert 0.0 <= row["success_rate"][0] <= 1.0 and 0.0 <= row["route_completion"][0] <= 1.0
    text = result.format_table()
    assert "RRI, frozen layers" in text and "±" in text
    assert result.best("reward_per_step") in lane_comparison.METHODS
    assert isinstance(result.separated("clone", "rri", "mean_distance"), bool)
    steps, curves = result.curves("rri")
    assert steps.tolist() == [200, 400, 600] and curves.shape == (2, 3)  # 1 warm-up epoch of 200, then 2
    steps, curves = result.curves("ppo", "reward_per_step")
    assert steps.tolist() == [200, 400, 600] and curves.shape == (2, 3)
    with pytest.raises(ValueError, match="history"):
        result.curves("clone")
    # the frozen layer of RRI kept its cloned weights; the free run moved it
    rri_free, rri_frozen = result.policies["rri"][0], result.policies["rri_frozen"][0]
    clone = result.policies["clone"][0]
    w = "body.net.0.weight"
    assert torch.equal(rri_frozen.state_dict()[w], clone.state_dict()[w])
    assert not torch.equal(rri_free.state_dict()[w], clone.state_dict()[w])


def test_presets_are_valid_and_name_real_layers():
    for preset in lane_comparison.PRESETS.values():
        assert preset.env_steps("ppo") == preset.env_steps("rri") == preset.env_steps("rri_frozen")
        assert preset.rri.init_log_std is not None
        policy = lane_task.clone(lane_task.expert_demonstrations(1, (0,), steps_per_episode=20), dataclasses.replace(preset.imitation, epochs=1))
        assert set(preset.freeze) <= set(policy.layer_names())


def test_road_helpers():
    # Spawn 0 (s = 14.5 m) over 160 m reaches spawn points 1..4 (every 36.5 m), not 5.
    assert lane_task.spawns_covered((0,), 160.0) == (0, 1, 2, 3, 4)
    assert lane_task.spawns_covered((11,), 40.0) == (0, 11)  # wraps past the start line
    assert lane_task.road_curvature_at(0, 0.0) == 0.0  # a straight
    assert lane_task.road_curvature_at(2, 0.0) == pytest.approx(1 / 40)  # in the 40 m left bend
    # From spawn 6 the chicane starts with a 15 m left bend, then a 15 m right bend.
    assert lane_task.road_curvature_at(6, 55.0) == pytest.approx(1 / 15)
    assert lane_task.road_curvature_at(6, 80.0) == pytest.approx(-1 / 15)


def test_frames_keep_the_task_they_were_asked_for():
    # empty env kwargs mean CarWorld's defaults (eq. 8, state observation), not the lane task
    traj = driving.drive({}, lambda obs, env: np.array([0.0, 0.0, 0.25], dtype=np.float32), max_steps=5, record_frames=True)
    assert traj.rewards == pytest.approx(np.ones(5))  # r(a*) = 1 under eq. (8); the lane reward would differ


# --------------------------------------------------------------------------- route completion
PARK = lambda obs, env: np.array([0.0, 1.0, 0.0], dtype=np.float32)  # noqa: E731  full brake, no throttle


def test_a_parked_car_completes_about_nothing_and_does_not_succeed():
    scores = driving.evaluate_lane_policy(PARK, lane_task.ALL_SPAWNS, seeds=(0,))
    assert scores.on_road_rate == 1.0  # it never leaves the road: the old "success"
    assert scores.route_completion < 0.02 and scores.completion.max() < 0.05
    assert scores.success_rate == 0.0
    assert np.isnan(scores.mean_abs_offset)  # no moving episode: no offset to rank it by


def test_a_car_that_drives_the_experts_route_completes_it():
    starts = driving.evaluation_starts(7, (0, 3, 6, 9))
    expert = driving.evaluate_starts(LaneExpert(), *starts)
    assert expert.route_completion == 1.0 and expert.success_rate == 1.0
    assert expert.completion.tolist() == [1.0] * 4
    # a faster driver gets further than the expert's route: completion is capped at 1
    fast = driving.evaluate_starts(LaneExpert(target_speed=9.0), *starts)
    assert (fast.distance > fast.route).all() and fast.route_completion == 1.0 and fast.success_rate == 1.0


def test_completion_is_measured_against_the_expert_from_the_same_start():
    spawns, seeds = driving.evaluation_starts(3, (0, 6))
    scores = driving.evaluate_starts(PARK, spawns, seeds, max_steps=40)
    assert np.array_equal(scores.route, driving.expert_routes(spawns, seeds, 40))
    again = driving.expert_routes(spawns, [seeds[1], seeds[0]], 40)  # another reset seed: another initial speed
    assert not np.array_equal(again, scores.route)


def test_a_slow_car_on_the_road_stays_on_the_road_without_succeeding():
    crawl = lambda obs, env: np.array([0.0, 0.0, 0.05], dtype=np.float32)  # noqa: E731
    scores = driving.evaluate_lane_policy(crawl, (0,), seeds=(0,), max_steps=60)
    assert scores.on_road_rate == 1.0 and 0 < scores.route_completion < driving.SUCCESS_COMPLETION
    assert scores.success_rate == 0.0


def test_the_offset_is_averaged_over_moving_episodes_only():
    scores = driving.evaluate_lane_policy(LaneExpert(), (0, 6), seeds=(0,), max_steps=40)
    parked = driving.evaluate_lane_policy(PARK, (0, 6), seeds=(0,), max_steps=40)
    assert np.isfinite(scores.mean_abs_offset) and np.isnan(parked.mean_abs_offset)
    both = driving.LaneEvaluation._summarise(
        np.r_[scores.spawn_indices, parked.spawn_indices], np.r_[scores.seeds, parked.seeds],
        np.r_[scores.on_road, parked.on_road], np.r_[scores.distance, parked.distance],
        np.r_[scores.route, parked.route], np.r_[scores.returns, parked.returns], np.r_[scores.steps, parked.steps],
        np.r_[scores.abs_offset, parked.abs_offset], 40)
    assert both.mean_abs_offset == pytest.approx(scores.mean_abs_offset)  # the parked cars' ~0 is not averaged in


def test_evaluation_starts_are_paired_within_a_seed_and_differ_across_seeds():
    a, b = driving.evaluation_starts(0), driving.evaluation_starts(0)
    assert a == b and a[0] == list(lane_task.ALL_SPAWNS) and len(set(a[1])) == len(a[1])
    seen = [set(driving.evaluation_starts(s)[1]) for s in range(10)]
    assert all(not seen[i] & seen[j] for i in range(10) for j in range(i + 1, 10))
    spawns, seeds = driving.evaluation_starts(0, (0, 1), repeats=2)
    assert spawns == [0, 1, 0, 1] and len(set(seeds)) == 4
