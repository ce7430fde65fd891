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
component, by one of two rules stated in advance (``ImitationConfig.std``):

- ``"fit"`` (the default): the root-mean-square residual of the clone on held-out
  demonstrations, r_j = sqrt(mean_i (a_ij - mu_j(s_i))^2), the maximum-likelihood sigma of a
  Gaussian whose mean is the clone (``fit_std``). On the training pairs a network that
  memorises its inputs (easy with random images) would report too small a sigma.
- ``"calibrated"``: sigma_j = sqrt(sigma_DART^2 + r_j^2) (``calibrated_std``), the spread of
  the actions the demonstrator EXECUTED around the clone's mean, when the demonstrations were
  driven with DART noise (Laskey et al. 2017: the executed action is the clean label plus
  N(0, sigma_DART^2), the label stays clean): executed - mu = (label - mu) + noise, and the
  two parts are independent. With clean demonstrations it is ``"fit"``. How much noise:
  ``dart_noise_std``, the size of a clean clone's own held-out error (DART's choice).

Either way sigma_j is at least ``std_floor`` (per component). A clean expert can make the
residual of a component vanish (a brake it never uses): a Gaussian of sigma -> 0 there makes
eq. (6)'s bonus diverge for any pi_theta that is not exactly the clone, so the floor is part of
the rule, not a detail. ``std=<float>`` fixes sigma instead.

Which demonstrations are "held out". Neighbouring frames of one episode are nearly the same
frame: holding out random pairs (``val_split="pairs"``) measures the residual on frames the
network has all but seen. ``val_split="episodes"`` holds out whole episodes, and
``train(..., held_out=...)`` takes a separate set (e.g. episodes from other spawn points) to
fit sigma on.

Symbols -> code: S, A: ``demos.obs``, ``demos.act``;  n: ``batch_size``;  K: ``epochs``;
eta: ``lr``;  J: ``loss``.
"""
from __future__ import annotations

import copy
import math
import numbers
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
           "mse_loss", "fit_std", "calibrated_std", "dart_noise_std", "train"]

#: The rules for the clone's sigma (besides a fixed number): see the module docstring.
STD_RULES = ("fit", "calibrated")
#: How the held-out share of the demonstrations is drawn.
VAL_SPLITS = ("pairs", "episodes")


@dataclass(frozen=True)
class ImitationConfig:
    """Algorithm 1's hyperparameters (the paper gives none for its IL run; these are ours)."""

    epochs: int = 50  # K: passes over the demonstrations
    batch_size: int = 64  # n: pairs per gradient step
    lr: float = 1e-3  # eta
    optimizer: str = "adam"  # "adam" or "sgd" (the pseudocode's plain step)
    weight_decay: float = 0.0  # L2 penalty
    val_fraction: float = 0.1  # share of demonstrations held out to measure generalisation (and fit sigma on)
    val_split: str = "pairs"  # what is held out: "pairs" (random pairs) or "episodes" (whole episodes,
    # at least one: frames of one episode are near copies of each other)
    std: Union[str, float] = "fit"  # sigma of pi_IL: "fit" (held-out RMS residual, MLE), "calibrated"
    # (sqrt(sigma_DART^2 + residual^2), the spread of the executed actions) or a fixed value
    std_floor: Union[float, Sequence[float]] = 1e-3  # lower bound on sigma of pi_IL: one number, or one per action component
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
        check_choice(self, "val_split", VAL_SPLITS)
        if self.std not in STD_RULES:
            try:
                check_real(self, "std", 0.0, low_open=True)
            except ValueError:
                raise ValueError(f"ImitationConfig.std must be one of {STD_RULES} or a number > 0; got {self.std!r}") from None
        floor = self.std_floor
        floors = floor if isinstance(floor, (tuple, list)) else (floor,)
        if not floors or not all(isinstance(f, numbers.Real) and not isinstance(f, bool) and math.isfinite(f) and f > 0
                                 for f in floors):
            raise ValueError("ImitationConfig.std_floor must be a number > 0 or a tuple of them (one per action "
                             f"component); got {floor!r}")
        object.__setattr__(self, "std_floor", tuple(float(f) for f in floor) if isinstance(floor, (tuple, list)) else float(floor))
        check_seed(self)
        check_instance(self, "network", NetworkConfig)


