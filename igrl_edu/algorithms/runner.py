"""The one loop of the package: step a vector environment with an actor, hand every step to a sink.

Algorithm 2, lines 3-8 (its numbering: 3 the start state, 4-8 the loop over steps), for N environments at once::

    s_0 ~ p_0(s_0)                                   Runner.reset
    for t = 0 .. T-1:                                Runner.run
        x_t = normalize(s_t)                         what the policy sees (s_t itself without obs_norm)
        a_t ~ pi(a_t | x_t)                          the actor
        r_t, s_{t+1} = env.step(clip(a_t))
        sink.add(t, x_t, a_t, r_t, ...)              the sink keeps what it needs

Every part of the package that drives an environment goes through ``Runner.run``; only the actor
and the sink differ:

=============================  =====================  ==================================
who                            actor                  sink
=============================  =====================  ==================================
PPO, Algorithm 2 (collection)  ``PolicyActor``        ``rollout.RolloutBuffer``
``evaluate_policy``            ``PolicyActor``        ``EpisodeRecorder``
demonstrations, DAgger         ``ExpertActor``        ``imitation.DemonstrationRecorder``
the lane task's drives         either                 ``EpisodeRecorder`` (with info keys)
=============================  =====================  ==================================

Environments are gymnasium vector environments with ``AutoresetMode.SAME_STEP``: when an episode
ends, ``step`` returns the first observation of the next episode, and the last observation and
info of the finished one are in ``info["final_obs"]`` and ``info["final_info"]`` (we need the
final observation to bootstrap V(s_T) at a time limit).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, List, NamedTuple, Optional, Protocol, Sequence, Union

import numpy as np
import torch
from gymnasium.vector import VectorEnv

from igrl_edu.algorithms.env_adapters import EnvLike, check_box_spaces, check_policy_fits, make_vector_env, unwrapped_envs
from igrl_edu.envs.experts import Expert
from igrl_edu import seeding
from igrl_edu.policies import GaussianPolicy, RunningNorm, ValueFunction


# ---------------------------------------------------------------------------------------------
# Actors: what acts in the loop
# ---------------------------------------------------------------------------------------------


class PolicyStep(NamedTuple):
    """What ``PolicyActor`` returns for one vector step (N environments)."""

    env_action: np.ndarray  # (N, A) the sample clipped to the box: what the envs receive
    raw_action: torch.Tensor  # (N, A) a_t ~ pi(.|x_t): what log-probabilities are computed on
    logp: Optional[torch.Tensor]  # (N,) log pi(a_t | x_t); None from PolicyActor(log_probs=False)
    mean_action: Optional[torch.Tensor]  # (N, A) mu(x_t) clipped to the box; None likewise
    value: Optional[torch.Tensor]  # (N,) V(x_t), when the actor has a value function


class PolicyActor:
    """pi_theta as an actor: a_t ~ pi(.|x_t) (its mean if ``deterministic``), and V(x_t) if given.

    With ``log_probs=False`` the steps carry only the actions (and V): ``RolloutBuffer`` then
    computes log pi(a_t|x_t) and the clipped means of a whole epoch after it, in a few batched
    passes of ``policy``, which costs less than doing it at every step.
    """

    def __init__(self, policy: GaussianPolicy, value_fn: Optional[ValueFunction] = None, deterministic: bool = False,
                 log_probs: bool = True):
        self.policy, self.value_fn, self.deterministic, self.log_probs = policy, value_fn, deterministic, log_probs

    def __call__(self, x: torch.Tensor, runner: "Runner") -> PolicyStep:
        value = self.value_fn(x) if self.value_fn is not None else None
        if not self.log_probs:
            _, _, raw = self.policy.draw(x, self.deterministic)
            return PolicyStep(self.policy.clip(raw).cpu().numpy(), raw, None, None, value)
        env_action, raw, logp, mean = self.policy.sample(x, self.deterministic)
        return PolicyStep(env_action, raw, logp, mean, value)


class ExpertStep(NamedTuple):
    """What ``ExpertActor`` returns for one vector step."""

    env_action: np.ndarray  # (N, A) what the envs receive (clipped to the box)
    label: np.ndarray  # (N, A) the expert's own action at s_t: the imitation target
    expert_acted: np.ndarray  # (N,) bool, True where the expert's action (not the learner's) was sent


class ExpertActor:
    """An expert labels every state; the expert, a noisy expert or a learner drives.

    Args:
        experts: one ``expert(obs, env) -> action`` per sub-environment (the lane expert keeps
            per-episode state, so each car needs its own), or one expert shared by all.
        exec_noise_std: Gaussian noise added to the EXECUTED expert action while the clean one
            is the label (DART-style noise injection): the data then shows recoveries.
        learner, beta: DAgger's mixture -- in each env, each step, the expert's action is sent
            with probability ``beta`` and the learner's (deterministic) action otherwise. The
            label is always the expert's. ``learner=None`` means beta = 1.
        seed, index: the run's seed and the stream's index (DAgger: the round): the noise and
            the mixture's coin flips come from the run's ``"execution_noise"`` stream
            (``igrl_edu.seeding``).
    """

    def __init__(
        self,
        experts: Union[Expert, Sequence[Expert]],
        exec_noise_std: float = 0.0,
        learner: Optional[GaussianPolicy] = None,
        beta: float = 1.0,
        seed: int = 0,
        index: Sequence[int] = (),
    ):
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"beta must be in [0, 1]; got {beta!r}")
        if exec_noise_std < 0:
            raise ValueError(f"exec_noise_std must be >= 0; got {exec_noise_std!r}")
        self.experts = experts
        self.exec_noise_std, self.learner, self.beta = float(exec_noise_std), learner, float(beta)
        self.rng = seeding.generator(seed, "execution_noise", *index)

    def __call__(self, x: torch.Tensor, runner: "Runner") -> ExpertStep:
        envs = unwrapped_envs(runner.venv)
        obs = runner.env_obs
        experts = self.experts if isinstance(self.experts, (list, tuple)) else [self.experts] * len(envs)
        if len(experts) != len(envs):
            raise ValueError(f"ExpertActor has {len(experts)} experts for {len(envs)} environments")
        label = np.stack([np.asarray(e(o, env), dtype=np.float32) for e, o, env in zip(experts, obs, envs)])
        executed = label
        if self.exec_noise_std > 0:
            executed = label + self.exec_noise_std * self.rng.standard_normal(label.shape).astype(np.float32)
        expert_acted = np.ones(len(envs), dtype=bool)
        if self.learner is not None and self.beta < 1.0:
            expert_acted = self.rng.random(len(envs)) < self.beta
            learner_action = self.learner.act(obs, deterministic=True).env_action
            executed = np.where(expert_acted[:, None], executed, learner_action)
        space = runner.venv.single_action_space
        return ExpertStep(np.clip(executed, space.low, space.high).astype(np.float32), label, expert_acted)


# ---------------------------------------------------------------------------------------------
# The loop
# ---------------------------------------------------------------------------------------------


class Sink(Protocol):
    """Receives every step of ``Runner.run``."""

    def add(self, t: int, x: torch.Tensor, step, rew: np.ndarray, terminated: np.ndarray,
            truncated: np.ndarray, info: dict, active: Optional[np.ndarray]) -> None:
        """Step t: the policy inputs x_t (N, ...), the actor's output, r_t, the episode ends and
        the info of ``venv.step``; ``active`` (N,) bool marks the envs whose step counts (None: all)."""


@dataclass
class Episodes:
    """The episodes that ended during one ``Runner.run``: return, length and env of each."""

    returns: List[float] = field(default_factory=list)
    lengths: List[int] = field(default_factory=list)
    env_indices: List[int] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.returns)


class Runner:
    """Steps a vector env, keeping its current observations and the running episodes between calls.

    Args:
        venv: a SAME_STEP vector env (``make_vector_env``).
        obs_norm: the policy's observation normaliser, or None: the policy inputs are
            x_t = obs_norm(s_t), else s_t itself (as a float32 tensor on ``device``).
        device: where the policy inputs go.
    """

    def __init__(self, venv: VectorEnv, obs_norm: Optional[RunningNorm] = None, device="cpu"):
        self.venv, self.obs_norm = venv, obs_norm
        self.device = torch.device(device)
        self.num_envs = venv.num_envs
        self.env_obs: Optional[np.ndarray] = None  # s_t as the envs returned it, (N, *obs_shape)
        self.reset_info: dict = {}  # the info of the last reset (vector form)
        self.episode_return = np.zeros(self.num_envs)  # reward so far in each env's current episode
        self.episode_length = np.zeros(self.num_envs, dtype=np.int64)
        self.env_steps = 0  # vector steps x N, over every run

    def reset(self, seed=None, options: Optional[dict] = None) -> None:
        """s_0 ~ p_0 in every env: seed int (env i gets seed + i), a list of N seeds, or None (continue)."""
        self.env_obs, self.reset_info = self.venv.reset(seed=seed, options=options)
        self.episode_return[:] = 0.0
        self.episode_length[:] = 0

    def policy_input(self, env_obs: np.ndarray, update: bool = False) -> torch.Tensor:
        """x = normalize(s) for a batch of env observations; with ``update``, fold s into the statistics first."""
        x = torch.from_numpy(np.asarray(env_obs, dtype=np.float32))
        if self.device.type != "cpu":
            x = x.to(self.device)
        if self.obs_norm is None:
            return x
        if update:
            self.obs_norm.update(x)
        return self.obs_norm(x)

    @torch.no_grad()
    def run(
        self,
        actor: Callable,
        sink: Optional[Sink] = None,
        n_steps: Optional[int] = None,
        episodes_per_env: Optional[int] = None,
        update_obs_norm: bool = False,
        max_steps: int = 1_000_000,
    ) -> Episodes:
        """Step every env ``n_steps`` times, or until each has finished ``episodes_per_env`` episodes.

        Args:
            actor: ``actor(x, runner) -> step`` with ``step.env_action`` of shape (N, A).
            sink: receives every step (``Sink.add``); with ``episodes_per_env``, the steps of an
                env that has finished its episodes are marked inactive (it keeps stepping, since
                a vector env steps all its envs; they are not counted).
            update_obs_norm: fold each observation into ``obs_norm`` before the policy sees it
                (during training only).
            max_steps: with ``episodes_per_env``, give up after this many vector steps.

        Returns:
            ``Episodes`` that ended during the run (inactive envs' episodes not included).
        """
        if (n_steps is None) == (episodes_per_env is None):
            raise ValueError("give exactly one of n_steps and episodes_per_env")
        if self.env_obs is None:
            self.reset()
        target = None if episodes_per_env is None else np.full(self.num_envs, int(episodes_per_env))
        finished = np.zeros(self.num_envs, dtype=np.int64)
        episodes = Episodes()
        t = 0
        while (t < n_steps) if target is None else bool((finished < target).any()):
            if target is not None and t >= max_steps:
                raise RuntimeError(
                    f"only {int(finished.sum())} of {int(target.sum())} episodes ended within {max_steps} steps; "
                    "does the environment have a time limit? (gym.make(id) adds the registered one)"
                )
            x = self.policy_input(self.env_obs, update_obs_norm)
            step = actor(x, self)  # Algorithm 2, line 5: a_t ~ pi(a_t | s_t)
            # lines 6-7: r_t = r(s_t, a_t), s_{t+1} ~ p(. | s_t, a_t)
            env_obs, rew, terminated, truncated, info = self.venv.step(step.env_action)
            active = None if target is None else finished < target
            if sink is not None:
                sink.add(t, x, step, rew, terminated, truncated, info, active)
            self.episode_return += rew
            self.episode_length += 1
            done = terminated | truncated
            if done.any():
                for i in np.flatnonzero(done):
                    if active is None or active[i]:
                        episodes.returns.append(float(self.episode_return[i]))
                        episodes.lengths.append(int(self.episode_length[i]))
                        episodes.env_indices.append(int(i))
                        finished[i] += 1
                    self.episode_return[i], self.episode_length[i] = 0.0, 0
            self.env_obs = env_obs
            self.env_steps += self.num_envs
            t += 1
        return episodes


# ---------------------------------------------------------------------------------------------
# Episodes as a sink: evaluation and drives
# ---------------------------------------------------------------------------------------------


@dataclass
class Episode:
    """One recorded episode.

    Attributes:
        env_index: the sub-env it ran in.
        rewards: (T,) r_t.   actions: (T, A) the actions the env received.
        terminated: True when it ended in a terminal state (not a time limit).
        info: per-step values of the recorded info keys, each an array of length T (after each step).
        start: the recorded info keys' values at the episode's reset (where the reset info has them).
    """

    env_index: int
    rewards: np.ndarray
    actions: np.ndarray
    terminated: bool
    info: dict
    start: dict = field(default_factory=dict)

    @property
    def length(self) -> int:
        return len(self.rewards)

    @property
    def total(self) -> float:
        """The undiscounted return."""
        return float(self.rewards.sum())


class EpisodeRecorder:
    """A sink that keeps whole episodes: rewards, actions and the chosen ``info`` keys per step.

    At the step where an episode ends, the info comes from ``info["final_info"]`` (the same-step
    autoreset put the next episode's reset info at the top level: that is the next start).

    Args:
        num_envs: N.
        info_keys: info entries to keep per step (e.g. ``("position", "offset")``).
        reset_info: the info of the reset before the first episodes (``Runner.reset_info``), for
            their start values.
    """

    def __init__(self, num_envs: int, info_keys: Sequence[str] = (), reset_info: Optional[dict] = None):
        self.info_keys = tuple(info_keys)
        self.episodes: List[Episode] = []
        self._open = [self._empty(reset_info or {}, i) for i in range(num_envs)]

    def _empty(self, reset_info: dict, i: int) -> dict:
        start = {k: reset_info[k][i] for k in self.info_keys if k in reset_info and reset_info.get(f"_{k}", [True] * (i + 1))[i]}
        return {"rewards": [], "actions": [], "start": start, **{k: [] for k in self.info_keys}}

    def add(self, t, x, step, rew, terminated, truncated, info, active) -> None:
        done = terminated | truncated
        final = info.get("final_info", {})
        for i in range(len(rew)):
            if active is not None and not active[i]:
                continue
            rec = self._open[i]
            rec["rewards"].append(float(rew[i]))
            rec["actions"].append(np.asarray(step.env_action[i], dtype=np.float32))
            source = final if done[i] else info
            for key in self.info_keys:
                rec[key].append(source[key][i])
            if done[i]:
                self.episodes.append(Episode(
                    env_index=i,
                    rewards=np.asarray(rec["rewards"], dtype=np.float64),
                    actions=np.stack(rec["actions"]),
                    terminated=bool(terminated[i]),
                    info={k: np.asarray(rec[k]) for k in self.info_keys},
                    start=rec["start"],
                ))
                self._open[i] = self._empty(info, i)


def evaluate_policy(
    env: EnvLike,
    policy: GaussianPolicy,
    episodes: int = 5,
    deterministic: bool = True,
    seed: int = 0,
    env_kwargs: Optional[dict] = None,
    max_steps: int = 100_000,
) -> dict:
    """Run whole episodes with ``policy``; return their mean/std return, reward per step and mean action.

    Args:
        env: an id, an env or a one-env vector env (a given env is not closed).
        policy: the policy; it acts on its own normalised inputs, as in training.
        episodes: how many episodes, one after the other.
        deterministic: drive with the mean action mu(x) (default) instead of sampling a ~ pi.
        seed: the reset seed of the first episode.
        max_steps: give up (with an error) if the episodes have not ended after this many steps.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1; got {episodes!r}")
    venv = make_vector_env(env, 1, env_kwargs)
    owns_env = isinstance(env, str)  # close only what this function opened
    try:
        check_box_spaces(venv)
        check_policy_fits(policy, venv)
        was_training = policy.training
        policy.eval()
        runner = Runner(venv, policy.obs_norm, policy.device)
        runner.reset(seed=seed)
        recorder = EpisodeRecorder(1)
        runner.run(PolicyActor(policy, deterministic=deterministic), recorder, episodes_per_env=episodes, max_steps=max_steps)
        policy.train(was_training)
    finally:
        if owns_env:
            venv.close()
    rets = [ep.total for ep in recorder.episodes]
    rewards = np.concatenate([ep.rewards for ep in recorder.episodes])
    actions = np.concatenate([ep.actions for ep in recorder.episodes])
    return {
        "episodes": len(rets),
        "mean_return": float(np.mean(rets)),
        "std_return": float(np.std(rets)),
        "mean_reward_per_step": float(rewards.mean()),
        "mean_action": actions.mean(axis=0).round(6).tolist(),
        "deterministic": bool(deterministic),
    }
