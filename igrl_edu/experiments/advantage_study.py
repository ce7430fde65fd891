"""Bias and variance of GAE(lambda) advantages against a Monte-Carlo ground truth (lesson 04).

GAE (``core.gae_advantages``) trades the critic's error against the rewards' noise with lambda.
To see the trade we need the true advantage, which no trainer has. On a sequential task (the
lane task: the action moves the car, so s_{t+1} depends on a_t) with a FIXED policy pi and a
critic V_phi fitted to it, the env's exact snapshots (``get_state``/``set_state``) give it:

    1. drive pi; keep a snapshot of the env every few steps: the study states s_i  (visit_states)
    2. at each s_i draw J actions a_ij ~ pi(.|s_i);
    3. M times: restore s_i, take a_ij, then follow pi for L steps; each rollout's discounted
       return G is one sample of Q^pi(s_i, a_ij), and its GAE(lambda) advantage at the first
       step is one sample of A_hat^lambda(s_i, a_ij);                          (collect)
    4. K times: restore s_i and follow pi from the first step: V^pi(s_i) = mean G;
       A^pi(s_i, a_ij) = Q^pi(s_i, a_ij) - V^pi(s_i).

The rollouts (``collect``, the expensive part) do not depend on the critic; ``measure`` computes
A_hat^lambda with any critic and compares, per lambda, over all (s_i, a_ij):

    bias                   b(s, a) = E[A_hat(s, a)] - A^pi(s, a)     (mean over the M rollouts)
    variance               Var[A_hat(s, a)]                           (spread over the M rollouts)
    action-dependent bias  b(s, a) - mean_j b(s, a_j)

A bias that is a function of s alone biases no policy gradient (E_a[grad log pi(a|s)] = 0, lesson
03); the action-dependent part does. Rollout m of every action group draws the same policy noise
(common random numbers, ``StudyActor``), so differences between actions are measured precisely.

The task is made a continuing one (no time limit; leaving the road still terminates): with a
time limit V^pi would depend on the steps left, which the observation does not show. A return of
L steps misses the rewards after it, at most gamma^L max|r| / (1 - gamma) (0.0022 for
gamma = 0.9, L = 80 and the lane reward's max 1); GAE bootstraps from V_phi(s_L) there.

Every drive goes through the package's one loop (``Runner``), collected by ``RolloutBuffer``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from igrl_edu.algorithms.config import check_int, check_real, check_seed
from igrl_edu.algorithms.core import discounted_returns, gae_advantages
from igrl_edu.algorithms.rollout import RolloutBuffer, collect_rollout
from igrl_edu.algorithms.env_adapters import make_vector_env, unwrapped_envs
from igrl_edu.algorithms.runner import PolicyActor, PolicyStep, Runner
from igrl_edu.algorithms.training import seed_everything
from igrl_edu.seeding import reset_seeds
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.experiments.lane_task import LANE_ENV_KWARGS
from igrl_edu.policies import GaussianPolicy, ValueFunction, make_value

#: No time limit (episodes end only by termination): the study's task is a continuing one.
NO_TIME_LIMIT = 10**9


@dataclass(frozen=True)
class AdvantageStudyConfig:
    """What the study measures and how many rollouts it spends on it."""

    gamma: float = 0.9  # gamma of the advantages and of the Monte-Carlo returns (horizon ~ 1/(1-gamma) steps)
    lambdas: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 0.9, 0.95, 1.0)  # the GAE lambdas compared
    start_envs: int = 4  # cars that drive pi to the study states (each from its own reset)
    states_per_env: int = 3  # snapshots per car: study states S = start_envs * states_per_env
    snapshot_every: int = 10  # steps between snapshots (the first after this many steps)
    actions_per_state: int = 4  # J: actions a ~ pi(.|s) drawn at each state
    rollouts_per_action: int = 12  # M: rollouts from each (s, a): E[A_hat], Var[A_hat], Q^pi(s, a)
    value_rollouts: int = 24  # K: rollouts from s with a ~ pi: V^pi(s)
    horizon: int = 80  # L: steps per rollout (the returns miss at most gamma^L max|r| / (1 - gamma))
    critic_envs: int = 8  # fit_critic: cars driving pi for the critic's data
    critic_steps: int = 300  # fit_critic: steps per car (the last `horizon` have no full return and are dropped)
    critic_iters: int = 500  # fit_critic: full-batch Adam steps of the regression
    critic_lr: float = 3e-3  # fit_critic: Adam step size
    seed: int = 0  # the study's one seed: pi's samples and the envs' resets come from its streams (igrl_edu.seeding)

    def __post_init__(self):
        check_real(self, "gamma", 0.0, 1.0, high_open=True)
        lambdas = tuple(float(x) for x in self.lambdas)
        if not lambdas or any(not 0.0 <= x <= 1.0 for x in lambdas) or list(lambdas) != sorted(set(lambdas)):
            raise ValueError(f"AdvantageStudyConfig.lambdas must be increasing values in [0, 1]; got {self.lambdas!r}")
        object.__setattr__(self, "lambdas", lambdas)
        for name in ("start_envs", "states_per_env", "snapshot_every", "value_rollouts", "horizon",
                     "critic_envs", "critic_iters"):
            check_int(self, name, 1)
        check_int(self, "actions_per_state", 2)  # the action-dependent part needs two actions per state
        check_int(self, "rollouts_per_action", 2)  # a variance needs two rollouts
        check_int(self, "critic_steps", self.horizon + 1)  # some steps must keep a full return
        check_real(self, "critic_lr", 0.0, low_open=True)
        check_seed(self)

    @property
    def return_tail_bound(self) -> float:
        """The most a return of L steps misses per unit of max|r|: gamma^L / (1 - gamma)."""
        return self.gamma**self.horizon / (1.0 - self.gamma)


def study_env_kwargs(env_kwargs: Optional[dict] = None) -> dict:
    """``gym.make`` keyword arguments of the study: the lane task (by default) without a time limit."""
    return {**(LANE_ENV_KWARGS if env_kwargs is None else env_kwargs), "max_episode_steps": NO_TIME_LIMIT}


def fit_critic(policy: GaussianPolicy, config: AdvantageStudyConfig = AdvantageStudyConfig(),
               iters: Optional[int] = None, env_kwargs: Optional[dict] = None) -> ValueFunction:
    """A new V_phi fitted to pi: regression of V_phi(x_t) on pi's Monte-Carlo discounted returns.

    ``critic_envs`` cars drive pi for ``critic_steps`` steps; the return of step t is the
    discounted sum of the rewards after it, cut at termination. The last ``horizon`` steps of
    each car are dropped (their returns miss too much of the future). ``iters`` (default
    ``critic_iters``) full-batch Adam steps on the mean squared error: few give a critic early
    in its fit.
    """
    seed_everything(config.seed)
    roll = collect_rollout(CAR_WORLD_ID, policy, config.critic_steps,
                           seed=reset_seeds(config.seed, "env_resets", config.critic_envs), num_envs=config.critic_envs,
                           env_kwargs=study_env_kwargs(env_kwargs))
    ret = discounted_returns(roll.rew, config.gamma, roll.done)  # (T, N)
    keep = config.critic_steps - config.horizon
    x, target = roll.obs[:keep].flatten(0, 1), ret[:keep].flatten()
    value_fn = make_value(policy)
    optimizer = torch.optim.Adam(value_fn.parameters(), lr=config.critic_lr)
    for _ in range(config.critic_iters if iters is None else int(iters)):
        loss = ((value_fn(x) - target) ** 2).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return value_fn.eval()


@dataclass
class Snapshot:
    """A study state: the env's exact state and the observation the policy sees there."""

    state: dict  # ``CarWorldEnv.get_state()``
    obs: np.ndarray  # the env observation s_i, (*obs_shape,)


