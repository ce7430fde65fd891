"""Algorithm 1 of the paper: vanilla imitation learning (behaviour cloning), eq. (1) with MSE.

Pseudocode (paper, Algorithm 1)::

    given states S, expert actions A, a random network pi_theta_0, learning rate eta,
    batch size n, epochs K
    for k = 0, 1, ..., K-1:
        shuffle the data; draw minibatches of n pairs (s_i, a_i)
        J(theta_k) = 1/n sum_i (a_i - pi_theta(s_i))^2          # eq. (1), D = mean squared error
        theta_{k+1} = theta_k - eta grad J(theta_k)
    return pi_theta_K

The paper's loop takes one minibatch per k; we take every minibatch of the shuffled data per k
(one "epoch" = one pass), the usual meaning of an epoch. The update uses Adam (``optimizer``
selects plain SGD, the pseudocode's literal step).

A density for IBRL. Eq. (6) needs log pi_IL(a|s), so the clone must be a distribution, but the
MSE loss trains only its mean. After training we set its standard deviation, per action
component, to the root-mean-square residual of the clone on the demonstrations,
sigma_j = sqrt(mean_i (a_ij - mu_j(s_i))^2): the maximum-likelihood sigma of a Gaussian whose
mean is the clone (``std="fit"``, the default). The residuals are taken on the held-out
demonstrations when there are any: on the training pairs a network that memorises its inputs
(easy with random images) would report too small a sigma. ``std=<float>`` fixes it instead.

Symbols -> code: S, A: ``demos.obs``, ``demos.act``;  n: ``batch_size``;  K: ``epochs``;
eta: ``lr``;  J: ``loss``.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch

from igrl_edu.algorithms.config import (
    NetworkConfig,
    check_choice,
    check_instance,
    check_int,
    check_real,
    check_seed,
)
from igrl_edu.algorithms.env_adapters import EnvLike, make_vector_env
from igrl_edu.algorithms.runner import ExpertActor, ExpertStep, Runner
from igrl_edu.algorithms.training import TrainResult, keep_on_interrupt, progress, resolve_device, seed_everything
from igrl_edu.envs.experts import Expert
from igrl_edu.policies import GaussianPolicy, make_policy
from igrl_edu.seeding import reset_seeds

__all__ = ["ImitationConfig", "Demonstrations", "DemonstrationRecorder", "collect_demonstrations",
           "mse_loss", "fit_std", "train"]


@dataclass(frozen=True)
class ImitationConfig:
    """Algorithm 1's hyperparameters (the paper gives none for its IL run; these are ours)."""

    epochs: int = 50  # K: passes over the demonstrations
    batch_size: int = 64  # n: pairs per gradient step
    lr: float = 1e-3  # eta
    optimizer: str = "adam"  # "adam" or "sgd" (the pseudocode's plain step)
    weight_decay: float = 0.0  # L2 penalty
    val_fraction: float = 0.1  # share of demonstrations held out to measure generalisation
    std: Union[str, float] = "fit"  # sigma of pi_IL: "fit" (RMS residual, MLE) or a fixed value
    seed: int = 0  # the fit's one seed: the network's initialisation, the split and the shuffling come from its streams
    network: NetworkConfig = field(default_factory=NetworkConfig)  # the policy network (and device)

    def __post_init__(self):
        check_int(self, "epochs", 1)
        check_int(self, "batch_size", 1)
        check_real(self, "lr", 0.0, low_open=True)
        check_real(self, "weight_decay", 0.0)
        check_real(self, "val_fraction", 0.0, 1.0, high_open=True)
        check_choice(self, "optimizer", ("adam", "sgd"))
        if self.optimizer == "sgd" and not self.lr < 1.0:
            raise ValueError(f"ImitationConfig.lr (eta in Algorithm 1) must be < 1 for plain SGD; got {self.lr!r}")
        if self.std != "fit":
            try:
                check_real(self, "std", 0.0, low_open=True)
            except ValueError:
                raise ValueError(f"ImitationConfig.std must be 'fit' or a number > 0; got {self.std!r}") from None
        check_seed(self)
        check_instance(self, "network", NetworkConfig)


