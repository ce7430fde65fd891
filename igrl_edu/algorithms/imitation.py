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

import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch

from igrl_edu.algorithms.training import (
    TrainResult,
    check_integers,
    check_positive,
    check_unit_interval,
    keep_on_interrupt,
    progress,
    resolve_device,
    seed_everything,
)
from igrl_edu.policies import GaussianPolicy, make_policy

#: An expert: (observation, unwrapped env) -> action of shape (A,).
Expert = Callable[[np.ndarray, gym.Env], np.ndarray]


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
    arch: str = "auto"  # "mlp", "cil", "small_cnn" or "auto"
    hidden: Sequence[int] = (64, 64, 64)  # MLP hidden sizes (the paper's 4-layer MLP)
    activation: str = "tanh"  # MLP nonlinearity
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self):
        check_integers(self, ("epochs", "batch_size"))
        check_positive("ImitationConfig.lr", self.lr)
        check_positive("ImitationConfig.weight_decay", self.weight_decay, allow_zero=True)
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"ImitationConfig.val_fraction must be in [0, 1); got {self.val_fraction!r}")
        if self.optimizer not in ("adam", "sgd"):
            raise ValueError(f"ImitationConfig.optimizer must be 'adam' or 'sgd'; got {self.optimizer!r}")
        if self.optimizer == "sgd":
            check_unit_interval("ImitationConfig.lr (eta in Algorithm 1)", self.lr, closed=False)
        if not (self.std == "fit" or (isinstance(self.std, (int, float)) and self.std > 0)):
            raise ValueError(f"ImitationConfig.std must be 'fit' or a float > 0; got {self.std!r}")
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"ImitationConfig.device must be 'cpu' or 'cuda'; got {self.device!r}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))


@dataclass
class Demonstrations:
    """Expert data: states S (M, *obs_shape) and actions A (M, act_dim), as float32 tensors."""

    obs: torch.Tensor
    act: torch.Tensor
    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box

    def __len__(self) -> int:
        return self.obs.shape[0]


def collect_demonstrations(
    env: gym.Env,
    expert: Expert,
    n_steps: int,
    seed: int = 0,
    exec_noise_std: float = 0.0,
    reset_options: Optional[dict] = None,
) -> Demonstrations:
    """Drive ``env`` with ``expert`` for ``n_steps`` steps and record (s, expert action) pairs.

    Args:
        env: a gymnasium env (not vectorised); the expert reads ``env.unwrapped``.
        expert: ``expert(obs, env.unwrapped) -> action``.
        n_steps: number of pairs to record (episodes restart as needed).
        seed: seeds the first reset (later resets continue the env's generator).
        exec_noise_std: Gaussian noise added to the action that is EXECUTED, while the clean
            expert action is recorded as the label (DART-style noise injection): it widens the
            states the demonstrations cover.
        reset_options: passed to every ``reset`` (e.g. ``{"spawn_index": 0}``).
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1; got {n_steps}")
    rng = np.random.default_rng(seed)
    obs_buf, act_buf = [], []
    obs, _ = env.reset(seed=seed, options=reset_options)
    while len(obs_buf) < n_steps:
        action = np.asarray(expert(obs, env.unwrapped), dtype=np.float32)
        obs_buf.append(np.asarray(obs, dtype=np.float32))
        act_buf.append(action)
        executed = action + exec_noise_std * rng.standard_normal(action.shape) if exec_noise_std > 0 else action
        obs, _, terminated, truncated, _ = env.step(np.clip(executed, env.action_space.low, env.action_space.high))
        if terminated or truncated:
            obs, _ = env.reset(options=reset_options)
    return Demonstrations(
        torch.as_tensor(np.stack(obs_buf)), torch.as_tensor(np.stack(act_buf)), env.observation_space, env.action_space
    )


def mse_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. (1) with D = MSE: J = 1/n sum_i ||a_i - pi_theta(s_i)||^2 / A (mean over components too)."""
    return ((target - pred) ** 2).mean()


@torch.no_grad()
def fit_std(policy: GaussianPolicy, obs: torch.Tensor, act: torch.Tensor, batch: int = 1000, floor: float = 1e-3) -> torch.Tensor:
    """sigma_j = sqrt(mean_i (a_ij - mu_j(s_i))^2), the MLE std of a Gaussian around the clone."""
    device = policy.log_std.device
    sq = torch.zeros(act.shape[1], device=device)
    for lo in range(0, obs.shape[0], batch):
        mu = policy(obs[lo : lo + batch].to(device))
        sq += ((act[lo : lo + batch].to(device) - mu) ** 2).sum(0)
    return (sq / obs.shape[0]).sqrt().clamp_min(floor)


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
    device = resolve_device(config.device)
    gen = seed_everything(config.seed)
    if policy is None:
        policy = make_policy(demos.observation_space, demos.action_space, config.arch, config.hidden, config.activation)
    policy.to(device)
    perm = torch.randperm(len(demos), generator=gen)
    n_val = int(round(config.val_fraction * len(demos)))
    val_idx, train_idx = perm[:n_val], perm[n_val:]
    obs, act = demos.obs[train_idx], demos.act[train_idx]
    params = [p for name, p in policy.named_parameters() if name != "log_std"]
    if config.optimizer == "adam":
        optimizer = torch.optim.Adam(params, lr=config.lr, weight_decay=config.weight_decay, foreach=True)
    else:
        optimizer = torch.optim.SGD(params, lr=config.lr, weight_decay=config.weight_decay)
    result = TrainResult(policy=policy, config=config)
    start = time.perf_counter()

    with keep_on_interrupt(result):
        for k in progress(config.epochs, desc, quiet):
            policy.train()
            order = torch.randperm(obs.shape[0], generator=gen)  # shuffle data
            total, count = 0.0, 0
            for lo in range(0, obs.shape[0], config.batch_size):
                idx = order[lo : lo + config.batch_size]  # n samples (s_i, a_i)
                loss = mse_loss(policy(obs[idx].to(device)), act[idx].to(device))  # J(theta_k), eq. (1)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()  # theta_{k+1} = theta_k - eta grad J
                total += float(loss.detach()) * idx.numel()
                count += idx.numel()
            policy.eval()
            with torch.no_grad():
                val_loss = (
                    float(mse_loss(policy(demos.obs[val_idx].to(device)), demos.act[val_idx].to(device)))
                    if n_val else float("nan")
                )
                mean_action = policy.clip(policy(obs[:1000].to(device))).mean(0).tolist()
            result.history.append({
                "epoch": k,
                "train_loss": total / count,
                "val_loss": val_loss,
                "mean_action": mean_action,
                "wall_time": time.perf_counter() - start,
            })
    policy.eval()
    # pi_IL must be a density (eq. 6): set sigma after the mean is trained
    fit_obs, fit_act = (demos.obs[val_idx], demos.act[val_idx]) if n_val else (obs, act)
    sigma = fit_std(policy, fit_obs, fit_act) if config.std == "fit" else torch.full((policy.spec["act_dim"],), float(config.std))
    with torch.no_grad():
        policy.log_std.copy_(sigma.log())
    return result