def visit_states(policy: GaussianPolicy, config: AdvantageStudyConfig = AdvantageStudyConfig(),
                 env_kwargs: Optional[dict] = None) -> list:
    """Drive pi in ``start_envs`` cars and keep a ``Snapshot`` every ``snapshot_every`` steps: S states."""
    seed_everything(config.seed)
    venv = make_vector_env(CAR_WORLD_ID, config.start_envs, study_env_kwargs(env_kwargs))
    try:
        runner = Runner(venv, policy.obs_norm, policy.device)
        runner.reset(seed=reset_seeds(config.seed, "env_resets", config.start_envs))
        actor = PolicyActor(policy)
        snapshots = []
        for _ in range(config.states_per_env):
            runner.run(actor, n_steps=config.snapshot_every)
            snapshots += [Snapshot(env.get_state(), runner.env_obs[i].copy()) for i, env in enumerate(unwrapped_envs(venv))]
        return snapshots
    finally:
        venv.close()


class StudyActor:
    """pi for the rollouts of one study state, with common random numbers.

    Rows are J groups of M rollouts (group j starts with a_ij) followed by the K rollouts for
    V^pi. Every rollout samples pi exactly, a_t = mu(x_t) + sigma * eps_t, but rollout m of each
    group draws the same eps_t: the J groups then differ only through their first actions, and
    Q^pi(s, a_ij) - Q^pi(s, a_ij') is measured with far less noise than independent rollouts give.
    """

    def __init__(self, policy: GaussianPolicy, first_actions: torch.Tensor, rollouts_per_action: int, value_rollouts: int):
        self.policy, self.first_actions = policy, first_actions  # (J, A)
        self.m, self.k, self.first = rollouts_per_action, value_rollouts, True

    @torch.no_grad()
    def __call__(self, x: torch.Tensor, runner: Runner) -> PolicyStep:
        j, act_dim = self.first_actions.shape
        mu = self.policy(x)
        eps = torch.cat([torch.randn(self.m, act_dim).repeat(j, 1), torch.randn(self.k, act_dim)]).to(mu.device)
        raw = mu + self.policy.std * eps
        if self.first:  # the first step of group j takes a_ij
            self.first = False
            raw = torch.cat([self.first_actions.repeat_interleave(self.m, dim=0), raw[j * self.m :]])
        logp = self.policy.distribution(x).log_prob(raw)
        return PolicyStep(self.policy.clip(raw).cpu().numpy(), raw, logp, self.policy.clip(mu), None)


