"""Running a policy in an environment: the inner loop of Algorithm 2 (lines 3-7).

    s_0 ~ p_0(s_0)
    for i = 0 .. T-1:
        a_i ~ pi_theta(a_i | s_i)        (the clipped a_i goes to the env; the raw one is kept)
        r_i = r(s_i, a_i)
        s_{i+1} ~ p(s_{i+1} | s_i, a_i)

Environments are gymnasium vector environments with ``AutoresetMode.SAME_STEP``: when an
episode ends, ``step`` returns the first observation of the next episode and puts the last
observation of the finished one in ``info["final_obs"]``, which we need to bootstrap
V(s_T) at a time limit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Union

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv

from igrl_edu.policies import GaussianPolicy, ValueFunction, make_policy

EnvLike = Union[str, gym.Env, VectorEnv]


def make_vector_env(env: EnvLike, num_envs: int = 1, env_kwargs: Optional[dict] = None) -> VectorEnv:
    """A synchronous vector env with same-step autoreset, from an id, an env or a vector env.

    Args:
        env: a registered gymnasium id (``"igrl_edu/CarWorld-v0"``, ``"Pendulum-v1"``, ...),
            an ``gym.Env`` instance (then ``num_envs`` must be 1), or a ``VectorEnv`` created
            with ``autoreset_mode=AutoresetMode.SAME_STEP``.
        num_envs: number of copies to step in lockstep.
        env_kwargs: keyword arguments for ``gym.make`` (ids only).
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1; got {num_envs}")
    if isinstance(env, str):
        if env not in gym.registry:
            known = sorted(k for k in gym.registry if k.startswith("igrl_edu/"))
            raise ValueError(f"unknown environment id {env!r}; expected a registered gymnasium id such as {known}")
        kwargs = dict(env_kwargs or {})
        return gym.make_vec(
            env,
            num_envs=num_envs,
            vectorization_mode="sync",
            vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
            **kwargs,
        )
    if isinstance(env, VectorEnv):
        mode = env.metadata.get("autoreset_mode")
        if mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"vector envs must use autoreset_mode=AutoresetMode.SAME_STEP (to bootstrap at time limits); got {mode}"
            )
        return env
    if isinstance(env, gym.Env):
        if num_envs != 1:
            raise ValueError("pass an environment id (not an instance) to run num_envs > 1 copies")
        return SyncVectorEnv([lambda: env], autoreset_mode=AutoresetMode.SAME_STEP)
    raise ValueError(f"env must be a gymnasium id, Env or VectorEnv; got {type(env).__name__}")


def check_box_spaces(venv: VectorEnv) -> None:
    obs_space, act_space = venv.single_observation_space, venv.single_action_space
    if not isinstance(obs_space, gym.spaces.Box) or not isinstance(act_space, gym.spaces.Box):
        raise ValueError(
            "igrl_edu's trainers need a Box observation space and a Box action space; got "
            f"{type(obs_space).__name__} and {type(act_space).__name__}"
        )


def policy_for(venv: VectorEnv, config, init_log_std: Optional[float] = None) -> GaussianPolicy:
    """A new Gaussian policy for ``venv``'s spaces, with the architecture fields of a trainer's config
    (``arch``, ``hidden``, ``activation``, ``init_log_std`` and, where it has one, ``obs_norm``)."""
    return make_policy(
        venv.single_observation_space, venv.single_action_space, config.arch, config.hidden, config.activation,
        config.init_log_std if init_log_std is None else init_log_std, getattr(config, "obs_norm", False),
    )


@dataclass
class Rollout:
    """One epoch of experience, time first: arrays of shape (T, N, ...).

    Attributes:
        obs: s_t (T, N, *obs_shape)        act: raw sampled a_t (T, N, A)
        logp: log pi_old(a_t|s_t) (T, N)   rew: env rewards r_t (T, N)
        val: V(s_t) (T, N)                 next_val: V(s_{t+1}), the final obs where truncated (T, N)
        terminated, truncated: (T, N) bool
        mean_action: clipped mu(s_t) (T, N, A)   env_action: clipped a_t sent to the env (T, N, A)
        episode_returns, episode_lengths: of the episodes that finished during this epoch
    """

    obs: torch.Tensor
    act: torch.Tensor
    logp: torch.Tensor
    rew: torch.Tensor
    val: torch.Tensor
    next_val: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    mean_action: torch.Tensor
    env_action: torch.Tensor
    episode_returns: list
    episode_lengths: list

    @property
    def done(self) -> torch.Tensor:
        return self.terminated | self.truncated


class EpisodeTracker:
    """Sums rewards per sub-environment and reports finished episodes."""

    def __init__(self, num_envs: int):
        self.ret = np.zeros(num_envs)
        self.len = np.zeros(num_envs, dtype=np.int64)

    def add(self, rew: np.ndarray) -> None:
        """A step in which no episode ended."""
        self.ret += rew
        self.len += 1

    def step(self, rew: np.ndarray, done: np.ndarray, returns: list, lengths: list) -> None:
        """A step; append the return and length of every episode that ended."""
        self.add(rew)
        for i in np.flatnonzero(done):
            returns.append(float(self.ret[i]))
            lengths.append(int(self.len[i]))
            self.ret[i], self.len[i] = 0.0, 0


