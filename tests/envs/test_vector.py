"""SameStepSyncVectorEnv gives what gymnasium's SyncVectorEnv gives, step by step."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import igrl_edu  # noqa: F401
from igrl_edu.envs.vector import SameStepSyncVectorEnv

CASES = [
    ("igrl_edu/CarWorld-v0", {"max_episode_steps": 7}),  # time limits; cars leave the road (terminated)
    ("igrl_edu/CarWorld-v0", {"observation": "lane", "reward": "lane", "max_episode_steps": 9}),
    ("igrl_edu/FakeCarla-v0", {"image_shape": (3, 4, 5), "max_episode_steps": 5}),  # nested info dicts
    ("Pendulum-v1", {"max_episode_steps": 6}),  # empty infos
]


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


@pytest.mark.parametrize("env_id,kwargs", CASES)
def test_steps_equal_gymnasiums_sync_vector_env(env_id, kwargs):
    def fns():
        return [lambda: gym.make(env_id, **kwargs) for _ in range(3)]

    ours = SameStepSyncVectorEnv(fns())
    ref = SyncVectorEnv(fns(), autoreset_mode=AutoresetMode.SAME_STEP)
    assert ours.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert_same(ours.reset(seed=4), ref.reset(seed=4), "reset")
    rng = np.random.default_rng(0)
    space = ref.single_action_space
    ended = 0
    for t in range(25):
        act = rng.uniform(space.low, space.high, size=(3, *space.shape)).astype(space.dtype)
        got, want = ours.step(act), ref.step(act)
        assert_same(got, want, f"step {t}")
        ended += int((want[2] | want[3]).sum())
    assert ended > 0  # steps where episodes end were compared too
    ours.close()
    ref.close()


def test_the_trainers_make_it_for_every_env_but_the_car_world():
    from igrl_edu.algorithms.env_adapters import make_vector_env

    venv = make_vector_env("Pendulum-v1", 2, {"max_episode_steps": 5})
    assert isinstance(venv, SameStepSyncVectorEnv) and isinstance(venv, SyncVectorEnv)
    assert venv.spec.id == "Pendulum-v1" and venv.spec.kwargs["max_episode_steps"] == 5
    assert venv.num_envs == 2 and venv.single_observation_space.shape == (3,)
    venv.close()
    cars = make_vector_env("igrl_edu/CarWorld-v0", 2, {"observation": "lane"})  # the native vector env
    assert not isinstance(cars, SyncVectorEnv) and cars.num_envs == 2
    cars.close()