@dataclass
class Demonstrations:
    """Expert data: states S (M, *obs_shape) and actions A (M, act_dim), as float32 tensors.

    ``source`` says where they came from (the expert, how many steps and envs, the seed), for
    the record in a run's config.
    """

    obs: torch.Tensor
    act: torch.Tensor
    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box
    source: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return self.obs.shape[0]

    def __add__(self, other: "Demonstrations") -> "Demonstrations":
        """Aggregate two data sets (DAgger's D <- D u D_i)."""
        if tuple(other.obs.shape[1:]) != tuple(self.obs.shape[1:]):
            raise ValueError(f"cannot join demonstrations of observation shapes {tuple(self.obs.shape[1:])} "
                             f"and {tuple(other.obs.shape[1:])}")
        return Demonstrations(torch.cat([self.obs, other.obs]), torch.cat([self.act, other.act]),
                              self.observation_space, self.action_space, dict(self.source))


class DemonstrationRecorder:
    """A sink for ``ExpertActor`` steps: the states s_t and the expert's labels a*_t, per env."""

    def __init__(self):
        self.obs, self.labels, self.expert_acted, self.sent = [], [], [], []

    def add(self, t, x: torch.Tensor, step: ExpertStep, rew, terminated, truncated, info, active) -> None:
        self.obs.append(x.cpu().numpy().copy())
        self.labels.append(step.label)
        self.expert_acted.append(step.expert_acted)
        self.sent.append(step.env_action)

    def label_gap(self) -> float:
        """Mean |a*_t - a_t| (over steps and action components) between the expert's label and the
        action sent, at the steps the learner drove: how much the expert corrects the learner at
        the learner's own states (DAgger). NaN if the expert drove every step."""
        learner = ~np.asarray(self.expert_acted, dtype=bool)  # (T, N)
        if not learner.any():
            return float("nan")
        gap = np.abs(np.asarray(self.labels, dtype=np.float64) - np.asarray(self.sent, dtype=np.float64))
        return float(gap[learner].mean())

    def demonstrations(self, venv, n_steps: Optional[int] = None, source: Optional[dict] = None) -> Demonstrations:
        """The pairs, env after env (each env's steps in order), cut to ``n_steps`` pairs."""
        obs = np.stack(self.obs, axis=1)  # (N, T, *obs_shape)
        act = np.stack(self.labels, axis=1)  # (N, T, A)
        obs = obs.reshape(-1, *obs.shape[2:])[:n_steps]
        act = act.reshape(-1, act.shape[-1])[:n_steps]
        return Demonstrations(torch.from_numpy(np.ascontiguousarray(obs)), torch.from_numpy(np.ascontiguousarray(act)),
                              venv.single_observation_space, venv.single_action_space, dict(source or {}))


def collect_demonstrations(
    env: EnvLike,
    expert: Union[Expert, Sequence[Expert]],
    n_steps: int,
    seed: int = 0,
    exec_noise_std: float = 0.0,
    num_envs: int = 1,
    env_kwargs: Optional[dict] = None,
) -> Demonstrations:
    """Drive ``env`` with ``expert`` for ``n_steps`` pairs in all and record (s, expert action).

    Args:
        env: an id, an env or a SAME_STEP vector env (a given env is not closed); the expert
            reads each sub-env's ``unwrapped`` state.
        expert: ``expert(obs, env.unwrapped) -> action``, or one per sub-env.
        n_steps: number of pairs to record (episodes restart as needed).
        seed: the run's seed: the reset seed of each env comes from its ``"demonstrations"``
            stream (env i: ``seeding.reset_seeds(seed, "demonstrations", N)[i]``), the execution
            noise from its ``"execution_noise"`` stream.
        exec_noise_std: Gaussian noise added to the action that is EXECUTED, while the clean
            expert action is recorded as the label (DART-style noise injection): it widens the
            states the demonstrations cover.
        num_envs, env_kwargs: as for the trainers (ids only).
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1; got {n_steps!r}")
    venv = make_vector_env(env, num_envs, env_kwargs)
    try:
        runner = Runner(venv)
        runner.reset(seed=reset_seeds(seed, "demonstrations", venv.num_envs))
        recorder = DemonstrationRecorder()
        per_env = -(-int(n_steps) // venv.num_envs)  # ceil
        runner.run(ExpertActor(expert, exec_noise_std, seed=seed), recorder, n_steps=per_env)
        source = {"expert": _name(expert), "pairs": int(n_steps), "num_envs": venv.num_envs, "seed": seed,
                  "exec_noise_std": float(exec_noise_std)}
        return recorder.demonstrations(venv, int(n_steps), source)
    finally:
        if isinstance(env, str):
            venv.close()


def _name(expert) -> str:
    first = expert[0] if isinstance(expert, (list, tuple)) else expert
    return getattr(first, "name", None) or type(first).__name__


def mse_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. (1) with D = MSE: J = 1/n sum_i ||a_i - pi_theta(s_i)||^2 / A (mean over components too)."""
    return ((target - pred) ** 2).mean()


