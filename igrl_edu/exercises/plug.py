"""Plug a student's function into the library's real trainers.

The trainers take the pieces a student may write as arguments: ``ppo.train(...,
advantage_fn=, surrogate_fn=, update_fn=)``, ``policy_gradient.train(..., returns_fn=)`` and
``ibrl.train(..., bonus_fn=)``. The helpers below pass the student's function there, wrapped by
``guarded``: a wrong shape, a non-tensor or a NaN stops training with an ``ExerciseError`` that
says which function misbehaved. Nothing in the library is patched to reach the student's
function: it goes in as an argument. The one thing ``guarded`` swaps, for the length of each call
of the student's function and no longer, is the library's own reference, for a sentinel that
stops a function that merely calls it (``igrl_edu.exercises.reference``).

The ``train_*`` helpers run the real trainer on a tiny Fake CARLA task (1 x 4 x 5 random
images, 100-step episodes, a 32-32 MLP) that learns visibly in a few seconds on a CPU:

=================================  ==========================  ===================================
helper                             swaps                       runs
=================================  ==========================  ===================================
``train_pg_with_student_returns``  ``discounted_returns``      Algorithm 2, Psi_t = reward-to-go
``train_with_student_gae``         ``gae_advantages``          PPO
``train_with_student_surrogate``   ``clipped_surrogate``       PPO
``train_with_student_update``      ``ppo.update``              PPO (the whole minibatch loop)
``train_ibrl_with_student_bonus``  ``imitation_bonus``         IBRL (PPO + eq. 6 bonus)
``train_ibrl_with_student_hook``   ``ibrl.ImitationBonus``     IBRL built from PPO by the student
=================================  ==========================  ===================================

All return the trainer's ``TrainResult`` (``.policy``, ``.history``, ``.column(key)``).
"""
from __future__ import annotations

import copy
import functools
from typing import Callable, Optional

import gymnasium as gym
import torch

from igrl_edu.algorithms import core, ibrl, imitation, policy_gradient, ppo
from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.training import TrainResult
from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.envs.experts import GaussianExpert
from igrl_edu.exercises.engine import ExerciseError, without_reference
from igrl_edu.exercises.reward_hook import HOOK_FORBIDDEN
from igrl_edu.exercises.update import UPDATE_FORBIDDEN, UPDATE_KEYS, stats_problem
from igrl_edu.policies import GaussianPolicy

#: Fake CARLA small enough to train in seconds: 1 x 4 x 5 random images, 100-step episodes.
TINY_ENV_KWARGS = dict(image_shape=(1, 4, 5), max_episode_steps=100)


#: The network of the tiny task: a 32-32 MLP.
TINY_NETWORK = NetworkConfig(arch="mlp", hidden=(32, 32))


def tiny_ppo_config(**overrides) -> ppo.PPOConfig:
    """PPO settings for the tiny task: 20 epochs of 500 steps (5 envs), lr 1e-3, a 32-32 MLP.

    The gradients are clipped to one global norm (``clip_grad="global"``), the form homework 4's
    update writes, so that a student's update and the library's train alike. Any ``PPOConfig``
    field can be overridden, e.g. ``tiny_ppo_config(epochs=40, seed=1)``.
    """
    settings = dict(epochs=20, steps_per_epoch=500, num_envs=5, lr=1e-3, clip_grad="global", network=TINY_NETWORK)
    settings.update(overrides)
    return ppo.PPOConfig(**settings)


def tiny_ibrl_config(bonus_lambda: float = 0.05, **overrides) -> ibrl.IBRLConfig:
    """The tiny PPO settings (``PPOConfig`` fields as overrides) plus lambda (the paper's 0.05)."""
    return ibrl.IBRLConfig(ppo=tiny_ppo_config(**overrides), bonus_lambda=bonus_lambda)


def tiny_pg_config(**overrides) -> policy_gradient.PGConfig:
    """Algorithm 2 on the tiny task with Psi_t = discounted reward-to-go (gamma = 0.9)."""
    settings = dict(epochs=20, steps_per_epoch=500, num_envs=5, lr=1e-2, gamma=0.9, psi="reward_to_go", network=TINY_NETWORK)
    settings.update(overrides)
    return policy_gradient.PGConfig(**settings)