@dataclass
class Demonstrations:
    """Expert data: states S (M, *obs_shape) and actions A (M, act_dim), as float32 tensors.

    ``source`` says where they came from (the expert, how many steps and envs, the seed, the
    DART noise ``exec_noise_std``), for the record in a run's config. ``episode`` (M,) int64,
    where known, numbers the episode each pair belongs to (0, 1, ...): what an episode-wise
    held-out split needs.
    """

    obs: torch.Tensor
    act: torch.Tensor
    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box
    source: dict = field(default_factory=dict)
    episode: Optional[torch.Tensor] = None

    def __len__(self) -> int:
        return self.obs.shape[0]

    @property
    def exec_noise_std(self) -> float:
        """sigma_DART: the std of the noise on the executed actions (0 for clean demonstrations)."""
        return float(self.source.get("exec_noise_std", 0.0))

    def __add__(self, other: "Demonstrations") -> "Demonstrations":
        """Aggregate two data sets (DAgger's D <- D u D_i); the other's episodes are numbered after ours."""
        if tuple(other.obs.shape[1:]) != tuple(self.obs.shape[1:]):
            raise ValueError(f"cannot join demonstrations of observation shapes {tuple(self.obs.shape[1:])} "
                             f"and {tuple(other.obs.shape[1:])}")
        episode = None
        if self.episode is not None and other.episode is not None:
            first = int(self.episode.max()) + 1 if len(self) else 0
            episode = torch.cat([self.episode, other.episode + first])
        return Demonstrations(torch.cat([self.obs, other.obs]), torch.cat([self.act, other.act]),
                              self.observation_space, self.action_space, dict(self.source), episode)

    def subset(self, idx: torch.Tensor) -> "Demonstrations":
        """The pairs at ``idx`` (their episode numbers kept)."""
        episode = None if self.episode is None else self.episode[idx]
        return Demonstrations(self.obs[idx], self.act[idx], self.observation_space, self.action_space,
                              dict(self.source), episode)


class DemonstrationRecorder:
    """A sink for ``ExpertActor`` steps: the states s_t and the expert's labels a*_t, per env."""

    def __init__(self):
        self.obs, self.labels, self.expert_acted, self.sent, self.episodes = [], [], [], [], []
        self._episode: Optional[np.ndarray] = None  # (N,) the running episode's number in each env

    def add(self, t, x: torch.Tensor, step: ExpertStep, rew, terminated, truncated, info, active) -> None:
        self.obs.append(x.cpu().numpy().copy())
        self.labels.append(step.label)
        self.expert_acted.append(step.expert_acted)
        self.sent.append(step.env_action)
        if self._episode is None:
            self._episode = np.zeros(len(step.label), dtype=np.int64)
        self.episodes.append(self._episode.copy())
        self._episode += np.asarray(terminated) | np.asarray(truncated)  # the next step starts a new episode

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
        per_env = np.stack(self.episodes, axis=1)  # (N, T): episode number within each env
        episode = (np.arange(per_env.shape[0])[:, None] * (per_env.max() + 1) + per_env).reshape(-1)[:n_steps]
        episode = np.unique(episode, return_inverse=True)[1].reshape(-1)  # numbered 0, 1, ... env after env
        obs = obs.reshape(-1, *obs.shape[2:])[:n_steps]
        act = act.reshape(-1, act.shape[-1])[:n_steps]
        return Demonstrations(torch.from_numpy(np.ascontiguousarray(obs)), torch.from_numpy(np.ascontiguousarray(act)),
                              venv.single_observation_space, venv.single_action_space, dict(source or {}),
                              torch.from_numpy(episode.astype(np.int64)))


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
def fit_std(policy: GaussianPolicy, x: torch.Tensor, act: torch.Tensor, batch: int = 1000,
            floor: Union[float, torch.Tensor] = 1e-3) -> torch.Tensor:
    """sigma_j = max(floor_j, sqrt(mean_i (a_ij - mu_j(x_i))^2)), the MLE std of a Gaussian around the clone.

    ``x`` are network inputs (``policy.normalize(obs)``), ``act`` the expert's actions; ``floor``
    a number or one per component (``ImitationConfig.std_floor``; 0 gives the bare residual).
    """
    device = policy.log_std.device
    sq = torch.zeros(act.shape[1], device=device)
    for lo in range(0, x.shape[0], batch):
        mu = policy(x[lo : lo + batch].to(device))
        sq += ((act[lo : lo + batch].to(device) - mu) ** 2).sum(0)
    return (sq / x.shape[0]).sqrt().clamp_min(torch.as_tensor(floor, device=device))


def calibrated_std(residual_rms: torch.Tensor, exec_noise_std: float, floor: Union[float, torch.Tensor] = 0.0) -> torch.Tensor:
    """sigma_j = max(floor_j, sqrt(sigma_DART^2 + r_j^2)): the spread of the executed actions around the clone.

    Args:
        residual_rms: r_j, the clone's RMS residual per component on held-out demonstrations (A,).
        exec_noise_std: sigma_DART, the std of the noise that was added to the executed action.
        floor: the lower bound, a number or (A,).

    >>> calibrated_std(torch.tensor([0.3, 0.0]), 0.4)
    tensor([0.5000, 0.4000])
    """
    if not exec_noise_std >= 0:
        raise ValueError(f"exec_noise_std (sigma_DART) must be >= 0; got {exec_noise_std!r}")
    sigma = (residual_rms**2 + float(exec_noise_std) ** 2).sqrt()
    return sigma.clamp_min(torch.as_tensor(floor, dtype=sigma.dtype, device=sigma.device))


