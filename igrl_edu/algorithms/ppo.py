"""Proximal Policy Optimization (paper Sec. 3.1; Schulman et al. 2017, the paper's ref. [7]).

PPO is Algorithm 2 with two changes: the goodness Psi_t is an advantage estimate (eq. 4, or
its generalisation GAE), and the plain policy-gradient step is replaced by several epochs of
minibatch ascent on the clipped surrogate objective (eq. 5).

Pseudocode (Algorithm 2 with PPO's pieces, as this file implements it)::

    initialise pi_theta_0 (Gaussian policy) and V_phi_0 (value network)
    for k = 0, 1, ..., K-1:                                        # K = epochs
        collect T steps with pi_theta_k                             # Algorithm 2, lines 3-7
        (IBRL only) r_t <- r_t + bonus_t                            # eq. (6)
        A_t <- GAE(gamma, lambda) from r_t, V_phi(s_t), V_phi(s_t+1)  # eq. (4) when lambda = 1
        G_t <- A_t + V_phi(s_t)                                     # targets for the value
        for e = 1 .. update_epochs, for each minibatch:
            R_t <- pi_theta(a_t|s_t) / pi_theta_k(a_t|s_t)
            L <- -mean min(R_t A_t, clip(R_t, 1-eps, 1+eps) A_t)    # eq. (5), corrected
                 + c_v mean (V_phi(s_t) - G_t)^2 - c_e mean H[pi_theta(.|s_t)]
            theta, phi <- Adam step on L (global grad norm clipped)
    return pi_theta_K

Symbols -> code:  theta: ``policy``;  phi: ``value_fn``;  T: ``steps_per_epoch``;
K: ``epochs``;  gamma: ``gamma``;  lambda: ``gae_lambda``;  eps: ``clip_eps``;
R_t: ``ratio``;  A_t: ``adv``;  G_t: ``ret``.

Details that matter for continuous actions (following CleanRL's ppo_continuous_action):
state-independent log-std; the clipped action goes to the env, the raw sample to log-probs;
advantage normalisation per minibatch; global grad-norm clipping; orthogonal initialisation;
optional observation normalisation. Truncation (time limit) is not termination: we bootstrap
from V(s_T). BatchNorm and dropout layers run in eval mode throughout RL, so that the
log-probabilities at collection and at update come from the same function.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence

import numpy as np
import torch
from torch import nn

from igrl_edu.algorithms.core import clipped_surrogate, gae_advantages, normalize
from igrl_edu.algorithms.rollout import (
    EnvLike,
    EpisodeTracker,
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

#: A reward bonus hook: (obs (M, *obs_shape), raw actions (M, A), log pi_theta (M,)) -> bonus (M,).
RewardBonus = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyperparameters. Defaults: the paper's Real CARLA run (Sec. 5.2) where it gives one."""

    epochs: int = 100  # K: policy updates (paper Sec. 5.2: 100 epochs)
    steps_per_epoch: int = 1000  # T: env steps per epoch, all envs together (paper: batch 1000)
    num_envs: int = 1  # environments stepped in lockstep; T is split between them
    lr: float = 3e-4  # eta: Adam learning rate for policy and value
    anneal_lr: bool = False  # decay eta linearly to 0 over the K epochs
    gamma: float = 0.99  # gamma in eq. (4)
    gae_lambda: float = 0.95  # lambda of GAE; 1.0 gives eq. (4) exactly
    clip_eps: float = 0.2  # epsilon in eq. (5)
    update_epochs: int = 10  # passes over the batch per epoch
    minibatch_size: int = 100  # samples per gradient step
    norm_adv: bool = True  # normalise advantages per minibatch
    vf_coef: float = 0.5  # c_v: weight of the value loss
    ent_coef: float = 0.0  # c_e: weight of the entropy bonus
    max_grad_norm: float = 0.5  # global gradient-norm clip
    target_kl: Optional[float] = None  # stop an epoch's updates early above this approx. KL
    obs_norm: bool = False  # running mean/std observation normalisation
    arch: str = "auto"  # policy body: "mlp", "cil", "small_cnn" or "auto" (mlp for vectors)
    hidden: Sequence[int] = (64, 64, 64)  # MLP hidden sizes: with the head, the paper's 4-layer MLP
    activation: str = "tanh"  # MLP nonlinearity
    init_log_std: float = -0.5  # initial log sigma of the Gaussian policy
    seed: int = 0  # seeds torch, numpy and the environments
    device: str = "cpu"  # "cpu" or "cuda"

    def __post_init__(self):
        check_integers(self, ("epochs", "steps_per_epoch", "num_envs", "update_epochs", "minibatch_size"))
        if self.steps_per_epoch % self.num_envs:
            raise ValueError(
                f"PPOConfig.steps_per_epoch ({self.steps_per_epoch}) must be a multiple of num_envs ({self.num_envs})"
            )
        if self.minibatch_size > self.steps_per_epoch:
            raise ValueError(
                f"PPOConfig.minibatch_size ({self.minibatch_size}) must be <= steps_per_epoch ({self.steps_per_epoch})"
            )
        check_positive("PPOConfig.lr", self.lr)
        check_unit_interval("PPOConfig.gamma", self.gamma)
        check_unit_interval("PPOConfig.gae_lambda", self.gae_lambda)
        check_unit_interval("PPOConfig.clip_eps", self.clip_eps, closed=False)
        check_positive("PPOConfig.vf_coef", self.vf_coef, allow_zero=True)
        check_positive("PPOConfig.ent_coef", self.ent_coef, allow_zero=True)
        check_positive("PPOConfig.max_grad_norm", self.max_grad_norm)
        if self.target_kl is not None:
            check_positive("PPOConfig.target_kl", self.target_kl)
        if self.device not in ("cpu", "cuda"):
            raise ValueError(f"PPOConfig.device must be 'cpu' or 'cuda'; got {self.device!r}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))


def ppo_losses(
    policy: GaussianPolicy,
    value_fn: ValueFunction,
    obs: torch.Tensor,
    act: torch.Tensor,
    logp_old: torch.Tensor,
    adv: torch.Tensor,
    ret: torch.Tensor,
    config: PPOConfig,
) -> dict:
    """The three PPO losses on one minibatch, and diagnostics.

    Returns a dict of tensors: ``loss`` (to minimise), ``policy_loss`` (minus eq. 5),
    ``value_loss``, ``entropy``, ``approx_kl`` (the k3 estimator, (R-1) - log R) and
    ``clip_frac`` (fraction of samples whose ratio was clipped).
    """
    dist = policy.distribution(obs)
    logp = dist.log_prob(act)
    log_ratio = logp - logp_old
    ratio = log_ratio.exp()  # R_t(theta) of eq. (5)
    if config.norm_adv:
        adv = normalize(adv)
    policy_loss = -clipped_surrogate(ratio, adv, config.clip_eps).mean()  # eq. (5)
    value_loss = 0.5 * ((value_fn(obs) - ret) ** 2).mean()
    entropy = dist.entropy().mean()
    loss = policy_loss + config.vf_coef * value_loss - config.ent_coef * entropy
    with torch.no_grad():
        approx_kl = ((ratio - 1.0) - log_ratio).mean()
        clip_frac = ((ratio - 1.0).abs() > config.clip_eps).float().mean()
    return {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy,
        "approx_kl": approx_kl,
        "clip_frac": clip_frac,
    }


def train(
    env: EnvLike,
    config: PPOConfig = PPOConfig(),
    policy: Optional[GaussianPolicy] = None,
    value_fn: Optional[ValueFunction] = None,
    reward_bonus: Optional[RewardBonus] = None,
    env_kwargs: Optional[dict] = None,
    quiet: bool = False,
    desc: str = "PPO",
) -> TrainResult:
    """Train a Gaussian policy with PPO.

    Args:
        env: a gymnasium id, Env or SAME_STEP VectorEnv with Box observations and actions.
        config: hyperparameters (``PPOConfig``).
        policy: start from this policy (RRI passes the cloned one); a new one otherwise.
        value_fn: start from this value function; a new one (same body type) otherwise.
        reward_bonus: added to the env reward at collection time, without gradient (IBRL's eq. 6).
        env_kwargs: keyword arguments for ``gym.make`` when ``env`` is an id.
        quiet: no progress bar.

    Returns:
        ``TrainResult`` with ``history`` rows holding: epoch, env_steps, reward_per_step (mean env
        reward), bonus_per_step, episode_return, episodes, mean_action (clipped mu, averaged over
        the epoch's states), policy_std, policy_loss, value_loss, entropy, approx_kl, clip_frac,
        lr, wall_time (s since the start).
    """
    device = resolve_device(config.device)
    gen = seed_everything(config.seed)
    venv = make_vector_env(env, config.num_envs, env_kwargs)
    owns_env = isinstance(env, str)  # close only what we opened
    check_box_spaces(venv)
    if policy is None:
        policy = policy_for(venv, config)
    if tuple(policy.spec["obs_shape"]) != tuple(venv.single_observation_space.shape):
        raise ValueError(
            f"the policy expects observations of shape {tuple(policy.spec['obs_shape'])}; "
            f"the environment gives {venv.single_observation_space.shape}"
        )
    policy.to(device)
    value_fn = (value_fn or make_value(policy)).to(device)
    # BatchNorm/dropout in eval mode: the same function at collection and at update
    policy.eval()
    value_fn.eval()
    params = [p for p in list(policy.parameters()) + list(value_fn.parameters()) if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=config.lr, eps=1e-5, foreach=True)  # foreach: one fused update for all tensors

    n_steps = config.steps_per_epoch // config.num_envs
    obs, _ = venv.reset(seed=config.seed)
    venv.action_space.seed(config.seed)
    tracker = EpisodeTracker(venv.num_envs)
    result = TrainResult(policy=policy, config=config, value_fn=value_fn)
    start, env_steps = time.perf_counter(), 0

    with keep_on_interrupt(result):
        for k in progress(config.epochs, desc, quiet):
            if config.anneal_lr:
                for group in optimizer.param_groups:
                    group["lr"] = config.lr * (1.0 - k / config.epochs)
            # Algorithm 2, lines 3-7: run pi_theta_k for T steps
            roll, obs = collect_rollout(venv, policy, obs, n_steps, tracker, value_fn, config.obs_norm)
            env_steps += n_steps * venv.num_envs
            rew = roll.rew
            bonus = torch.zeros_like(rew)
            if reward_bonus is not None:
                # eq. (6): r'_t = r_t + lambda log(pi_IL / pi_theta), at collection time, no gradient
                with torch.no_grad():
                    flat = reward_bonus(roll.obs.flatten(0, 1).to(device), roll.act.flatten(0, 1).to(device), roll.logp.flatten())
                bonus = flat.reshape(rew.shape).cpu()
                rew = rew + bonus
            # eq. (4) / GAE: advantages and value targets
            adv = gae_advantages(rew, roll.val, roll.next_val, roll.terminated, roll.truncated, config.gamma, config.gae_lambda)
            ret = adv + roll.val

            # Algorithm 2, line 9, as PPO does it: minibatch epochs on eq. (5)
            b_obs, b_act = roll.obs.flatten(0, 1), roll.act.flatten(0, 1)
            b_logp, b_adv, b_ret = roll.logp.flatten(), adv.flatten(), ret.flatten()
            stats = update(policy, value_fn, optimizer, params, b_obs, b_act, b_logp, b_adv, b_ret, config, gen, device)

            result.history.append({
                "epoch": k,
                "env_steps": env_steps,
                "reward_per_step": float(roll.rew.mean()),
                "bonus_per_step": float(bonus.mean()),
                "episode_return": float(np.mean(roll.episode_returns)) if roll.episode_returns else float("nan"),
                "episodes": len(roll.episode_returns),
                "mean_action": roll.mean_action.flatten(0, 1).mean(0).tolist(),
                "policy_std": policy.std.tolist(),
                **stats,
                "lr": optimizer.param_groups[0]["lr"],
                "wall_time": time.perf_counter() - start,
            })
    if owns_env:
        venv.close()
    return result


def update(policy, value_fn, optimizer, params, b_obs, b_act, b_logp, b_adv, b_ret, config, gen, device) -> dict:
    """PPO's inner loop: ``update_epochs`` passes of shuffled minibatches over one batch."""
    batch = b_obs.shape[0]
    sums, count = {}, 0
    for _ in range(config.update_epochs):
        perm = torch.randperm(batch, generator=gen)
        kls = []
        for lo in range(0, batch, config.minibatch_size):
            idx = perm[lo : lo + config.minibatch_size]
            out = ppo_losses(
                policy, value_fn, b_obs[idx].to(device), b_act[idx].to(device), b_logp[idx].to(device),
                b_adv[idx].to(device), b_ret[idx].to(device), config,
            )
            optimizer.zero_grad(set_to_none=True)
            out["loss"].backward()
            nn.utils.clip_grad_norm_(params, config.max_grad_norm, foreach=True)
            optimizer.step()
            for key in ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac"):
                sums[key] = sums.get(key, 0.0) + float(out[key].detach())
            count += 1
            kls.append(float(out["approx_kl"]))
        if config.target_kl is not None and np.mean(kls) > config.target_kl:
            break
    return {key: value / count for key, value in sums.items()}
