"""What the trainers accept as an environment, and the checks that an env and a policy fit.

Every trainer takes an ``EnvLike``: a registered gymnasium id (``"igrl_edu/CarWorld-v0"``), a
``gym.Env`` or a gymnasium ``VectorEnv``. ``make_vector_env`` turns each into a vector env with
``AutoresetMode.SAME_STEP`` (the one loop, ``runner.Runner``, steps those): for the car world the
native vector env, which steps its cars together (``CarWorldVectorEnv``, the same numbers as N
single envs), for every other id gymnasium's ``SyncVectorEnv``. It refuses what would go wrong
later with a message that says what was expected: an unknown id, a vector env with another
autoreset mode, an env without a time limit. ``check_box_spaces`` and ``check_policy_fits``
check the spaces against the trainers and a given policy; ``unwrapped_envs`` gives what an
expert reads of each env.
"""
from __future__ import annotations

import warnings
from typing import Optional, Union

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv

from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.policies import GaussianPolicy

EnvLike = Union[str, gym.Env, VectorEnv]

#: The ids whose registered vector entry point steps all copies together in SAME_STEP mode.
NATIVE_VECTOR_ENVS = (CAR_WORLD_ID,)


def make_vector_env(env: EnvLike, num_envs: int = 1, env_kwargs: Optional[dict] = None) -> VectorEnv:
    """A vector env with same-step autoreset, from an id, an env or a vector env.

    Args:
        env: a registered gymnasium id (``"igrl_edu/CarWorld-v0"``, ``"Pendulum-v1"``, ...),
            a ``gym.Env`` instance (then ``num_envs`` must be 1), or a ``VectorEnv`` made
            with ``autoreset_mode=AutoresetMode.SAME_STEP`` and ``num_envs`` copies.
        num_envs: number of copies to step in lockstep.
        env_kwargs: keyword arguments for ``gym.make`` (ids only).

    An id of ``NATIVE_VECTOR_ENVS`` gives its native vector env (``gym.make_vec(...,
    vectorization_mode="vector_entry_point")``; the car world's, except for
    ``render_mode="human"``, a window per car), any other id gymnasium's ``SyncVectorEnv`` of
    ``gym.make`` copies (``gym.make_vec(..., vectorization_mode="sync")``).
    """
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1; got {num_envs!r}")
    if env_kwargs and not isinstance(env, str):
        raise ValueError("env_kwargs are for gym.make and apply to an environment id only; "
                         f"this {type(env).__name__} was made already (pass its id, or leave env_kwargs out)")
    if isinstance(env, str):
        if env not in gym.registry:
            known = sorted(k for k in gym.registry if k.startswith("igrl_edu/"))
            raise ValueError(f"unknown environment id {env!r}; expected a registered gymnasium id such as {known}")
        kwargs = dict(env_kwargs or {})
        if env in NATIVE_VECTOR_ENVS and kwargs.get("render_mode") != "human":
            return gym.make_vec(env, int(num_envs), vectorization_mode="vector_entry_point", **kwargs)
        return gym.make_vec(env, int(num_envs), vectorization_mode="sync",
                            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs)
    if isinstance(env, VectorEnv):
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"vector envs must use autoreset_mode=AutoresetMode.SAME_STEP (to bootstrap at time limits); got {mode}"
            )
        if env.num_envs != num_envs:
            raise ValueError(f"the vector env holds {env.num_envs} environments but num_envs = {num_envs}; make them agree")
        return env
    if isinstance(env, gym.Env):
        if num_envs != 1:
            raise ValueError("pass an environment id (not an instance) to run num_envs > 1 copies")
        if _time_limit(env) is None:
            warnings.warn(
                f"{type(env.unwrapped).__name__} has no time limit, so its episodes may never end (no episode "
                "returns, no evaluation); make it with gym.make(id), which adds the registered limit",
                stacklevel=3,
            )
        return SyncVectorEnv([lambda: env], autoreset_mode=AutoresetMode.SAME_STEP)
    raise ValueError(f"env must be a gymnasium id, Env or VectorEnv; got {type(env).__name__}")


def _time_limit(env: gym.Env) -> Optional[int]:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return env._max_episode_steps
        env = env.env
    return None


def check_box_spaces(venv: VectorEnv) -> None:
    obs_space, act_space = venv.single_observation_space, venv.single_action_space
    if not isinstance(obs_space, gym.spaces.Box) or not isinstance(act_space, gym.spaces.Box):
        raise ValueError(
            "igrl_edu's trainers need a Box observation space and a Box action space; got "
            f"{type(obs_space).__name__} and {type(act_space).__name__}"
        )


def check_policy_fits(policy, venv: VectorEnv, what: str = "the policy") -> None:
    """``policy`` must be a GaussianPolicy whose observation shape and action size match the env's."""
    if not isinstance(policy, GaussianPolicy):
        hint = " (a TrainResult: pass result.policy)" if hasattr(policy, "history") and hasattr(policy, "policy") else ""
        raise TypeError(f"{what} must be a GaussianPolicy; got {type(policy).__name__}{hint}")
    want, got = tuple(policy.spec["obs_shape"]), tuple(venv.single_observation_space.shape)
    if want != got:
        raise ValueError(f"{what} expects observations of shape {want}; the environment gives {got}")
    act_dim = venv.single_action_space.shape[0]
    if policy.spec["act_dim"] != act_dim:
        raise ValueError(f"{what} outputs {policy.spec['act_dim']} action components; the environment takes {act_dim}")


def unwrapped_envs(venv: VectorEnv) -> list:
    """What an expert reads of each environment of ``venv`` (its wrappers looked through).

    A ``SyncVectorEnv``'s sub-envs, unwrapped; the native vector car world's ``cars``: one
    ``CarView`` per car, which shows what that car's single env's ``unwrapped`` would.
    """
    world = venv.unwrapped
    if isinstance(getattr(world, "cars", None), list):
        return world.cars
    if isinstance(world, SyncVectorEnv):
        return [e.unwrapped for e in world.envs]
    raise ValueError(f"an expert reads each environment's state, which needs a SyncVectorEnv or the native vector car "
                     f"world; got {type(world).__name__}")