def dart_noise_std(residual_rms: torch.Tensor) -> float:
    """sigma_DART for new demonstrations: the RMS over components of a clone's held-out residual r_j.

    DART's choice (Laskey et al. 2017): inject noise of the size of the learner's own error, so
    that the demonstrations show the states the learner's mistakes lead to, and how the expert
    recovers from them. One number, sqrt(mean_j r_j^2), because the execution noise is the same on
    every component (``exec_noise_std``).

    >>> round(dart_noise_std(torch.tensor([0.1, 0.0, 0.2])), 4)
    0.1291
    """
    return float(residual_rms.double().pow(2).mean().sqrt())


def held_out_split(demos: Demonstrations, config: "ImitationConfig", generator: torch.Generator) -> tuple:
    """(validation indices, training indices) of ``demos`` as ``config.val_split`` says.

    "pairs": ``round(val_fraction * M)`` random pairs. "episodes": whole episodes in random
    order until ``val_fraction`` of the pairs are held out, at least one episode (and at least
    one left to train on) when ``val_fraction > 0``.
    """
    perm = torch.randperm(len(demos), generator=generator)
    if config.val_split == "pairs" or config.val_fraction == 0:
        n_val = int(round(config.val_fraction * len(demos)))
        return perm[:n_val], perm[n_val:]
    if demos.episode is None:
        raise ValueError("ImitationConfig.val_split='episodes' needs demonstrations that number their episodes "
                         "(Demonstrations.episode, recorded by collect_demonstrations)")
    ids = torch.unique(demos.episode)
    if len(ids) < 2:
        raise ValueError(f"ImitationConfig.val_split='episodes' needs at least 2 episodes; the demonstrations have {len(ids)}")
    order = ids[torch.randperm(len(ids), generator=generator)]
    sizes = torch.stack([(demos.episode == e).sum() for e in order])
    # the fewest leading episodes that hold out val_fraction of the pairs, between 1 and all but one
    target = torch.tensor([config.val_fraction * len(demos)], dtype=torch.float64)
    n_episodes = int(torch.searchsorted(sizes.cumsum(0).double(), target).clamp(0, len(ids) - 2)) + 1
    val = torch.isin(demos.episode, order[:n_episodes])
    return perm[val[perm]], perm[~val[perm]]


def train(
    demos: Demonstrations,
    config: ImitationConfig = ImitationConfig(),
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = False,
    desc: str = "Imitation",
    *,
    held_out: Optional[Demonstrations] = None,
) -> TrainResult:
    """Algorithm 1: fit pi_theta's mean to the expert's actions by MSE, then set its std.

    sigma's residuals come from ``held_out`` when given (demonstrations the clone never trains
    on, e.g. from other spawn points), else from the held-out share of ``demos``
    (``val_fraction``, ``val_split``), else from the training pairs; ``config.std`` says which
    rule turns them into sigma (module docstring).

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
    val_idx, train_idx = held_out_split(demos, config, gen)
    n_val = len(val_idx)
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
    # pi_IL must be a density (eq. 6): set sigma after the mean is trained, from held-out residuals
    fit_obs, fit_act = _held_out_pairs(policy, demos, held_out, (val_obs, val_act) if n_val else (obs, act))
    floor = _floor(config, policy)
    if config.std == "fit":  # sigma_j = max(floor_j, r_j)
        sigma = fit_std(policy, fit_obs, fit_act, floor=floor)
    elif config.std == "calibrated":  # sigma_j = max(floor_j, sqrt(sigma_DART^2 + r_j^2))
        sigma = calibrated_std(fit_std(policy, fit_obs, fit_act, floor=0.0), demos.exec_noise_std, floor)
    else:
        sigma = torch.full((policy.spec["act_dim"],), float(config.std))
    with torch.no_grad():
        policy.log_std.copy_(sigma.log())
    return result


def _floor(config: ImitationConfig, policy: GaussianPolicy) -> torch.Tensor:
    """``config.std_floor`` as a tensor of one or ``act_dim`` components, on the policy's device."""
    act_dim = policy.spec["act_dim"]
    floor = torch.as_tensor(config.std_floor, dtype=torch.float32, device=policy.log_std.device)
    if floor.numel() not in (1, act_dim):
        raise ValueError(f"ImitationConfig.std_floor has {floor.numel()} components; the actions have {act_dim}")
    return floor


def _held_out_pairs(policy: GaussianPolicy, demos: Demonstrations, held_out: Optional[Demonstrations],
                    split: tuple) -> tuple:
    """The (inputs, labels) sigma is fitted on: ``held_out``'s when given, else ``split``'s."""
    if held_out is None:
        return split
    if tuple(held_out.obs.shape[1:]) != tuple(demos.obs.shape[1:]) or held_out.act.shape[1:] != demos.act.shape[1:]:
        raise ValueError(f"held_out demonstrations of shapes {tuple(held_out.obs.shape[1:])} (observations) and "
                         f"{tuple(held_out.act.shape[1:])} (actions) do not match the training ones "
                         f"({tuple(demos.obs.shape[1:])}, {tuple(demos.act.shape[1:])})")
    with torch.no_grad():
        return policy.normalize(held_out.obs.to(policy.log_std.device)), held_out.act
