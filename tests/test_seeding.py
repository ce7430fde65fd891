"""Two seeds share no random stream; one seed's streams are the same for every method (paired).

The streams come from ``igrl_edu.seeding``; here every reset seed that the trainers and the
experiments hand to an environment is caught (``Runner.reset`` is the one place they go through)
for seeds 0..9, and no value may appear under two seeds: no demonstration episode, no training
env's start, no evaluation start.
"""
import dataclasses
import itertools

import numpy as np
import pytest

import igrl_edu  # noqa: F401
from igrl_edu import seeding
from igrl_edu.algorithms import dagger, ppo
from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.imitation import ImitationConfig
from igrl_edu.algorithms.runner import Runner
from igrl_edu.envs import CAR_WORLD_ID, FAKE_CARLA_ID
from igrl_edu.envs.experts import lane_experts
from igrl_edu.experiments import driving, lane_comparison, lane_task, paper_car_world, paper_fake_carla
from igrl_edu.experiments import from_pixels
from igrl_edu.experiments.from_pixels import runs as pixel_runs

SEEDS = range(10)


@pytest.fixture
def resets(monkeypatch):
    """Every seed passed to ``Runner.reset`` while the test runs, as a list of ints per call."""
    calls = []
    original = Runner.reset

    def spy(self, seed=None, options=None):
        if seed is not None:
            calls.append([int(seed)] if isinstance(seed, (int, np.integer)) else [int(s) for s in seed])
        return original(self, seed=seed, options=options)

    monkeypatch.setattr(Runner, "reset", spy)
    return calls


def assert_disjoint(per_seed: dict, what: str) -> None:
    for a, b in itertools.combinations(per_seed, 2):
        shared = set(per_seed[a]) & set(per_seed[b])
        assert not shared, f"seeds {a} and {b} share {what} {sorted(shared)[:3]}"


def test_streams_of_seeds_0_to_9_are_disjoint_and_named():
    for stream in seeding.STREAMS:
        assert_disjoint({s: seeding.reset_seeds(s, stream, 16) for s in SEEDS}, f"{stream} seeds")
    every = [v for s in SEEDS for stream in seeding.STREAMS for v in seeding.reset_seeds(s, stream, 16)]
    assert len(set(every)) == len(every)  # no value twice, across streams either
    assert all(0 <= v < 2**63 for v in every)
    assert seeding.reset_seeds(3, "evaluation", 2) == seeding.reset_seeds(3, "evaluation", 5)[:2]  # prefixes agree
    assert seeding.reset_seeds(3, "env_resets", 4, 1) != seeding.reset_seeds(3, "env_resets", 4, 2)  # per round
    assert 0 <= seeding.nested_seed(3, "refits", 1) < 2**32
    with pytest.raises(ValueError, match="unknown random stream"):
        seeding.sequence(0, "noise")
    with pytest.raises(ValueError, match="integer >= 0"):
        seeding.sequence(-1, "torch")


def test_no_demonstration_episode_is_shared_between_seeds(resets):
    episodes, first_obs = {}, {}
    for s in SEEDS:
        resets.clear()
        demos = lane_task.expert_demonstrations(3, (0, 6), seed=s, steps_per_episode=5)
        episodes[s] = [v for call in resets for v in call]
        first_obs[s] = [tuple(demos.obs[5 * i].tolist()) for i in range(3)]  # each episode's first state
        assert len(episodes[s]) == 3
    assert_disjoint(episodes, "demonstration episodes (reset seeds)")
    assert_disjoint(first_obs, "demonstration episodes (first states)")
    # nested within a seed: its first two episodes are those of a two-episode set
    resets.clear()
    lane_task.expert_demonstrations(2, (0, 6), seed=4, steps_per_episode=5)
    assert [v for call in resets for v in call] == episodes[4][:2]


def test_no_training_env_start_is_shared_between_seeds(resets):
    net = NetworkConfig(arch="mlp", hidden=(8,))
    kwargs = {"image_shape": (1, 4, 5), "max_episode_steps": 50}
    starts = {}
    for s in SEEDS:
        resets.clear()
        ppo.train(FAKE_CARLA_ID, ppo.PPOConfig(epochs=1, steps_per_epoch=40, num_envs=8, minibatch_size=40,
                                               update_epochs=1, seed=s, network=net), env_kwargs=kwargs, quiet=True)
        starts[s] = [v for call in resets for v in call]
        assert len(starts[s]) == 8  # one start per env, all different
    assert_disjoint(starts, "training env starts")
    assert all(len(set(v)) == 8 for v in starts.values())