def collect_rollout(
    venv: VectorEnv,
    policy: GaussianPolicy,
    obs: np.ndarray,
    n_steps: int,
    tracker: EpisodeTracker,
    value_fn: Optional[ValueFunction] = None,
    update_obs_norm: bool = False,
) -> tuple:
    """Run ``policy`` for ``n_steps`` steps in each of the ``venv``'s environments.

    Args:
        obs: the current observations (N, *obs_shape), from ``reset`` or the last rollout.
        value_fn: when given, V(s_t) and V(s_{t+1}) are recorded for advantages (zeros otherwise).
        update_obs_norm: fold each observation into the policy's running normaliser first.

    Returns:
        (Rollout, next_obs): the experience and the observations to continue from.
    """
    device = policy.log_std.device
    on_cpu = device.type == "cpu"
    n_envs = venv.num_envs
    obs_shape = venv.single_observation_space.shape
    act_dim = venv.single_action_space.shape[0]
    # What the env returns is stored as NumPy (no conversion per step); what the policy returns
    # as torch. Everything becomes torch once, at the end.
    buf_obs = np.empty((n_steps, n_envs, *obs_shape), dtype=np.float32)
    buf_env_act = np.empty((n_steps, n_envs, act_dim), dtype=np.float32)
    buf_rew = np.empty((n_steps, n_envs), dtype=np.float32)
    buf_term = np.zeros((n_steps, n_envs), dtype=bool)
    buf_trunc = np.zeros((n_steps, n_envs), dtype=bool)
    buf_act = torch.empty((n_steps, n_envs, act_dim))
    buf_mean = torch.empty((n_steps, n_envs, act_dim))
    buf_logp = torch.empty((n_steps, n_envs))
    buf_val = torch.zeros((n_steps, n_envs))
    buf_next_val = torch.zeros((n_steps, n_envs))
    returns, lengths = [], []
    final_vals = {}  # t -> (indices, V(final_obs)) for episodes truncated after step t

    with torch.no_grad():
        for t in range(n_steps):
            buf_obs[t] = obs
            obs_t = torch.from_numpy(buf_obs[t])
            obs_t = obs_t if on_cpu else obs_t.to(device)
            if update_obs_norm and policy.obs_norm is not None:
                policy.obs_norm.update(obs_t)
            # Algorithm 2, line 5: a_t ~ pi_theta(a_t | s_t)
            env_action, raw, logp, mean = policy.act(obs_t)
            if value_fn is not None:
                buf_val[t] = value_fn(obs_t)
            # lines 6-7: r_t = r(s_t, a_t), s_{t+1} ~ p(. | s_t, a_t)
            obs, rew, term, trunc, info = venv.step(env_action)
            buf_act[t], buf_logp[t], buf_mean[t] = raw, logp, mean
            buf_env_act[t], buf_rew[t], buf_term[t], buf_trunc[t] = env_action, rew, term, trunc
            done = term | trunc
            if done.any():
                tracker.step(rew, done, returns, lengths)
                cut = np.flatnonzero(trunc & ~term)
                if value_fn is not None and cut.size:
                    final = np.stack([info["final_obs"][i] for i in cut]).astype(np.float32)
                    final_vals[t] = (cut, value_fn(torch.from_numpy(final).to(device)).cpu())
            else:
                tracker.add(rew)
        if value_fn is not None:
            # V(s_{t+1}): the next step's V(s_t), V(last obs) after the final step, and
            # V(final obs) where a time limit cut the episode after step t.
            buf_next_val[:-1] = buf_val[1:]
            last = torch.from_numpy(np.asarray(obs, dtype=np.float32)).to(device)
            buf_next_val[-1] = value_fn(last).cpu()
            for t, (idx, v) in final_vals.items():
                buf_next_val[t, idx] = v

    rollout = Rollout(
        torch.from_numpy(buf_obs), buf_act, buf_logp, torch.from_numpy(buf_rew), buf_val, buf_next_val,
        torch.from_numpy(buf_term), torch.from_numpy(buf_trunc), buf_mean, torch.from_numpy(buf_env_act),
        returns, lengths,
    )
    return rollout, obs


def evaluate_policy(
    env: EnvLike,
    policy: GaussianPolicy,
    episodes: int = 5,
    deterministic: bool = True,
    seed: int = 0,
    env_kwargs: Optional[dict] = None,
    max_steps: int = 100_000,
) -> dict:
    """Run whole episodes; return mean/std return, mean reward per step and the mean action."""
    venv = make_vector_env(env, 1, env_kwargs)
    obs, _ = venv.reset(seed=seed)
    rets, steps_rew, actions = [], [], []
    ep_ret, steps = 0.0, 0
    policy.eval()
    with torch.no_grad():
        while len(rets) < episodes and steps < max_steps:
            res = policy.act(obs, deterministic=deterministic)
            obs, rew, term, trunc, _ = venv.step(res.env_action)
            ep_ret += float(rew[0])
            steps_rew.append(float(rew[0]))
            actions.append(res.env_action[0])
            steps += 1
            if term[0] or trunc[0]:
                rets.append(ep_ret)
                ep_ret = 0.0
    venv.close()
    return {
        "episodes": len(rets),
        "mean_return": float(np.mean(rets)) if rets else float("nan"),
        "std_return": float(np.std(rets)) if rets else float("nan"),
        "mean_reward_per_step": float(np.mean(steps_rew)),
        "mean_action": np.mean(actions, axis=0).round(6).tolist(),
    }

