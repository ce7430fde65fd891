"""Proximal Policy Optimization (paper Sec. 3.1; Schulman et al. 2017, the paper's ref. [7]).

PPO is Algorithm 2 with two changes: the goodness Psi_t is an advantage estimate (eq. 4, or
its generalisation GAE), and the plain policy-gradient step is replaced by several epochs of
minibatch ascent on the clipped surrogate objective (eq. 5).

Pseudocode (Algorithm 2 with PPO's pieces, as this file implements it)::

    initialise pi_theta_0 (Gaussian policy) and V_phi_0 (value network)
    for k = 0, 1, ..., K-1:                                        # K = epochs
        run pi_theta_k for T steps: x_t, a_t, log pi_k(a_t|x_t), r_t, V_phi(x_t)   # Alg. 2, lines 4-8
        (IBRL only) r_t <- r_t + bonus_t                            # eq. (6)
        (norm_reward only) r_t <- r_t / std(R), R the running discounted return
        A_t <- GAE(gamma, lambda) from r_t, V_phi(x_t), V_phi(x_t+1)  # eq. (4) when lambda = 1
        G_t <- A_t + V_phi(x_t)                                     # targets for the value
        for e = 1 .. update_epochs, for each minibatch:             # Alg. 2, lines 9-10, as PPO does them
            R_t <- pi_theta(a_t|x_t) / pi_theta_k(a_t|x_t)
            L <- -mean min(R_t A_t, clip(R_t, 1-eps, 1+eps) A_t)    # eq. (5), corrected
                 + c_v 1/2 mean (V_phi(x_t) - G_t)^2 - c_e mean H[pi_theta(.|x_t)]
            g_theta, g_phi <- grad L; each clipped to norm max_grad_norm on its own
            theta, phi <- Adam step with g_theta, g_phi
    return pi_theta_K

x_t is the observation as the policy saw it (normalised when ``obs_norm`` is on): the buffer
stores x_t, so at theta = theta_k the ratio R_t is exactly 1.

Symbols -> code:  theta: ``policy``;  phi: ``value_fn``;  T: ``steps_per_epoch``;
K: ``epochs``;  gamma: ``gamma``;  lambda: ``gae_lambda``;  eps: ``clip_eps``;
R_t: ``ratio``;  A_t: ``adv``;  G_t: ``ret``.

Details that matter for continuous actions (following CleanRL's ppo_continuous_action):
state-independent log-std; the clipped action goes to the env, the raw sample to log-probs;
advantage normalisation per minibatch; grad-norm clipping; orthogonal initialisation;
optional observation and reward normalisation.

Why the policy's and the value's gradients are clipped apart (``clip_grad="separate"``). The
policy loss does not grow with the reward's scale (its advantages are normalised per
minibatch); the value loss grows with its square. CleanRL and Stable-Baselines3 clip one norm
over both (``clip_grad="global"``): with returns of ~10^5 (IBRL's eq. (6) bonus with a narrow
pi_IL is ~10^4 per step) the value's gradient is ~10^6 times the policy's, the common clip
factor ~10^-6, and the policy's gradient, shrunk by it, falls below Adam's eps: the policy stops
moving while every loss looks normal. Clipped apart, each network's step is bounded by its own
gradient alone, whatever the other's scale. The history logs both gradient norms before
clipping, both clip factors and ``policy_step`` (how far an epoch moved theta), so that a starved
update shows. ``norm_reward`` (SB3's ``VecNormalize(norm_reward=True)``, as CleanRL's MuJoCo
PPO does) divides the rewards by the running std of the discounted return instead, so that no
gradient is large in the first place. Truncation (time limit) is not termination: we bootstrap
from V(s_T). BatchNorm and dropout layers run in eval mode throughout RL, so that the
log-probabilities at collection and at update come from the same function.

The pieces a student may replace are arguments of ``train``: ``advantage_fn`` (GAE),
``surrogate_fn`` (eq. 5), ``update_fn`` (the whole minibatch loop) and ``reward_bonus`` (IBRL).
``update``'s ``extra_loss`` adds a term to every minibatch's loss (guided PPO's
behaviour-cloning term, guided_ppo.py).

The actor (pi_theta) and the critic (V_phi) are two parameter groups of one Adam: they share
eta, except during RRI's actor warm-up (``actor_warmup_epochs``), when the actor's eta rises
from 0 (``actor_lr_factor``).
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
import torch

from igrl_edu.algorithms import checkpoint
from igrl_edu.algorithms.config import (
    NetworkConfig, check_bool, check_choice, check_config, check_instance, check_int, check_real, check_seed,
)
from igrl_edu.algorithms.core import ReturnScale, clip_factor, clipped_surrogate, gae_advantages, grad_norm, normalize
from igrl_edu.algorithms.rollout import Batch, RolloutBuffer
from igrl_edu.algorithms.env_adapters import EnvLike, check_box_spaces, check_policy_fits, make_vector_env
from igrl_edu.algorithms.runner import PolicyActor, Runner
from igrl_edu.algorithms.training import (
    TrainResult,
    keep_on_interrupt,
    policy_for,
    progress,
    resolve_device,
    seed_everything,
)
from igrl_edu.policies import GaussianPolicy, ValueFunction, make_value
from igrl_edu.policies.gaussian import gaussian_entropy, gaussian_log_prob
from igrl_edu.seeding import reset_seeds

#: A reward bonus hook: (env observations (M, *obs_shape), raw actions (M, A), log pi_theta (M,)) -> bonus (M,).
RewardBonus = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
#: A term added to the loss of every minibatch: (policy, minibatch, generator) -> scalar tensor (to minimise).
ExtraLoss = Callable[[GaussianPolicy, Batch, torch.Generator], torch.Tensor]


#: How the gradients are clipped before each Adam step (``PPOConfig.clip_grad``).
CLIP_GRAD_MODES = ("separate", "global")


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
    max_grad_norm: float = 0.5  # gradient-norm clip (per network with clip_grad="separate")
    clip_grad: str = "separate"  # "separate": the policy's and the value's gradients are clipped each to
    # max_grad_norm; "global": one norm over both (the textbook form: the value's gradient can starve the policy)
    norm_reward: bool = False  # divide rewards by the running std of the discounted return (SB3's VecNormalize)
    target_kl: Optional[float] = None  # stop an epoch's updates early above this approx. KL
    seed: int = 0  # the run's one seed: every stream (init, actions, minibatches, env resets) comes from it (igrl_edu.seeding)
    network: NetworkConfig = field(default_factory=NetworkConfig)  # policy and value networks, obs_norm, device

    def __post_init__(self):
        for name in ("epochs", "steps_per_epoch", "num_envs", "update_epochs", "minibatch_size"):
            check_int(self, name, 1)
        if self.steps_per_epoch % self.num_envs:
            raise ValueError(
                f"PPOConfig.steps_per_epoch ({self.steps_per_epoch}) must be a multiple of num_envs ({self.num_envs})"
            )
        if self.minibatch_size > self.steps_per_epoch:
            raise ValueError(
                f"PPOConfig.minibatch_size ({self.minibatch_size}) must be <= steps_per_epoch ({self.steps_per_epoch})"
            )
        check_real(self, "lr", 0.0, low_open=True)
        check_bool(self, "anneal_lr")
        check_real(self, "gamma", 0.0, 1.0)
        check_real(self, "gae_lambda", 0.0, 1.0)
        check_real(self, "clip_eps", 0.0, 1.0, low_open=True, high_open=True)
        check_bool(self, "norm_adv")
        check_real(self, "vf_coef", 0.0)
        check_real(self, "ent_coef", 0.0)
        check_real(self, "max_grad_norm", 0.0, low_open=True)
        check_choice(self, "clip_grad", CLIP_GRAD_MODES)
        check_bool(self, "norm_reward")
        check_real(self, "target_kl", 0.0, low_open=True, optional=True)
        check_seed(self)
        check_instance(self, "network", NetworkConfig)


def ppo_losses(
    policy: GaussianPolicy,
    value_fn: ValueFunction,
    batch: Batch,
    config: PPOConfig,
    surrogate_fn: Callable = clipped_surrogate,
) -> dict:
    """The three PPO losses on one minibatch, and diagnostics.

    Returns a dict of tensors: ``loss`` (to minimise), ``policy_loss`` (minus eq. 5),
    ``value_loss``, ``entropy``, ``approx_kl`` (the k3 estimator, (R-1) - log R) and
    ``clip_frac`` (fraction of samples whose ratio was clipped).
    """
    mu = policy(batch.obs)
    std = policy.std_like(mu)
    # log pi_theta(a_t|x_t) and H[pi_theta(.|x_t)] in closed form: policy.distribution(x)'s
    # log_prob and entropy, the same numbers without building distribution objects
    logp = gaussian_log_prob(mu, std, batch.act)
    log_ratio = logp - batch.logp
    ratio = log_ratio.exp()  # R_t(theta) of eq. (5)
    adv = normalize(batch.adv) if config.norm_adv else batch.adv
    policy_loss = -surrogate_fn(ratio, adv, config.clip_eps).mean()  # eq. (5)
    value_loss = 0.5 * ((value_fn(batch.obs) - batch.ret) ** 2).mean()
    entropy = gaussian_entropy(std).mean()
    loss = policy_loss + config.vf_coef * value_loss  # - c_e * entropy, below
    if config.ent_coef != 0:  # with c_e = 0 (the default) the term adds exactly 0: skip its backward pass
        loss = loss - config.ent_coef * entropy
    with torch.no_grad():
        ratio_minus_1 = ratio - 1.0
        approx_kl = (ratio_minus_1 - log_ratio).mean()
        clip_frac = (ratio_minus_1.abs() > config.clip_eps).float().mean()
    return {
        "loss": loss,
        "policy_loss": policy_loss,
        "value_loss": value_loss,
        "entropy": entropy,
        "approx_kl": approx_kl,
        "clip_frac": clip_frac,
    }


def update(
    policy: GaussianPolicy,
    value_fn: ValueFunction,
    optimizer: torch.optim.Optimizer,
    batch: Batch,
    config: PPOConfig,
    generator: torch.Generator,
    surrogate_fn: Callable = clipped_surrogate,
    train_policy: bool = True,
    extra_loss: Optional[ExtraLoss] = None,
) -> dict:
    """PPO's inner loop: ``update_epochs`` passes of shuffled minibatches over one batch.

    With ``train_policy=False`` only the value loss is minimised (RRI's critic warm-up): the
    policy receives no gradient and stays where it is. ``extra_loss``, when given, is added to
    each minimised loss while the policy trains (guided_ppo.py); it may draw from ``generator``.

    Returns the mean over minibatches of policy_loss, value_loss, entropy, approx_kl, clip_frac,
    and of the gradients' norms before clipping and the clip factors (``GRAD_KEYS``).
    """
    trained = {id(p) for group in optimizer.param_groups for p in group["params"]}
    policy_params = [p for p in policy.parameters() if id(p) in trained]
    value_params = [p for p in value_fn.parameters() if id(p) in trained]
    sums, count = dict.fromkeys(STAT_KEYS + GRAD_KEYS, 0.0), 0
    for _ in range(config.update_epochs):
        perm = torch.randperm(len(batch), generator=generator)
        kls = []
        for minibatch in batch.minibatches(perm, config.minibatch_size):
            out = ppo_losses(policy, value_fn, minibatch, config, surrogate_fn)
            loss = out["loss"] if train_policy else config.vf_coef * out["value_loss"]
            if extra_loss is not None and train_policy:
                loss = loss + extra_loss(policy, minibatch, generator)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grads = clip_gradients(policy_params, value_params, config.max_grad_norm, config.clip_grad)
            optimizer.step()
            with torch.no_grad():
                stats = torch.stack([out[key] for key in STAT_KEYS] + list(grads)).tolist()  # one conversion
            for key, value in zip(STAT_KEYS + GRAD_KEYS, stats):
                sums[key] += value
            count += 1
            kls.append(stats[STAT_KEYS.index("approx_kl")])
        if config.target_kl is not None and np.mean(kls) > config.target_kl:
            break
    return {key: value / count for key, value in sums.items()}


#: The per-minibatch diagnostics that ``update`` averages.
STAT_KEYS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
#: The gradients' norms before clipping and what clipping multiplied them by (``clip_gradients``), also averaged.
GRAD_KEYS = ("policy_grad_norm", "value_grad_norm", "policy_clip_factor", "value_clip_factor")


def actor_lr_factor(rl_epoch: int, warmup_epochs: int) -> float:
    """The actor's share of eta in RL epoch j = 0, 1, ...: min(1, (j + 1) / (W + 1)), W = ``warmup_epochs``.

    Linear from 0 (the critic-only epochs before j = 0) to 1 at j = W (PIRLNav's actor warm-up):

    >>> [actor_lr_factor(j, 3) for j in range(5)]
    [0.25, 0.5, 0.75, 1.0, 1.0]
    """
    if rl_epoch < 0 or warmup_epochs < 0:
        raise ValueError(f"the RL epoch and the warm-up length must be >= 0; got {rl_epoch}, {warmup_epochs}")
    return min(1.0, (rl_epoch + 1) / (warmup_epochs + 1))


@torch.no_grad()
def clip_gradients(policy_params: list, value_params: list, max_norm: float, mode: str = "separate") -> tuple:
    """Clip the gradients in place; return (||g_pi||, ||g_V||, c_pi, c_V), the norms before clipping and the factors.

    "separate": g_pi <- c_pi g_pi with c_pi = min(1, max_norm / ||g_pi||), and the same for V on its own.
    "global": both <- c g with c = min(1, max_norm / sqrt(||g_pi||^2 + ||g_V||^2)) (``torch.nn.utils.clip_grad_norm_`` of all).

    Why separate: the value loss grows with the square of the returns' scale, the policy loss does
    not (its advantages are normalised). With one global norm a large return scale (IBRL's eq. (6)
    bonus with a narrow pi_IL is ~10^4 per step) makes c ~ 10^-6, and the policy's gradient, multiplied
    by the same c, falls below Adam's eps: the policy stops moving while the losses look fine.
    """
    norm_pi, norm_v = grad_norm(policy_params), grad_norm(value_params)
    if mode == "global":
        c_pi = c_v = clip_factor(torch.sqrt(norm_pi**2 + norm_v**2), max_norm)
    else:
        c_pi, c_v = clip_factor(norm_pi, max_norm), clip_factor(norm_v, max_norm)
    for params, c in ((policy_params, c_pi), (value_params, c_v)):
        grads = [p.grad for p in params if p.grad is not None]
        if grads:
            torch._foreach_mul_(grads, c)
    return norm_pi, norm_v, c_pi, c_v


def train(
    env: EnvLike,
    config: PPOConfig = PPOConfig(),
    policy: Optional[GaussianPolicy] = None,
    value_fn: Optional[ValueFunction] = None,
    reward_bonus: Optional[RewardBonus] = None,
    env_kwargs: Optional[dict] = None,
    quiet: bool = False,
    desc: str = "PPO",
    *,
    advantage_fn: Callable = gae_advantages,
    surrogate_fn: Callable = clipped_surrogate,
    update_fn: Callable = update,
    value_warmup_epochs: int = 0,
    actor_warmup_epochs: int = 0,
    update_obs_norm: bool = True,
    resume: Optional[dict] = None,
) -> TrainResult:
    """Train a Gaussian policy with PPO.

    Args:
        env: a gymnasium id, Env or SAME_STEP VectorEnv with Box observations and actions.
        config: hyperparameters (``PPOConfig``).
        policy: start from (a copy of) this policy (RRI passes the clone); a new one otherwise.
        value_fn: start from (a copy of) this value function; a new one (same body) otherwise.
        reward_bonus: added to the env reward at collection time, without gradient (IBRL's eq. 6).
        env_kwargs: keyword arguments for ``gym.make`` when ``env`` is an id.
        quiet: no progress bar.
        advantage_fn: ``(rew, val, next_val, terminated, truncated, gamma, gae_lambda) -> adv``.
        surrogate_fn: ``(ratio, adv, clip_eps) -> per-sample objective`` (eq. 5).
        update_fn: the minibatch loop, with the signature of ``update``.
        value_warmup_epochs: epochs before the K that train only V, on pi_theta_0's rollouts
            (RRI); the same seed stream runs through them and the RL epochs.
        actor_warmup_epochs: the first RL epochs in which the actor's eta rises linearly from 0
            to ``config.lr`` (``actor_lr_factor``; RRI); the critic's eta is not scaled.
        update_obs_norm: update the policy's observation statistics while collecting (RRI
            keeps the clone's fixed).
        resume: a snapshot (``TrainResult.checkpoint``, or ``trainer.pt`` of a saved run) to
            continue from: the same config and arguments, and the run goes on where it stopped.

    Ctrl-C stops training; the result then holds the finished epochs, the policy and value
    after the last of them, and ``checkpoint``, from which ``resume`` continues exactly.

    Returns:
        ``TrainResult`` with ``history`` rows holding: epoch, phase ("value_warmup" or "rl"),
        env_steps, reward_per_step (mean env reward), bonus_per_step, episode_return, episodes,
        mean_action (clipped mu, averaged over the epoch's states), policy_std, policy_loss,
        value_loss, entropy, approx_kl, clip_frac, policy_grad_norm and value_grad_norm (before
        clipping) and policy_clip_factor and value_clip_factor (what clipping multiplied them by;
        means over the epoch's minibatches), policy_step (|theta_{k+1} - theta_k|, how far the
        epoch's update moved the policy's parameters), reward_scale (what the rewards were divided
        by: 1 without ``norm_reward``), lr (the critic's eta), actor_lr, wall_time (s since the
        start), and what ``update_fn`` returns besides.
    """
    check_config(config, PPOConfig, "ppo.train",
                 "; IBRL and RRI have their own trainers (ibrl.train, rri.train)" if hasattr(config, "ppo") else "")
    device = resolve_device(config.network.device)
    gen = seed_everything(config.seed)
    venv = make_vector_env(env, config.num_envs, env_kwargs)
    owns_env = isinstance(env, str)  # close only what we opened
    check_box_spaces(venv)
    policy = policy_for(venv, config.network) if policy is None else copy.deepcopy(policy)
    check_policy_fits(policy, venv)
    value_fn = make_value(policy) if value_fn is None else copy.deepcopy(value_fn)
    policy.to(device)
    value_fn.to(device)
    # BatchNorm/dropout in eval mode: the same function at collection and at update
    policy.eval()
    value_fn.eval()
    # two parameter groups, actor then critic: one Adam, whose eta RRI's actor warm-up scales for the actor alone
    groups = [{"params": [p for p in m.parameters() if p.requires_grad], "name": name}
              for name, m in (("policy", policy), ("value_fn", value_fn))]
    # fused: the whole Adam step in one kernel per tensor (foreach=True makes nine passes over the
    # tensors for the same formula; the results agree to rounding)
    optimizer = torch.optim.Adam([g for g in groups if g["params"]], lr=config.lr, eps=1e-5, fused=True)

    runner = Runner(venv, policy.obs_norm, device)
    runner.reset(seed=reset_seeds(config.seed, "env_resets", venv.num_envs))  # one start per env, no seed shared
    # V(x_t), log pi(a_t|x_t) and clip(mu(x_t)): computed by the buffer after each epoch, in one pass
    actor = PolicyActor(policy, log_probs=False)
    keep_env_obs = reward_bonus is not None and policy.obs_norm is not None  # pi_IL reads raw observations
    buffer = RolloutBuffer(config.steps_per_epoch // config.num_envs, venv.num_envs, venv.single_observation_space.shape,
                           venv.single_action_space.shape[0], value_fn, keep_env_obs, device)
    total_epochs = value_warmup_epochs + config.epochs
    result = TrainResult(policy=policy, config=config, value_fn=value_fn)
    modules = {"policy": policy, "value_fn": value_fn}
    scale = ReturnScale(venv.num_envs, config.gamma) if config.norm_reward else None
    first_epoch = 0
    if resume is not None:
        first_epoch = checkpoint.restore(resume, modules, optimizer, gen, runner)
        result.history = checkpoint.from_saveable(resume["history"])
        if scale is not None:
            scale.load_state_dict(checkpoint.from_saveable(resume["extra"])["return_scale"])
    extra = lambda: {} if scale is None else {"return_scale": scale.state_dict()}  # noqa: E731
    start = time.perf_counter() - (result.history[-1]["wall_time"] if result.history else 0.0)
    result.checkpoint = checkpoint.snapshot(first_epoch, modules, optimizer, gen, runner, result.history, extra())

    with keep_on_interrupt(result):
        for k in progress(total_epochs, desc, quiet, first_epoch):
            warming_up = k < value_warmup_epochs
            result.stage = "value_warmup" if warming_up else "rl"
            lr = config.lr
            if config.anneal_lr and not warming_up:
                lr = config.lr * (1.0 - (k - value_warmup_epochs) / config.epochs)
            actor_lr = 0.0 if warming_up else lr * actor_lr_factor(k - value_warmup_epochs, actor_warmup_epochs)
            for group in optimizer.param_groups:
                group["lr"] = actor_lr if group["name"] == "policy" else lr
            # Algorithm 2, lines 4-8: run pi_theta_k for T steps (episodes continue across epochs)
            roll = buffer.collect(runner, actor, update_obs_norm and policy.obs_norm is not None)
            rew, bonus = roll.rew, torch.zeros_like(roll.rew)
            if reward_bonus is not None:
                # eq. (6): r'_t = r_t + lambda log(pi_IL / pi_theta), at collection time, no gradient
                env_obs = roll.env_obs if roll.env_obs is not None else roll.obs
                with torch.no_grad():
                    flat = reward_bonus(env_obs.flatten(0, 1), roll.act.flatten(0, 1), roll.logp.flatten())
                bonus = flat.reshape(rew.shape).cpu()
                rew = rew + bonus
            if scale is not None:  # r_t / std(R): the value's targets of order 1 whatever the reward's units
                rew = scale(rew, roll.done)
            # eq. (4) / GAE: advantages and value targets
            adv = advantage_fn(rew, roll.val, roll.next_val, roll.terminated, roll.truncated, config.gamma, config.gae_lambda)
            ret = adv + roll.val
            # Algorithm 2, lines 9-10, as PPO does them: minibatch epochs of ascent on eq. (5)
            batch = Batch(roll.obs.flatten(0, 1), roll.act.flatten(0, 1), roll.logp.flatten(), adv.flatten(), ret.flatten())
            theta = torch.nn.utils.parameters_to_vector(policy.parameters()).detach().clone()
            stats = update_fn(policy, value_fn, optimizer, batch.to(device), config, gen, surrogate_fn,
                              train_policy=not warming_up)
            with torch.no_grad():  # how far this epoch's update moved pi_theta: |theta_{k+1} - theta_k|
                policy_step = float((torch.nn.utils.parameters_to_vector(policy.parameters()) - theta).norm())
            result.history.append({
                "epoch": k,
                "phase": result.stage,
                "env_steps": runner.env_steps,
                "reward_per_step": float(roll.rew.mean()),
                "bonus_per_step": float(bonus.mean()),
                "episode_return": float(np.mean(roll.episode_returns)) if roll.episode_returns else float("nan"),
                "episodes": len(roll.episode_returns),
                "mean_action": roll.mean_action.flatten(0, 1).mean(0).tolist(),
                "policy_std": policy.std.tolist(),
                **stats,
                "policy_step": policy_step,
                "reward_scale": 1.0 if scale is None else scale.scale,
                "lr": lr,
                "actor_lr": actor_lr,
                "wall_time": time.perf_counter() - start,
            })
            result.checkpoint = checkpoint.snapshot(k + 1, modules, optimizer, gen, runner, result.history, extra())
        result.stage = None
    if result.interrupted:  # the policy and value after the last finished epoch, as the history says
        checkpoint.restore_weights(result.checkpoint, modules)
    if owns_env:
        venv.close()
    return result