def test_no_dagger_round_start_is_shared_between_seeds(resets):
    config = dict(rounds=2, steps_per_round=8, num_envs=2, imitation=ImitationConfig(epochs=1, network=NetworkConfig(hidden=(8,))))
    starts, refits = {}, {}
    for s in SEEDS[:5]:
        resets.clear()
        dagger.train(CAR_WORLD_ID, lane_experts(2), dagger.DAggerConfig(**config, seed=s),
                     env_kwargs=lane_task.LANE_ENV_KWARGS, quiet=True)
        starts[s] = [v for call in resets for v in call]
        refits[s] = [seeding.nested_seed(s, "refits", i) for i in range(3)]
        assert len(set(starts[s])) == 6  # 3 rounds x 2 cars, no start twice within the seed either
    assert_disjoint(starts, "DAgger starts")
    assert_disjoint(refits, "DAgger re-fit seeds")


def test_evaluation_starts_differ_across_seeds_and_not_across_methods(monkeypatch):
    lane = {s: driving.evaluation_starts(s)[1] for s in SEEDS}
    assert_disjoint(lane, "lane evaluation starts")
    pixels = {s: pixel_runs.starts(from_pixels.PRESETS["quick"], s)[1] for s in SEEDS}
    assert_disjoint(pixels, "pixel evaluation starts")
    fake_carla = {s: [seeding.stream_seed(s, "evaluation")] for s in SEEDS}
    assert_disjoint(fake_carla, "Fake CARLA evaluation episodes")
    # every evaluation of a seed's methods drives that seed's starts: record what the pixel runs drive
    driven = []
    original = pixel_runs.drive_many

    def spy(controller, spawns, seeds, *args, **kwargs):
        driven.append((tuple(spawns), tuple(seeds)))
        return original(controller, spawns, seeds, *args, **kwargs)

    monkeypatch.setattr(pixel_runs, "drive_many", spy)
    tiny = from_pixels.PRESETS["tiny"]
    for method in ("bc", "ppo"):
        pixel_runs.run_method(method, 3, tiny)
    expected = tuple(pixel_runs.starts(tiny, 3)[0]), tuple(pixel_runs.starts(tiny, 3)[1])
    assert driven and set(driven) == {expected}


def test_the_lane_comparison_scores_every_method_of_a_seed_on_the_same_starts(monkeypatch):
    seen = []
    original = lane_comparison.evaluate_starts

    def spy(controller, spawns, seeds, *args, **kwargs):
        seen.append(tuple(seeds))
        return original(controller, spawns, seeds, *args, **kwargs)

    monkeypatch.setattr(lane_comparison, "evaluate_starts", spy)
    net = NetworkConfig(hidden=(8,))
    rl = dict(steps_per_epoch=40, num_envs=2, minibatch_size=40, update_epochs=1, network=net)
    preset = lane_comparison.LanePreset(
        name="tiny", seeds=(0, 1), demos=lane_task.DemoSpec(1, (0,)), imitation=ImitationConfig(epochs=1, network=net),
        ppo=ppo.PPOConfig(epochs=2, **rl), rri=lane_comparison.RRIConfig(ppo=ppo.PPOConfig(epochs=1, **rl),
                                                                          value_warmup_epochs=1),
        freeze=("body.net.0",), eval_spawn_indices=(0, 6), eval_max_steps=10)
    lane_comparison.compare_methods(preset, quiet=True)
    per_seed = {s: {seen_seeds for seen_seeds in seen if seen_seeds == tuple(driving.evaluation_starts(s, (0, 6))[1])}
                for s in (0, 1)}
    assert len(seen) == 2 * (1 + len(lane_comparison.METHODS))  # the expert and every method, per seed
    assert all(len(v) == 1 for v in per_seed.values()) and set(seen) == per_seed[0] | per_seed[1]


def test_the_paper_experiments_evaluate_on_the_seeds_own_episode(resets):
    preset = paper_car_world.PRESETS["tiny"]
    starts = {}
    for s in (0, 1):
        resets.clear()
        paper_car_world.run_method("ppo", s, preset)
        starts[s] = [v for call in resets for v in call]
        assert seeding.stream_seed(s, "evaluation") in starts[s]
    assert_disjoint(starts, "car-world starts")
    fake = dataclasses.replace(paper_fake_carla.PRESETS["tiny"])
    for s in (0, 1):
        resets.clear()
        paper_fake_carla.run_method("bc", s, fake)
        assert seeding.stream_seed(s, "evaluation") in [v for call in resets for v in call]