@torch.no_grad()
def fit_std(policy: GaussianPolicy, x: torch.Tensor, act: torch.Tensor, batch: int = 1000, floor: float = 1e-3) -> torch.Tensor:
    """sigma_j = sqrt(mean_i (a_ij - mu_j(x_i))^2), the MLE std of a Gaussian around the clone.

    ``x`` are network inputs (``policy.normalize(obs)``), ``act`` the expert's actions.
    """
    device = policy.log_std.device
    sq = torch.zeros(act.shape[1], device=device)
    for lo in range(0, x.shape[0], batch):
        mu = policy(x[lo : lo + batch].to(device))
        sq += ((act[lo : lo + batch].to(device) - mu) ** 2).sum(0)
    return (sq / x.shape[0]).sqrt().clamp_min(floor)


def train(
    demos: Demonstrations,
    config: ImitationConfig = ImitationConfig(),
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = False,
    desc: str = "Imitation",
) -> TrainResult:
    """Algorithm 1: fit pi_theta's mean to the expert's actions by MSE, then set its std.

    Returns:
        ``TrainResult`` with ``history`` rows: epoch, train_loss, val_loss (NaN without a
        validation split), mean_action (the clone's clipped mean over the training states),
        wall_time. ``result.policy.std`` is the fitted (or fixed) sigma.
    """
    if type(config) is not ImitationConfig:
        raise TypeError(f"imitation.train takes an ImitationConfig; got {type(config).__name__}")
    if not isinstance(demos, Demonstrations) or len(demos) < 1:
        raise ValueError(f"imitation.train needs a non-empty Demonstrations; got {demos!r:.80}")
    net = config.network
    device = resolve_device(net.device)
    gen = seed_everything(config.seed)
    if policy is None:
        policy = make_policy(demos.observation_space, demos.action_space, net.arch, net.hidden, net.activation,
                             net.init_log_std, net.obs_norm)
    else:
        policy = copy.deepcopy(policy)
    policy.to(device)
    perm = torch.randperm(len(demos), generator=gen)
    n_val = int(round(config.val_fraction * len(demos)))
    val_idx, train_idx = perm[:n_val], perm[n_val:]
    if policy.obs_norm is not None:
        # The inputs' statistics come from the training demonstrations, once, and stay fixed.
        policy.obs_norm.update(demos.obs[train_idx].to(device))
    # x = normalize(s): what the network reads (s itself without obs_norm)
    with torch.no_grad():
        x_all = policy.normalize(demos.obs.to(device))
    obs, act = x_all[train_idx], demos.act[train_idx].to(device)
    val_obs, val_act = x_all[val_idx], demos.act[val_idx].to(device)
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    if config.optimizer == "adam":
        optimizer = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay, foreach=True)
    else:
        optimizer = torch.optim.SGD(params, lr=config.lr, weight_decay=config.weight_decay)
    result = TrainResult(policy=policy, config=config, held_out=val_idx)
    start = time.perf_counter()

    with keep_on_interrupt(result, stage="cloning"):
        for k in progress(config.epochs, desc, quiet):
            policy.train()
            order = torch.randperm(obs.shape[0], generator=gen)  # shuffle data
            total, count = 0.0, 0
            for lo in range(0, obs.shape[0], config.batch_size):
                idx = order[lo : lo + config.batch_size]  # n samples (s_i, a_i)
                loss = mse_loss(policy(obs[idx]), act[idx])  # J(theta_k), eq. (1)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()  # theta_{k+1} = theta_k - eta grad J
                total += float(loss.detach()) * idx.numel()
                count += idx.numel()
            policy.eval()
            with torch.no_grad():
                val_loss = float(mse_loss(policy(val_obs), val_act)) if n_val else float("nan")
                mean_action = policy.clip(policy(obs[:1000])).mean(0).tolist()
            result.history.append({
                "epoch": k,
                "train_loss": total / count,
                "val_loss": val_loss,
                "mean_action": mean_action,
                "wall_time": time.perf_counter() - start,
            })
    policy.eval()
    # pi_IL must be a density (eq. 6): set sigma after the mean is trained
    fit_obs, fit_act = (val_obs, val_act) if n_val else (obs, act)
    sigma = fit_std(policy, fit_obs, fit_act) if config.std == "fit" else torch.full((policy.spec["act_dim"],), float(config.std))
    with torch.no_grad():
        policy.log_std.copy_(sigma.log())
    return result
