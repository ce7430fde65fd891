"""CarWorldVectorEnv gives what N CarWorldEnv's in gymnasium's SyncVectorEnv give, bit for bit.

Every test steps the native vector env and ``SyncVectorEnv(autoreset_mode=SAME_STEP)`` of
``gym.make`` envs side by side, on the same seeds and actions, and compares everything they
return: observations, rewards, terminations, truncations and infos (values, dtypes, shapes, the
``_`` masks, ``final_obs`` and ``final_info``, key order). No tolerance anywhere: the vector env
does each car's arithmetic in the same order as the single env, with Python's ``math`` where
numpy's functions could round differently.
"""
import inspect
import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import igrl_edu  # noqa: F401
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.camera import DashboardCameraConfig
from igrl_edu.envs.car_world_vector import CarWorldVectorEnv
from igrl_edu.envs.experts import LaneExpert
from igrl_edu.envs.wrappers import FrameInInfo, VectorFrameInInfo

SMALL_IMAGE = (3, 12, 24)


def assert_same(a, b, where="step"):
    """Equal values, types, dtypes, shapes and key order, recursively."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), (where, list(a), list(b))
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for x, y in zip(a, b):
            assert_same(x, y, where)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, (where, a, b)
        if a.dtype == object:
            for x, y in zip(a, b):
                assert_same(x, y, where)
        else:
            np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert type(a) is type(b) and (a == b or (a != a and b != b)), (where, a, b)


def native(n, **kwargs):
    return gym.make_vec(CAR_WORLD_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def reference(n, **kwargs):
    return SyncVectorEnv([lambda: gym.make(CAR_WORLD_ID, **kwargs) for _ in range(n)],
                         autoreset_mode=AutoresetMode.SAME_STEP)


def random_actions(steps, n, seed=0):
    """Actions a little outside the box too (the envs clip them), float32 as a policy sends them.

    Each car steers with a bias of its own and brakes little, so that the cars leave the road
    (the lane reward's termination) at different steps.
    """
    rng = np.random.default_rng(seed)
    actions = rng.uniform([-1.3, -0.2, 0.2], [1.3, 0.3, 1.3], size=(steps, n, 3))
    actions[:, :, 0] += np.linspace(-0.8, 0.8, n)
    return actions.astype(np.float32)


def lockstep(ours, ref, actions, seed=0, options=None):
    """Reset both, step both, compare every output; returns (terminations, truncations) seen."""
    assert_same(ours.reset(seed=seed, options=dict(options or {})),
                ref.reset(seed=seed, options=dict(options or {})), "reset")
    terminations = truncations = 0
    for t, a in enumerate(actions):
        got, want = ours.step(a), ref.step(a)
        assert_same(got, want, f"step {t}")
        terminations += int(want[2].sum())
        truncations += int(want[3].sum())
    return terminations, truncations


CASES = [  # (env kwargs, steps): every observation and reward, autoresets of both kinds
    ({"observation": "state", "max_episode_steps": 13}, 30),  # all cars truncate at once
    ({"observation": "lane", "reward": "lane", "max_episode_steps": 30}, 70),  # off the road, staggered
    ({"observation": "image", "reward": "lane", "image_shape": SMALL_IMAGE, "max_episode_steps": 26}, 45),
    ({"observation": "camera", "reward": "lane", "image_shape": SMALL_IMAGE, "max_episode_steps": 26}, 45),
    ({"observation": "camera", "image_shape": (3, 20, 40), "camera_config": DashboardCameraConfig(pitch_deg=10.0),
      "max_episode_steps": 9}, 12),
    ({"observation": "lane", "reward": "lane", "spawn_points": (2, 7), "target_speed": 5.0,
      "max_episode_steps": 25}, 40),
]


@pytest.mark.parametrize("kwargs,steps", CASES)
def test_steps_equal_sync_vector_env_of_single_envs(kwargs, steps):
    ours, ref = native(4, **kwargs), reference(4, **kwargs)
    assert isinstance(ours, CarWorldVectorEnv)
    assert ours.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert ours.observation_space == ref.observation_space and ours.action_space == ref.action_space
    assert ours.single_observation_space == ref.single_observation_space
    terminations, truncations = lockstep(ours, ref, random_actions(steps, 4), seed=3)
    assert truncations > 0  # autoresets after time limits were compared
    if kwargs.get("reward") == "lane":
        assert terminations > 0  # ... and after cars left the road
    assert ours.get_state() == [env.unwrapped.get_state() for env in ref.envs]


def test_the_registered_time_limit_truncates_at_200_steps():
    ours, ref = native(3), reference(3)
    _, truncations = lockstep(ours, ref, random_actions(205, 3, seed=1), seed=0)
    assert truncations == 3


@pytest.mark.parametrize("observation", ["image", "camera"])
def test_default_images(observation):
    lockstep(native(2, observation=observation), reference(2, observation=observation), random_actions(3, 2))


def test_seeds_options_and_partial_resets():
    kwargs = {"observation": "lane", "reward": "lane", "max_episode_steps": 40}
    ours, ref = native(4, **kwargs), reference(4, **kwargs)
    actions = random_actions(30, 4, seed=5)
    lockstep(ours, ref, actions[:10], seed=[5, 9, 2, 11], options={"spawn_index": 4})
    for i, env in enumerate(ref.envs):  # each car's stream is its single env's
        assert ours.np_random_seeds[i] == env.unwrapped.np_random_seed == [5, 9, 2, 11][i]
        assert ours.np_randoms[i].bit_generator.state == env.unwrapped.np_random.bit_generator.state
    mask = np.array([True, False, True, False])
    assert_same(ours.reset(options={"reset_mask": mask.copy()}), ref.reset(options={"reset_mask": mask.copy()}),
                "masked reset")
    for t, a in enumerate(actions[10:]):
        assert_same(ours.step(a), ref.step(a), f"step {t} after the masked reset")
    lockstep(ours, ref, actions[:5], seed=None)  # unseeded: every car goes on with its own stream
    assert ours.get_state() == [env.unwrapped.get_state() for env in ref.envs]


def test_seed_int_gives_car_i_seed_plus_i():
    ours = native(3, observation="lane")
    ours.reset(seed=10)
    assert ours.np_random_seeds == [10, 11, 12]
    single = gym.make(CAR_WORLD_ID, observation="lane")
    single.reset(seed=12)
    assert single.unwrapped.np_random.bit_generator.state == ours.np_randoms[2].bit_generator.state


def test_spawn_index_per_car():
    ours = native(3, observation="lane")
    _, info = ours.reset(seed=0, options={"spawn_index": [4, 0, 11]})
    assert info["spawn_index"].tolist() == [4, 0, 11]
    for i, k in enumerate([4, 0, 11]):
        single = gym.make(CAR_WORLD_ID, observation="lane")
        obs, single_info = single.reset(seed=i, options={"spawn_index": k})
        assert single_info["position"] == info["position"][i]


@pytest.mark.parametrize("kwargs", [{"observation": "lane", "reward": "lane"},
                                    {"observation": "camera", "reward": "lane", "image_shape": SMALL_IMAGE}])
def test_snapshots_round_trip_and_cross_with_single_envs(kwargs):
    kwargs = {**kwargs, "max_episode_steps": 25}
    ours, ref = native(3, **kwargs), reference(3, **kwargs)
    actions = random_actions(50, 3, seed=2)
    lockstep(ours, ref, actions[:20], seed=8)
    snapshot = json.loads(json.dumps(ours.get_state()))  # plain Python values
    assert snapshot == [env.unwrapped.get_state() for env in ref.envs]
    later = [ours.step(a) for a in actions[20:]]

    again = native(3, **kwargs)
    again.set_state(snapshot)  # continues as the original did, bit for bit
    for t, (a, want) in enumerate(zip(actions[20:], later)):
        assert_same(again.step(a), want, f"restored, step {t}")

    crossed = native(3, **kwargs)  # single envs' snapshots, one per car
    crossed.set_state([env.unwrapped.get_state() for env in ref.envs])
    for t, a in enumerate(actions[20:]):
        assert_same(crossed.step(a), ref.step(a), f"from single envs' snapshots, step {t}")


def test_spawn_points_per_car_equal_single_envs_with_one_spawn_point_each():
    starts = [3, 0, 9]
    kwargs = {"observation": "lane", "reward": "lane", "max_episode_steps": 30}
    ours = native(3, spawn_points=[(k,) for k in starts], **kwargs)
    ref = SyncVectorEnv([lambda k=k: gym.make(CAR_WORLD_ID, spawn_points=(k,), **kwargs) for k in starts],
                        autoreset_mode=AutoresetMode.SAME_STEP)
    assert ours.spawn_choices == [(3,), (0,), (9,)]
    terminations, truncations = lockstep(ours, ref, random_actions(70, 3, seed=7), seed=[4, 5, 6])
    assert terminations > 0 and truncations > 0  # every reset restarted at the car's own spawn point
    with pytest.raises(ValueError, match="one set per car"):
        CarWorldVectorEnv(num_envs=2, spawn_points=[(0,), (1,), (2,)])
    with pytest.raises(ValueError, match="spawn_points"):
        CarWorldVectorEnv(num_envs=2, spawn_points=[(0,), (12,)])


def test_each_car_shows_what_its_single_env_shows():
    kwargs = {"observation": "lane", "reward": "lane", "max_episode_steps": 30}
    ours, ref = native(3, **kwargs), reference(3, **kwargs)
    ours.reset(seed=2)
    ref.reset(seed=2)
    experts = [LaneExpert() for _ in range(3)], [LaneExpert() for _ in range(3)]
    noise = np.random.default_rng(0).normal(0.0, 0.4, size=(60, 3, 3)).astype(np.float32)
    for t in range(60):
        views, singles = ours.cars, [env.unwrapped for env in ref.envs]
        for view, single in zip(views, singles):
            assert view.unwrapped is view
            for name in ("road_index", "episode_steps", "distance", "spawn_index", "target_speed"):
                assert getattr(view, name) == getattr(single, name), (t, name)
            for name in ("position", "yaw", "velocity", "speed", "forward_velocity", "lateral_velocity", "yaw_rate",
                         "time", "steer", "wheel_angle"):
                assert getattr(view.car, name) == getattr(single.car, name), (t, name)
            assert view.car.body.angle == single.car.body.angle and view.car.corners() == single.car.corners()
            assert view.get_state() == single.get_state()
        got = np.stack([e.act(v) for e, v in zip(experts[0], views)])
        want = np.stack([e.act(s) for e, s in zip(experts[1], singles)])
        np.testing.assert_array_equal(got, want, err_msg=f"the expert's action at step {t}")
        assert_same(ours.step(got + noise[t]), ref.step(want + noise[t]), f"step {t}")  # noise: off the road too


def test_one_car_is_restored_alone():
    kwargs = {"observation": "camera", "reward": "lane", "image_shape": SMALL_IMAGE, "max_episode_steps": 25}
    ours, ref = native(3, **kwargs), reference(3, **kwargs)
    actions = random_actions(30, 3, seed=3)
    lockstep(ours, ref, actions[:8], seed=1)
    snapshot, elapsed = ref.envs[0].unwrapped.get_state(), ref.envs[0]._elapsed_steps  # the time limit's own count
    for a in actions[8:14]:
        ours.step(a)
        ref.step(a)
    ours.cars[2].set_state(snapshot)  # car 2 goes back to car 0's state of six steps ago
    ref.envs[2].unwrapped.set_state(snapshot)
    ref.envs[2]._elapsed_steps = elapsed
    assert ours.get_state() == [env.unwrapped.get_state() for env in ref.envs]
    for t, a in enumerate(actions[14:]):
        assert_same(ours.step(a), ref.step(a), f"step {t} after restoring car 2")
    with pytest.raises(ValueError, match="car must be an index"):
        ours.set_car_state(3, snapshot)


def test_frames_in_info_equal_frame_in_info_of_single_envs():
    kwargs = {"observation": "lane", "reward": "lane", "render_mode": "rgb_array", "max_episode_steps": 12}
    ours = VectorFrameInInfo(native(3, **kwargs))
    ref = SyncVectorEnv([lambda: FrameInInfo(gym.make(CAR_WORLD_ID, **kwargs)) for _ in range(3)],
                        autoreset_mode=AutoresetMode.SAME_STEP)
    got, want = ours.reset(seed=0), ref.reset(seed=0)
    for key in ("frame", "_frame"):
        assert_same(got[1][key], want[1][key], key)
    ended = 0
    for t, a in enumerate(random_actions(30, 3, seed=2)):
        got, want = ours.step(a), ref.step(a)
        for key in ("frame", "_frame"):
            assert_same(got[4][key], want[4][key], f"step {t}: {key}")
        if "final_info" in want[4]:
            ended += 1
            for key in ("frame", "_frame"):
                assert_same(got[4]["final_info"][key], want[4]["final_info"][key], f"step {t}: final {key}")
    assert ended > 0
    with pytest.raises(ValueError, match="rgb_array"):
        VectorFrameInInfo(native(2))


def test_render_gives_one_frame_per_car():
    ours = native(2, render_mode="rgb_array")
    single = gym.make(CAR_WORLD_ID, render_mode="rgb_array")
    ours.reset(seed=4)
    single.reset(seed=5)
    frames = ours.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8
    assert np.array_equal(frames[1], single.render())
    assert native(2).render() is None


# ---------------------------------------------------------------- bad input
@pytest.fixture
def started():
    env = native(3, observation="lane")
    env.reset(seed=0)
    return env


@pytest.mark.parametrize("actions, message", [
    (np.zeros((3, 2)), r"shape \(3, 3\)"),
    (np.zeros(3), r"shape \(3, 3\)"),
    ([[0.0, 0.0, 0.0]] * 2, r"shape \(3, 3\)"),
    (np.array([[0, 0, 0], [0, np.nan, 0], [0, 0, 0]]), r"finite.*cars \[1\]"),
    (np.array([[np.inf, 0, 0], [0, 0, 0], [0, 0, -np.inf]]), r"finite.*cars \[0, 2\]"),
    ("fast", "3 numbers"),
])
def test_bad_actions_name_what_was_expected(started, actions, message):
    with pytest.raises(ValueError, match=message):
        started.step(actions)


def test_step_before_reset():
    with pytest.raises(RuntimeError, match="reset"):
        native(2).step(np.zeros((2, 3)))


@pytest.mark.parametrize("kwargs, message", [
    ({"num_envs": 0}, "num_envs"),
    ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps"),
    ({"num_envs": 2, "render_mode": "human"}, "rgb_array"),
    ({"num_envs": 2, "observation": "lidar"}, "observation"),
    ({"num_envs": 2, "spawn_points": [12]}, "spawn_points"),
    ({"num_envs": 2, "image_shape": (3, 8, 8)}, "image_shape"),
])
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CarWorldVectorEnv(**kwargs)


@pytest.mark.parametrize("call, message", [
    (lambda e: e.reset(seed=[1, 2]), "length must match num_envs=3"),
    (lambda e: e.reset(options={"spawn": 1}), "spawn_index"),
    (lambda e: e.reset(options={"spawn_index": 12}), r"0\.\.11"),
    (lambda e: e.reset(options={"spawn_index": [1, 2]}), "list of 3"),
    (lambda e: e.reset(options={"reset_mask": np.zeros(3, bool)}), "at least one True"),
    (lambda e: e.set_state(e.get_state()[:2]), "list of 3"),
    (lambda e: e.set_state([{"env": "other"}] * 3), "get_state"),
])
def test_bad_resets_and_snapshots(started, call, message):
    with pytest.raises(ValueError, match=message):
        call(started)


def test_docstring_sections_and_arguments():
    doc = CarWorldVectorEnv.__doc__
    for section in ("Description", "Action Space", "Observation Space", "Rewards", "Starting State",
                    "Episode End", "Arguments", "Version History"):
        assert f"## {section}" in doc
    for name in inspect.signature(CarWorldVectorEnv).parameters:
        assert f"``{name}``" in doc, name
