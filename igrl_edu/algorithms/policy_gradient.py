"""Algorithm 2 of the paper: on-policy, finite-horizon policy gradient (eq. 2-3).

Objective (eq. 2): maximise J(theta) = E_{tau ~ q_pi_theta}[ sum_t r(s_t, a_t) ].
Gradient (eq. 3):  grad J(theta) = E[ Psi_t * grad log pi_theta(a_t | s_t) ].

Pseudocode (paper, Algorithm 2)::

    for k = 0, 1, ..., K-1:
        s_0 ~ p_0(s_0)                                      # sample a starting state
        for i = 0, ..., T-1:
            a_i ~ pi_theta_k(a_i | s_i)                     # generate predictions from the policy
            r_i = r(s_i, a_i)                               # reward of the predicted action
            s_{i+1} ~ p(s_{i+1} | s_i, a_i)                 # transition
        grad J(theta_k) = E[ Psi_t grad log pi_theta(a_t|s_t) ]   # eq. (3)
        theta_{k+1} = theta_k + eta grad J(theta_k)          # one ascent step
    return pi_theta_K

The choice of Psi_t (``PGConfig.psi``):

- ``"total"``: the total reward of the trajectory, sum_t r_t (eq. 2's sum, REINFORCE);
- ``"reward_to_go"``: sum_{k>=t} gamma^(k-t) r_k, only the rewards after the action;
- ``"baseline"``: reward-to-go minus a learned V(s_t) (fitted by regression each epoch).

All three give unbiased gradients (for gamma = 1); they differ in variance, which is what
lesson 03 measures. The rollout restarts at s_0 ~ p_0 every epoch, as the pseudocode does, and
steps that end an episode early (termination or time limit) start a new trajectory. The envs
are seeded once, at the first reset; every later start state is a fresh draw.

Symbols -> code: K: ``epochs``; T: ``steps_per_epoch``; eta: ``lr``; Psi_t: ``psi``.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
import torch

from igrl_edu.algorithms.config import (
    NetworkConfig,
    check_choice,
    check_config,
    check_instance,
    check_int,
    check_real,
    check_seed,
)
from igrl_edu.algorithms.core import discounted_returns, episode_totals, policy_gradient_loss
from igrl_edu.algorithms.rollout import Rollout, RolloutBuffer
from igrl_edu.algorithms.env_adapters import EnvLike, check_box_spaces, check_policy_fits, make_vector_env
from igrl_edu.algorithms.runner import PolicyActor, Runner
from igrl_edu.algorithms.training import TrainResult, keep_on_interrupt, policy_for, progress, resolve_device, seed_everything
from igrl_edu.seeding import reset_seeds
from igrl_edu.policies import GaussianPolicy, ValueFunction, make_value

PSI_CHOICES = ("total", "reward_to_go", "baseline")


@dataclass(frozen=True)
class PGConfig:
    """Algorithm 2's hyperparameters."""

    epochs: int = 100  # K
    steps_per_epoch: int = 1000  # T: trajectory length per epoch, all envs together (paper: 1000)
    num_envs: int = 1  # environments stepped in lockstep
    lr: float = 1e-2  # eta: Adam step size for the policy
    gamma: float = 1.0  # discount of the reward-to-go (eq. 2 is undiscounted: 1.0)
    psi: str = "baseline"  # Psi_t of eq. (3): "total", "reward_to_go" or "baseline"
    vf_lr: float = 1e-3  # Adam step size of the baseline V(s)
    vf_iters: int = 20  # regression steps of V per epoch (psi="baseline")
    seed: int = 0  # the run's one seed: every stream (init, actions, env resets) comes from it (igrl_edu.seeding)
    network: NetworkConfig = field(default_factory=NetworkConfig)  # policy (and baseline) network, device

    def __post_init__(self):
        for name in ("epochs", "steps_per_epoch", "num_envs", "vf_iters"):
            check_int(self, name, 1)
        if self.steps_per_epoch % self.num_envs:
            raise ValueError(f"PGConfig.steps_per_epoch must be a multiple of num_envs; got {self.steps_per_epoch}, {self.num_envs}")
        check_choice(self, "psi", PSI_CHOICES)
        check_real(self, "lr", 0.0, low_open=True)
        check_real(self, "vf_lr", 0.0, low_open=True)
        check_real(self, "gamma", 0.0, 1.0)
        check_seed(self)
        check_instance(self, "network", NetworkConfig)


def trajectory_ends(roll: Rollout) -> torch.Tensor:
    """Where a trajectory ends: episode ends, and the epoch's last step (the finite horizon T)."""
    done = roll.done.clone()
    done[-1] = True
    return done


def psi_weights(roll: Rollout, psi: str, gamma: float, returns_fn: Callable = discounted_returns) -> torch.Tensor:
    """Psi_t for every step of a rollout, shape (T, N).

    ``"baseline"`` subtracts the V(x_t) recorded in the rollout. ``returns_fn`` computes the
    discounted reward-to-go (``core.discounted_returns``; an exercise passes its own).
    """
    done = trajectory_ends(roll)
    if psi == "total":
        return episode_totals(roll.rew, done)
    rtg = returns_fn(roll.rew, gamma, done)
    return rtg - roll.val if psi == "baseline" else rtg