@dataclass
class StudyRollouts:
    """The Monte-Carlo rollouts of the study: everything but the critic.

    S states, J actions per state, M rollouts per action, K rollouts per state for V^pi, L steps;
    the n = J*M + K rollouts of a state are its columns, group j in columns j*M .. j*M + M - 1.

    Attributes:
        obs: (S, L, n, *obs_shape) the policy's inputs x_t along every rollout.
        last_obs: (S, n, *obs_shape) x_L, after the last step (GAE's bootstrap there).
        rew: (S, L, n) rewards.   terminated: (S, L, n) the car left the road after step t.
        actions: (S, J, A) the raw first actions a_ij.
        ret: (S, n) the discounted return of each rollout from its first step (no critic in it).
    """

    config: AdvantageStudyConfig
    obs: torch.Tensor
    last_obs: torch.Tensor
    rew: torch.Tensor
    terminated: torch.Tensor
    actions: torch.Tensor
    ret: torch.Tensor

    @property
    def shape(self) -> tuple:
        """(S, J, M, K)."""
        c = self.config
        return self.rew.shape[0], c.actions_per_state, c.rollouts_per_action, c.value_rollouts

    @property
    def terminated_share(self) -> float:
        """Share of the rollouts that left the road within L steps."""
        return float(self.terminated.any(1).float().mean())

    def advantages(self, value_fn: ValueFunction, gae_lambda: float, advantage_fn: Callable = gae_advantages) -> torch.Tensor:
        """A_hat at the first step of every rollout, (S, n), from ``advantage_fn`` with critic ``value_fn``."""
        S, L, n = self.rew.shape
        time_first = lambda t: t.movedim(1, 0).reshape(L, S * n, *t.shape[3:])  # (S, L, n, ...) -> (L, S*n, ...)
        with torch.no_grad():
            val = value_fn(time_first(self.obs).flatten(0, 1)).reshape(L, S * n)
            last = value_fn(self.last_obs.flatten(0, 1)).reshape(1, S * n)
        rew, term = time_first(self.rew), time_first(self.terminated)
        adv = advantage_fn(rew, val, torch.cat([val[1:], last]), term, torch.zeros_like(term), self.config.gamma, gae_lambda)
        return adv[0].reshape(S, n)

    def measure(self, value_fn: ValueFunction, lambdas: Optional[Sequence[float]] = None,
                advantage_fn: Callable = gae_advantages) -> "AdvantageStudy":
        """GAE(lambda) with critic ``value_fn`` against the Monte-Carlo truth (lambdas: the config's)."""
        S, J, M, K = self.shape
        lambdas = self.config.lambdas if lambdas is None else tuple(float(x) for x in lambdas)
        adv = torch.stack([self.advantages(value_fn, lam, advantage_fn)[:, : J * M].reshape(S, J, M) for lam in lambdas])
        with torch.no_grad():
            critic = value_fn(self.obs[:, 0, 0])
        return AdvantageStudy(np.array(lambdas), adv.numpy().astype(np.float64),
                              self.ret[:, : J * M].reshape(S, J, M).numpy().astype(np.float64),
                              self.ret[:, J * M :].numpy().astype(np.float64), critic.numpy().astype(np.float64))


