"""VectorCameraFrames on the native vector env gives what SyncVectorEnv of CameraFrames-wrapped single envs gives."""
import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import igrl_edu  # noqa: F401
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.vector_frames import VectorCameraFrames
from igrl_edu.envs.wrappers import CameraFrames
from tests.envs.test_car_world_vector import assert_same, native, random_actions

KWARGS = {"observation": "camera", "reward": "lane", "image_shape": (3, 12, 24), "max_episode_steps": 26}


def pair(n, k, **kwargs):
    kwargs = {**KWARGS, **kwargs}
    ours = VectorCameraFrames(native(n, **kwargs), k)
    ref = SyncVectorEnv([lambda: CameraFrames(gym.make(CAR_WORLD_ID, **kwargs), k) for _ in range(n)],
                        autoreset_mode=AutoresetMode.SAME_STEP)
    return ours, ref


@pytest.mark.parametrize("k", [1, 2, 3])
def test_stacks_equal_camera_frames_in_sync_vector_env(k):
    ours, ref = pair(4, k)
    assert ours.single_observation_space == ref.single_observation_space
    assert ours.observation_space == ref.observation_space
    assert_same(ours.reset(seed=1), ref.reset(seed=1), "reset")
    ended = 0
    for t, a in enumerate(random_actions(45, 4)):
        want = ref.step(a)
        assert_same(ours.step(a), want, f"step {t}")  # final_obs: the finished episode's stack
        ended += int((want[2] | want[3]).sum())
    assert ended > 0
    mask = np.array([False, True, True, False])
    assert_same(ours.reset(options={"reset_mask": mask.copy()}), ref.reset(options={"reset_mask": mask.copy()}),
                "masked reset")
    for t, a in enumerate(random_actions(5, 4, seed=1)):
        assert_same(ours.step(a), ref.step(a), f"step {t} after the masked reset")


def test_snapshots_hold_the_stacks():
    ours, _ = pair(3, 2)
    actions = random_actions(40, 3, seed=4)
    ours.reset(seed=0)
    for a in actions[:15]:
        ours.step(a)
    world = json.loads(json.dumps(ours.unwrapped.get_state()))  # the cars, and beside them the stacks
    stacks = ours.get_state()
    assert set(stacks) == {"frames"} and stacks["frames"].shape == ours.observation_space.shape
    later = [ours.step(a) for a in actions[15:]]
    again, _ = pair(3, 2)
    again.reset(seed=5)
    again.unwrapped.set_state(world)
    again.set_state(stacks)
    for t, (a, want) in enumerate(zip(actions[15:], later)):
        assert_same(again.step(a), want, f"restored, step {t}")


def test_camera_frames_snapshot_their_stack():
    kwargs = {**KWARGS, "max_episode_steps": 200}
    env = CameraFrames(gym.make(CAR_WORLD_ID, **kwargs), 3)
    assert env.get_state() == {"frames": None}  # before the first reset
    env.reset(seed=2)
    a = np.array([0.2, 0.0, 0.7], dtype=np.float32)
    for _ in range(4):
        env.step(a)
    world, stack = env.unwrapped.get_state(), env.get_state()
    want = [env.step(a) for _ in range(3)]
    again = CameraFrames(gym.make(CAR_WORLD_ID, **kwargs), 3)
    again.reset(seed=0)
    again.unwrapped.set_state(world)
    again.set_state(stack)
    for t, w in enumerate(want):
        np.testing.assert_array_equal(again.step(a)[0], w[0], err_msg=f"step {t}")
    with pytest.raises(ValueError, match="shape"):
        again.set_state({"frames": np.zeros((3, 2, 2))})


def test_bad_input():
    with pytest.raises(ValueError, match="stacks images"):
        VectorCameraFrames(native(2, observation="lane"))
    with pytest.raises(ValueError, match="k >= 1"):
        VectorCameraFrames(native(2, **KWARGS), 0)
    with pytest.raises(ValueError, match="SAME_STEP"):
        VectorCameraFrames(gym.make_vec(CAR_WORLD_ID, 2, vectorization_mode="sync", **KWARGS))
    ours, _ = pair(2, 2)
    ours.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        ours.set_state({"frames": [[0.0]]})
    with pytest.raises(ValueError, match="'frames'"):
        ours.set_state(ours.unwrapped.get_state())