def _task(config, default: Callable, env, env_kwargs) -> tuple:
    """The config (``default()`` if None) and the env's keyword arguments (the tiny task's by default)."""
    return config or default(), (TINY_ENV_KWARGS if env_kwargs is None and env == FAKE_CARLA_ID else env_kwargs)


def _il_policy(il_policy: Optional[GaussianPolicy], env, env_kwargs) -> GaussianPolicy:
    """pi_IL as given, or the tiny task's clone."""
    if il_policy is not None:
        return il_policy
    if env != FAKE_CARLA_ID:
        raise ValueError("pass il_policy for tasks other than Fake CARLA")
    return tiny_il_policy(env_kwargs=env_kwargs)


def guarded(fn: Callable, name: str, shape_from: int = 0, reference: Optional[Callable] = None) -> Callable:
    """Wrap ``fn`` so that a bad answer during training raises a clear ``ExerciseError``.

    Checked on every call: the answer is a tensor, of the shape of ``args[shape_from]``, finite,
    and differentiable when an input requires grad. With ``reference``, ``fn`` may not use it
    (``ReferenceUsedError``, as in the checkers): refused at once if it holds it by name, and
    stopped if it calls it (a sentinel stands in the library's modules during each call).

    Args:
        fn: the student's function.
        name: the library function it replaces (for the message).
        shape_from: index of the positional argument whose shape the answer must have.
        reference: the library's function that ``fn`` replaces, off limits to ``fn``.
    """
    if reference is not None:
        fn = without_reference(f"training with your function in place of {name}", fn, {name: reference})

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        out = fn(*args, **kwargs)
        expected = tuple(args[shape_from].shape)
        if not isinstance(out, torch.Tensor):
            problem = f"returned a {type(out).__name__}, not a torch.Tensor"
        elif tuple(out.shape) != expected:
            problem = f"returned shape {tuple(out.shape)}; the trainer needs {expected}"
        elif not torch.isfinite(out).all():
            problem = "returned NaN or inf"
        elif any(isinstance(a, torch.Tensor) and a.requires_grad for a in args) and not out.requires_grad:
            problem = "cut the autograd graph (its answer has no gradient; avoid .item(), .numpy(), .detach())"
        else:
            return out
        raise ExerciseError(
            f"during training, your function (plugged in for {name}) {problem}.\n"
            f"HINT: run the checker on it first; it shows the failing inputs and diagnoses common mistakes.",
            exercise=name, case="training",
        )

    return wrapper


def train_with_student_gae(
    fn: Callable,
    config: Optional[ppo.PPOConfig] = None,
    env=FAKE_CARLA_ID,
    env_kwargs: Optional[dict] = None,
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = True,
) -> TrainResult:
    """Run ``ppo.train`` with the student's GAE in place of ``core.gae_advantages``.

    Args:
        fn: ``fn(rew, val, next_val, terminated, truncated, gamma, gae_lambda) -> adv``.
        config: PPO settings; ``tiny_ppo_config()`` by default.
        env, env_kwargs: the task; tiny Fake CARLA by default (``TINY_ENV_KWARGS``).
        policy: an initial policy (a fresh one otherwise).
        quiet: no progress bar.
    """
    config, env_kwargs = _task(config, tiny_ppo_config, env, env_kwargs)
    return ppo.train(env, config, policy=policy, env_kwargs=env_kwargs, quiet=quiet, desc="PPO (your GAE)",
                     advantage_fn=guarded(fn, "core.gae_advantages", reference=core.gae_advantages))


