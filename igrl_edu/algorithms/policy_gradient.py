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
steps that end an episode early (termination or time limit) start a new trajectory.

Symbols -> code: K: ``epochs``; T: ``steps_per_epoch``; eta: ``lr``; Psi_t: ``psi``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import torch

from igrl_edu.algorithms.core import discounted_returns, episode_totals, policy_gradient_loss
from igrl_edu.algorithms.rollout import (
    EnvLike,
    EpisodeTracker,
    Rollout,
    check_box_spaces,
    collect_rollout,
    make_vector_env,
    policy_for,
)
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
    arch: str = "auto"  # "mlp", "cil", "small_cnn" or "auto"
    hidden: Sequence[int] = (64, 64, 64)  # MLP hidden sizes
    activation: str = "tanh"
    init_log_std: float = -0.5  # initial log sigma
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self):
        check_integers(self, ("epochs", "steps_per_epoch", "num_envs", "vf_iters"))
        if self.steps_per_epoch % self.num_envs:
            raise ValueError(f"PGConfig.steps_per_epoch must be a multiple of num_envs; got {self.steps_per_epoch}, {self.num_envs}")
        if self.psi not in PSI_CHOICES:
            raise ValueError(f"PGConfig.psi must be one of {PSI_CHOICES}; got {self.psi!r}")
        check_positive("PGConfig.lr", self.lr)
        check_positive("PGConfig.vf_lr", self.vf_lr)
        check_unit_interval("PGConfig.gamma", self.gamma)
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"PGConfig.device must be 'cpu' or 'cuda'; got {self.device!r}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))


def trajectory_ends(roll: Rollout) -> torch.Tensor:
    """Where a trajectory ends: episode ends, and the epoch's last step (the finite horizon T)."""
    done = roll.done.clone()
    done[-1] = True
    return done


def psi_weights(roll: Rollout, psi: str, gamma: float) -> torch.Tensor:
    """Psi_t for every step of a rollout, shape (T, N).

    ``"baseline"`` subtracts the V(s_t) recorded in the rollout.
    """
    done = trajectory_ends(roll)
    if psi == "total":
        return episode_totals(roll.rew, done)
    rtg = discounted_returns(roll.rew, gamma, done)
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
) -> TrainResult:
    """Algorithm 2 with the chosen Psi_t; one policy-gradient step per epoch.

    Returns:
        ``TrainResult``; ``history`` rows: epoch, env_steps, reward_per_step, episode_return,
        episodes, mean_action, policy_std, policy_loss, value_loss (baseline only), grad_norm,
        wall_time.
    """
    device = resolve_device(config.device)
    seed_everything(config.seed)
    venv = make_vector_env(env, config.num_envs, env_kwargs)
    owns_env = isinstance(env, str)
    check_box_spaces(venv)
    if policy is None:
        policy = policy_for(venv, config)
    policy.to(device).eval()
    value_fn: Optional[ValueFunction] = make_value(policy).to(device).eval() if config.psi == "baseline" else None
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr, foreach=True)
    vf_optimizer = torch.optim.Adam(value_fn.parameters(), lr=config.vf_lr, foreach=True) if value_fn is not None else None
    n_steps = config.steps_per_epoch // config.num_envs
    result = TrainResult(policy=policy, config=config, value_fn=value_fn)
    start, env_steps = time.perf_counter(), 0

    with keep_on_interrupt(result):
        for k in progress(config.epochs, desc, quiet):
            # line 3: s_0 ~ p_0(s_0), a fresh start every epoch
            obs, _ = venv.reset(seed=config.seed + k)
            # lines 4-8: run pi_theta_k for T steps
            roll, _ = collect_rollout(venv, policy, obs, n_steps, EpisodeTracker(venv.num_envs), value_fn)
            env_steps += n_steps * venv.num_envs
            # line 9: Psi_t and the eq. (3) gradient
            psi = psi_weights(roll, config.psi, config.gamma)
            b_obs, b_act = roll.obs.flatten(0, 1).to(device), roll.act.flatten(0, 1).to(device)
            loss = policy_gradient_loss(policy.log_prob(b_obs, b_act), psi.flatten().to(device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = float(torch.sqrt(sum((p.grad**2).sum() for p in policy.parameters() if p.grad is not None)))
            optimizer.step()  # line 10: theta_{k+1} = theta_k + eta grad J (ascent = descent on -J)
            value_loss = float("nan")
            if value_fn is not None:
                # the baseline: regress V(s_t) on the reward-to-go
                target = discounted_returns(roll.rew, config.gamma, trajectory_ends(roll)).flatten().to(device)
                for _ in range(config.vf_iters):
                    v_loss = ((value_fn(b_obs) - target) ** 2).mean()
                    vf_optimizer.zero_grad(set_to_none=True)
                    v_loss.backward()
                    vf_optimizer.step()
                value_loss = float(v_loss.detach())
            result.history.append({
                "epoch": k,
                "env_steps": env_steps,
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