def collect(policy: GaussianPolicy, config: AdvantageStudyConfig = AdvantageStudyConfig(),
            env_kwargs: Optional[dict] = None, snapshots: Optional[list] = None) -> StudyRollouts:
    """The Monte-Carlo rollouts from every study state (``visit_states`` if ``snapshots`` is None).

    At state s_i: J actions a_ij ~ pi(.|s_i); every sub-env restored to s_i; group j takes a_ij,
    the last K take a ~ pi; then pi for the rest of the L steps (``StudyActor``).
    """
    snapshots = visit_states(policy, config, env_kwargs) if snapshots is None else snapshots
    seed_everything(config.seed)  # the same rollouts from the same states, however they were found
    J, M, K, L = config.actions_per_state, config.rollouts_per_action, config.value_rollouts, config.horizon
    n = J * M + K
    venv = make_vector_env(CAR_WORLD_ID, n, study_env_kwargs(env_kwargs))
    obs, last_obs, rew, term, actions, ret = [], [], [], [], [], []
    try:
        runner = Runner(venv, policy.obs_norm, policy.device)
        runner.reset(seed=reset_seeds(config.seed, "env_resets", n))  # the env wrappers want a reset before the first step
        buffer = RolloutBuffer(L, n, venv.single_observation_space.shape, venv.single_action_space.shape[0],
                               device=policy.device)
        for snap in snapshots:
            for env in unwrapped_envs(venv):
                env.set_state(snap.state)
            runner.env_obs = np.repeat(snap.obs[None], n, axis=0)  # s_i in every sub-env
            with torch.no_grad():
                x = runner.policy_input(runner.env_obs[:J])
                a = policy.sample(x).raw_action  # a_ij ~ pi(.|s_i), (J, A)
            roll = buffer.collect(runner, StudyActor(policy, a, M, K))
            obs.append(roll.obs)
            last_obs.append(runner.policy_input(runner.env_obs))
            rew.append(roll.rew)
            term.append(roll.terminated)
            actions.append(a)
            ret.append(discounted_returns(roll.rew, config.gamma, roll.done)[0])  # G from the first step, (n,)
    finally:
        venv.close()
    return StudyRollouts(config, torch.stack(obs), torch.stack(last_obs), torch.stack(rew), torch.stack(term),
                         torch.stack(actions), torch.stack(ret))