def train_with_student_surrogate(
    fn: Callable,
    config: Optional[ppo.PPOConfig] = None,
    env=FAKE_CARLA_ID,
    env_kwargs: Optional[dict] = None,
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = True,
) -> TrainResult:
    """Run ``ppo.train`` with the student's clipped surrogate in place of ``core.clipped_surrogate``.

    The trainer minimises ``-fn(ratio, adv, clip_eps).mean()`` (see ``ppo.ppo_losses``), so
    ``fn`` must keep the autograd graph from ``ratio``.

    Args:
        fn: ``fn(ratio, adv, clip_eps) -> per-sample objective``.
        config: PPO settings; ``tiny_ppo_config()`` by default.
        env, env_kwargs: the task; tiny Fake CARLA by default.
        policy: an initial policy (a fresh one otherwise).
        quiet: no progress bar.
    """
    config, env_kwargs = _task(config, tiny_ppo_config, env, env_kwargs)
    return ppo.train(env, config, policy=policy, env_kwargs=env_kwargs, quiet=quiet, desc="PPO (your surrogate)",
                     surrogate_fn=guarded(fn, "core.clipped_surrogate", reference=core.clipped_surrogate))


def train_pg_with_student_returns(
    fn: Callable,
    config: Optional[policy_gradient.PGConfig] = None,
    env=FAKE_CARLA_ID,
    env_kwargs: Optional[dict] = None,
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = True,
) -> TrainResult:
    """Run Algorithm 2 (``policy_gradient.train``) with the student's reward-to-go as Psi_t.

    Args:
        fn: ``fn(rew, gamma, done) -> ret``, in place of ``core.discounted_returns``.
        config: settings; ``tiny_pg_config()`` (psi = "reward_to_go") by default.
        env, env_kwargs: the task; tiny Fake CARLA by default.
        policy: an initial policy (a fresh one otherwise).
        quiet: no progress bar.
    """
    config, env_kwargs = _task(config, tiny_pg_config, env, env_kwargs)
    return policy_gradient.train(env, config, policy=policy, env_kwargs=env_kwargs, quiet=quiet, desc="PG (your returns)",
                                 returns_fn=guarded(fn, "core.discounted_returns", reference=core.discounted_returns))


def tiny_il_policy(n_demos: int = 2000, epochs: int = 10, seed: int = 0, env_kwargs: Optional[dict] = None) -> GaussianPolicy:
    """pi_IL for the tiny task: Algorithm 1 on ``n_demos`` samples of the paper's Gaussian expert.

    The clone's std is fitted to its residuals (``ImitationConfig.std = "fit"``), so it is a
    density that eq. (6) can use (errata.md, erratum 8). About a second on a CPU.
    """
    env = gym.make(FAKE_CARLA_ID, **(env_kwargs or TINY_ENV_KWARGS))
    try:
        demos = imitation.collect_demonstrations(env, GaussianExpert(seed=seed), n_demos, seed=seed)
    finally:
        env.close()
    config = imitation.ImitationConfig(epochs=epochs, seed=seed, network=TINY_NETWORK)
    return imitation.train(demos, config, quiet=True).policy


def train_ibrl_with_student_bonus(
    fn: Callable,
    il_policy: Optional[GaussianPolicy] = None,
    config: Optional[ibrl.IBRLConfig] = None,
    env=FAKE_CARLA_ID,
    env_kwargs: Optional[dict] = None,
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = True,
) -> TrainResult:
    """Run ``ibrl.train`` with the student's eq. (6) bonus in place of ``ibrl.imitation_bonus``.

    Args:
        fn: ``fn(logp_il, logp_theta, bonus_lambda) -> bonus``.
        il_policy: pi_IL; ``tiny_il_policy()`` by default (only for the tiny task).
        config: IBRL settings; ``tiny_ibrl_config()`` (lambda = 0.05) by default.
        env, env_kwargs: the task; tiny Fake CARLA by default.
        policy: an initial pi_theta (a fresh one otherwise).
        quiet: no progress bar.

    The bonus per step is in ``result.column("bonus_per_step")``, apart from the env reward.
    """
    config, env_kwargs = _task(config, tiny_ibrl_config, env, env_kwargs)
    il_policy = _il_policy(il_policy, env, env_kwargs)
    return ibrl.train(env, il_policy, config, policy=policy, env_kwargs=env_kwargs, quiet=quiet, desc="IBRL (your bonus)",
                      bonus_fn=guarded(fn, "ibrl.imitation_bonus", shape_from=1, reference=ibrl.imitation_bonus))