def gradient_estimate(policy: GaussianPolicy, roll: Rollout, psi: torch.Tensor) -> torch.Tensor:
    """The eq. (3) estimate of grad J as one flat vector (for measuring its variance)."""
    policy.zero_grad(set_to_none=True)
    logp = policy.log_prob(roll.obs.flatten(0, 1), roll.act.flatten(0, 1))
    (-policy_gradient_loss(logp, psi.flatten())).backward()
    return torch.cat([p.grad.flatten() for p in policy.parameters() if p.grad is not None])


def train(
    env: EnvLike,
    config: PGConfig = PGConfig(),
    policy: Optional[GaussianPolicy] = None,
    env_kwargs: Optional[dict] = None,
    quiet: bool = False,
    desc: str = "Policy gradient",
    *,
    returns_fn: Callable = discounted_returns,
) -> TrainResult:
    """Algorithm 2 with the chosen Psi_t; one policy-gradient step per epoch.

    Args:
        env, env_kwargs: the task (an id with keyword arguments, an Env or a vector env).
        config: ``PGConfig``.
        policy: start from (a copy of) this policy; a new one otherwise.
        returns_fn: ``(rew, gamma, done) -> reward-to-go`` (``core.discounted_returns``).

    Returns:
        ``TrainResult``; ``history`` rows: epoch, env_steps, reward_per_step, episode_return,
        episodes, mean_action, policy_std, policy_loss, value_loss (baseline only), grad_norm,
        wall_time.
    """
    check_config(config, PGConfig, "policy_gradient.train")
    device = resolve_device(config.network.device)
    seed_everything(config.seed)
    venv = make_vector_env(env, config.num_envs, env_kwargs)
    owns_env = isinstance(env, str)
    check_box_spaces(venv)
    policy = policy_for(venv, config.network) if policy is None else copy.deepcopy(policy)
    check_policy_fits(policy, venv)
    policy.to(device).eval()
    value_fn: Optional[ValueFunction] = make_value(policy).to(device).eval() if config.psi == "baseline" else None
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr, foreach=True)
    vf_optimizer = torch.optim.Adam(value_fn.parameters(), lr=config.vf_lr, foreach=True) if value_fn is not None else None
    runner = Runner(venv, policy.obs_norm, device)
    actor = PolicyActor(policy, value_fn)
    buffer = RolloutBuffer(config.steps_per_epoch // config.num_envs, venv.num_envs, venv.single_observation_space.shape,
                           venv.single_action_space.shape[0], value_fn, device=device)
    result = TrainResult(policy=policy, config=config, value_fn=value_fn)
    start = time.perf_counter()

    with keep_on_interrupt(result):
        for k in progress(config.epochs, desc, quiet):
            # line 3: s_0 ~ p_0(s_0), a fresh start every epoch (seeded once, at the first)
            runner.reset(seed=reset_seeds(config.seed, "env_resets", venv.num_envs) if k == 0 else None)
            # lines 4-8: run pi_theta_k for T steps
            roll = buffer.collect(runner, actor, update_obs_norm=policy.obs_norm is not None)
            # line 9: Psi_t and the eq. (3) gradient
            psi = psi_weights(roll, config.psi, config.gamma, returns_fn)
            b_obs, b_act = roll.obs.flatten(0, 1), roll.act.flatten(0, 1).to(device)
            loss = policy_gradient_loss(policy.log_prob(b_obs, b_act), psi.flatten().to(device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = float(torch.sqrt(sum((p.grad**2).sum() for p in policy.parameters() if p.grad is not None)))
            optimizer.step()  # line 10: theta_{k+1} = theta_k + eta grad J (ascent = descent on -J)
            value_loss = float("nan")
            if value_fn is not None:
                # the baseline: regress V(x_t) on the reward-to-go
                target = returns_fn(roll.rew, config.gamma, trajectory_ends(roll)).flatten().to(device)
                for _ in range(config.vf_iters):
                    v_loss = ((value_fn(b_obs) - target) ** 2).mean()
                    vf_optimizer.zero_grad(set_to_none=True)
                    v_loss.backward()
                    vf_optimizer.step()
                value_loss = float(v_loss.detach())
            result.history.append({
                "epoch": k,
                "env_steps": runner.env_steps,
                "reward_per_step": float(roll.rew.mean()),
                "episode_return": float(np.mean(roll.episode_returns)) if roll.episode_returns else float("nan"),
                "episodes": len(roll.episode_returns),
                "mean_action": roll.mean_action.flatten(0, 1).mean(0).tolist(),
                "policy_std": policy.std.tolist(),
                "policy_loss": float(loss.detach()),
                "value_loss": value_loss,
                "grad_norm": grad_norm,
                "wall_time": time.perf_counter() - start,
            })
    if owns_env:
        venv.close()
    return result