@dataclass
class AdvantageStudy:
    """Bias and variance of A_hat^lambda; S states, J actions, M rollouts per action, K for V^pi.

    Attributes:
        lambdas: (Λ,) the GAE lambdas.
        adv: (Λ, S, J, M) A_hat^lambda at the first step of every rollout from (s_i, a_ij).
        ret: (S, J, M) the discounted return of each of those rollouts.
        value_ret: (S, K) the discounted returns of the rollouts from s_i with a ~ pi.
        critic: (S,) V_phi(s_i).
    """

    lambdas: np.ndarray
    adv: np.ndarray
    ret: np.ndarray
    value_ret: np.ndarray
    critic: np.ndarray

    # -- the Monte-Carlo ground truth --------------------------------------------------------
    @property
    def q_true(self) -> np.ndarray:
        """Q^pi(s_i, a_ij), (S, J): mean return of the M rollouts from (s_i, a_ij)."""
        return self.ret.mean(-1)

    @property
    def v_true(self) -> np.ndarray:
        """V^pi(s_i), (S,): mean return of the K rollouts from s_i with a ~ pi."""
        return self.value_ret.mean(-1)

    @property
    def a_true(self) -> np.ndarray:
        """A^pi(s_i, a_ij) = Q^pi - V^pi, (S, J)."""
        return self.q_true - self.v_true[:, None]

    @property
    def critic_error(self) -> np.ndarray:
        """V_phi(s_i) - V^pi(s_i), (S,)."""
        return self.critic - self.v_true

    # -- bias and variance, per lambda --------------------------------------------------------
    @property
    def bias(self) -> np.ndarray:
        """E[A_hat] - A^pi, (Λ, S, J)."""
        return self.adv.mean(-1) - self.a_true[None]

    @property
    def action_bias(self) -> np.ndarray:
        """The bias minus its mean over the J actions at the same state, (Λ, S, J)."""
        b = self.bias
        return b - b.mean(-1, keepdims=True)

    @property
    def variance(self) -> np.ndarray:
        """Var[A_hat] over the M rollouts from each (s, a), (Λ, S, J)."""
        return self.adv.var(-1, ddof=1)

    def noise(self) -> tuple:
        """Monte-Carlo variances of the bias and action-bias estimates, each (Λ, S, J).

        The bias is estimated as mean_m (A_hat - G) + V^pi(s): A_hat and the return G come from
        the same rollout, so their common noise cancels. Its variance: Var_m[A_hat - G]/M +
        Var_k[G]/K. The action-dependent part subtracts the mean over the J actions of the same
        rollout index m (common random numbers): Var_m[d - mean_j d]/M, d = A_hat - G.
        """
        m, k = self.adv.shape[-1], self.value_ret.shape[-1]
        d = self.adv - self.ret[None]
        total = d.var(-1, ddof=1) / m + (self.value_ret.var(-1, ddof=1) / k)[None, :, None]
        action = (d - d.mean(2, keepdims=True)).var(-1, ddof=1) / m
        return total, action

    def summary(self) -> dict:
        """Per lambda, arrays (Λ,), over all (s, a):

        - ``bias_mean``: mean of E[A_hat] - A^pi;
        - ``bias_rms``, ``action_bias_rms``: root mean squares of the bias and of its
          action-dependent part, less the Monte-Carlo noise (E[b_hat^2] = b^2 + noise; floored at 0);
        - ``bias_se``, ``action_bias_se``: that noise, as a standard error (the resolution);
        - ``variance``: mean of Var[A_hat] at fixed (s, a);
        - ``advantage_rms``: the size of A^pi itself (the same for every lambda).
        """
        total, action = self.noise()
        corrected_rms = lambda b, n: np.sqrt(np.maximum((b**2).mean((1, 2)) - n.mean((1, 2)), 0.0))
        return {
            "lambda": self.lambdas,
            "bias_mean": self.bias.mean((1, 2)),
            "bias_rms": corrected_rms(self.bias, total),
            "bias_se": np.sqrt(total.mean((1, 2))),
            "action_bias_rms": corrected_rms(self.action_bias, action),
            "action_bias_se": np.sqrt(action.mean((1, 2))),
            "variance": self.variance.mean((1, 2)),
            "advantage_rms": np.full(len(self.lambdas), float(np.sqrt((self.a_true**2).mean()))),
        }