def guarded_update(fn: Callable) -> Callable:
    """Wrap a student's PPO update for ``ppo.train``: it may not use ``ppo.update``/``ppo.ppo_losses``,
    and it must return the five diagnostics as finite numbers (the trainer's history columns)."""
    fn = without_reference("training with your update in place of ppo.update", fn, UPDATE_FORBIDDEN)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        stats = fn(*args, **kwargs)
        problem = stats_problem(stats)
        if problem is not None:
            raise ExerciseError(
                f"during training, your update (plugged in for ppo.update): {problem}.\n"
                f"HINT: run exercises.check_ppo_update on it first; it compares it with ppo.update step by step.",
                exercise="ppo.update", case="training", mistake="bad_return",
            )
        return {**stats, **{key: float(stats[key]) for key in UPDATE_KEYS}}

    return wrapper


def train_with_student_update(
    fn: Callable,
    config: Optional[ppo.PPOConfig] = None,
    env=FAKE_CARLA_ID,
    env_kwargs: Optional[dict] = None,
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = True,
) -> TrainResult:
    """Run ``ppo.train`` with the student's minibatch loop in place of ``ppo.update``.

    Args:
        fn: ``fn(policy, value_fn, optimizer, batch, config, generator, surrogate_fn,
            train_policy=True) -> dict`` of policy_loss, value_loss, entropy, approx_kl, clip_frac.
        config: PPO settings; ``tiny_ppo_config()`` by default.
        env, env_kwargs: the task; tiny Fake CARLA by default.
        policy: an initial policy (a fresh one otherwise).
        quiet: no progress bar.
    """
    config, env_kwargs = _task(config, tiny_ppo_config, env, env_kwargs)
    return ppo.train(env, config, policy=policy, env_kwargs=env_kwargs, quiet=quiet, desc="PPO (your update)",
                     update_fn=guarded_update(fn))


def train_ibrl_with_student_hook(
    make_bonus: Callable,
    il_policy: Optional[GaussianPolicy] = None,
    config: Optional[ibrl.IBRLConfig] = None,
    env=FAKE_CARLA_ID,
    env_kwargs: Optional[dict] = None,
    policy: Optional[GaussianPolicy] = None,
    quiet: bool = True,
) -> TrainResult:
    """IBRL assembled from PPO and the student's reward hook: ``ppo.train(..., reward_bonus=hook)``.

    ``ibrl.train`` does the same with ``ibrl.ImitationBonus``: with the same config and a right
    hook the two runs agree.

    Args:
        make_bonus: ``make_bonus(il_policy, bonus_lambda) -> hook(obs, act, logp_theta) -> bonus``.
        il_policy: pi_IL; ``tiny_il_policy()`` by default (only for the tiny task). A copy is used.
        config: IBRL settings; ``tiny_ibrl_config()`` (lambda = 0.05) by default.
        env, env_kwargs: the task; tiny Fake CARLA by default.
        policy: an initial pi_theta (a fresh one otherwise).
        quiet: no progress bar.
    """
    config, env_kwargs = _task(config, tiny_ibrl_config, env, env_kwargs)
    il_policy = _il_policy(il_policy, env, env_kwargs)
    make = without_reference("training with your reward hook in place of ibrl.ImitationBonus", make_bonus, HOOK_FORBIDDEN)
    hook = make(copy.deepcopy(il_policy).eval().to(config.ppo.network.device), config.bonus_lambda)
    hook = guarded(without_reference("training with your reward hook", hook, HOOK_FORBIDDEN),
                   "ibrl.ImitationBonus", shape_from=2)
    result = ppo.train(env, config.ppo, policy=policy, env_kwargs=env_kwargs, quiet=quiet, desc="IBRL (your hook)",
                       reward_bonus=hook)
    result.config = config
    return result
