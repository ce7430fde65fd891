"""Guided PPO: PPO plus a decaying forward-KL (behaviour-cloning) term towards the expert.

IBRL's eq. (6) pulls pi_theta towards pi_IL through the REVERSE direction: under a ~ pi_theta,
per state and action component j,

    E[log pi_IL(a|s)] = -log sigma_IL,j - ((mu_theta,j - mu_IL,j)^2 + sigma_theta,j^2) / (2 sigma_IL,j^2) + const

which runs to -infinity as sigma_IL,j -> 0, whatever lambda: a clone that is sure of a
component (a brake a clean expert never uses) dominates the reward. The FORWARD direction,
the cross-entropy of pi_theta under the guide,

    H(pi_G, pi_theta) = E_{a ~ pi_G}[-log pi_theta(a|s)]
                      = sum_j [ log sigma_theta,j + ((mu_theta,j - mu_G,j)^2 + sigma_G,j^2) / (2 sigma_theta,j^2) ] + A/2 log(2 pi)

stays bounded as sigma_G -> 0: it becomes -log pi_theta(mu_G|s), behaviour cloning on the
guide's mean, weighted by pi_theta's own precision (``cross_entropy``). It differs from
KL(pi_G || pi_theta) by H(pi_G), which does not depend on theta. Two methods use it, one
``GuidedPPOConfig.guide`` each:

- ``"demos"``, DAPG (Rajeswaran et al. 2018, "Learning Complex Dexterous Manipulation with
  Deep RL and Demonstrations"): the guide is the expert itself on its demonstrations, a point
  mass at the label a* (sigma_G = 0): the term is -log pi_theta(a*|s) on the pairs (s, a*).
- ``"teacher"``, Kickstarting (Schmitt et al. 2018, "Kickstarting Deep Reinforcement
  Learning"): the guide is the teacher pi_IL's distribution, on the states the learner itself
  visits (the minibatch's x_t), so the learner is told what the teacher would do where the
  learner actually goes.

The loss, per minibatch of PPO's update at epoch k (k = 0 .. K-1)::

    L(theta, phi) = L_PPO(theta, phi) + lambda_k * mean_i H(pi_G(.|s_i), pi_theta(.|s_i))
    lambda_k = lambda_0 * rho^k                                    (``guide_weight``)

with s_i a minibatch of ``guide_batch_size`` demonstration states drawn at random ("demos"),
or the PPO minibatch's own states ("teacher").

Why this form. DAPG's paper weighs the demonstration term by lambda_0 lambda_1^k max_{s,a}
A(s, a); its reference implementation (mjrl) normalises the advantages to std 1 and gives every
demonstration pair the constant advantage lambda_0 lambda_1^k (lambda_1 = 0.95 per iteration),
summed over the demonstrations and divided by the number of on-policy samples N. PPO here also
normalises its advantages per minibatch, so lambda_0 is a weight in advantage units, as in
mjrl; we take the MEAN over a demonstration minibatch, so that lambda_0 does not grow with the
size of the data set (mjrl's weight per mean is lambda_0 rho^k N_D / N). Kickstarting's weight
is also a schedule on the same cross-entropy; we use the same geometric one. The term is
differentiated through mu_theta and, with ``guide_std`` (the default, the full cross-entropy
both papers use), through sigma_theta too, which it pulls towards the guide's spread plus the
mean's error; with ``guide_std=False`` sigma_theta is left to PPO and the term is behaviour
cloning on the mean alone.

Pseudocode (PPO as in ppo.py, with the guide term)::

    pi_theta_0 <- the clone (DAPG's behaviour-cloning start), or a fresh network
    for k = 0, 1, ..., K-1:
        run pi_theta_k for T steps; A_t <- GAE; G_t <- A_t + V(x_t)       # ppo.py
        lambda_k <- lambda_0 rho^k
        for each PPO minibatch B:
            "demos":   draw n pairs (s, a*) from D;   guide = (a*, 0)      # DAPG
            "teacher": s = B's states;               guide = (mu_IL(s), sigma_IL)   # Kickstarting
            L <- L_PPO(B) + lambda_k mean H(guide, pi_theta(.|s))
            theta, phi <- Adam step on L

Symbols -> code: lambda_0: ``guide_coef``;  rho: ``guide_decay``;  lambda_k: ``guide_weight``
(and the history's ``guide_weight``);  H(pi_G, pi_theta): ``cross_entropy``;  D: ``demos``;
pi_IL: ``teacher``;  n: ``guide_batch_size``.
"""
from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass, field
from typing import Callable, Optional, Union

import torch

from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.config import check_bool, check_choice, check_config, check_instance, check_int, check_real
from igrl_edu.algorithms.env_adapters import EnvLike, check_policy_fits, make_vector_env
from igrl_edu.algorithms.imitation import Demonstrations
from igrl_edu.algorithms.rollout import Batch
from igrl_edu.algorithms.training import TrainResult, policy_for
from igrl_edu.policies import GaussianPolicy, copy_weights, load_policy

__all__ = ["GUIDES", "GuidedPPOConfig", "cross_entropy", "guide_weight", "GuideTerm", "train"]

#: "demos": DAPG's behaviour cloning on the demonstrations; "teacher": Kickstarting's teacher on the learner's states.
GUIDES = ("demos", "teacher")


def cross_entropy(mu_guide: torch.Tensor, std_guide: torch.Tensor, mu: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """H(N(mu_G, sigma_G^2), N(mu, sigma^2)) = E_{a ~ guide}[-log pi_theta(a)], summed over components.

        sum_j [ log sigma_j + ((mu_j - mu_G,j)^2 + sigma_G,j^2) / (2 sigma_j^2) + 1/2 log(2 pi) ]

    Args:
        mu_guide, std_guide: the guide's mean and std (B, A); std_guide = 0 is a point mass (a label).
        mu, std: pi_theta's (B, A) (std may be (A,)).

    Returns:
        (B,) one cross-entropy per state. With std_guide = 0 it is -log pi_theta(mu_G), the
        Gaussian log-likelihood of the label; it is finite for every std_guide >= 0.
    """
    var = std**2
    return (torch.log(std) + ((mu - mu_guide) ** 2 + std_guide**2) / (2 * var) + 0.5 * math.log(2 * math.pi)).sum(-1)


def guide_weight(k: int, coef: float, decay: float) -> float:
    """lambda_k = lambda_0 * rho^k, the weight of the guide term in epoch k.

    >>> round(guide_weight(2, 1.0, 0.95), 4)
    0.9025
    """
    if k < 0:
        raise ValueError(f"the epoch index must be >= 0; got {k}")
    return float(coef) * float(decay) ** k


@dataclass(frozen=True)
class GuidedPPOConfig:
    """PPO's hyperparameters and the guide term's. Defaults: DAPG's reference schedule (lambda_0 = 1, rho = 0.95)."""

    ppo: ppo.PPOConfig = field(default_factory=ppo.PPOConfig)  # the PPO run
    guide: str = "demos"  # "demos": -log pi_theta(a*|s) on the demonstrations (DAPG); "teacher": H(pi_IL, pi_theta)
    # on the learner's own states (Kickstarting)
    guide_coef: float = 1.0  # lambda_0: the guide term's weight at epoch 0, in units of PPO's normalised advantages
    guide_decay: float = 0.95  # rho: lambda_k = lambda_0 rho^k, per epoch (mjrl's DAPG: 0.95 per iteration)
    guide_batch_size: Optional[int] = None  # n: demonstration pairs per PPO minibatch ("demos"); None = ppo.minibatch_size
    guide_std: bool = True  # the term also trains log sigma_theta (the full cross-entropy); False: the mean only
    init_log_std: Optional[float] = None  # reset log sigma of a given starting policy (a clone) to this; None keeps it

    def __post_init__(self):
        check_instance(self, "ppo", ppo.PPOConfig)
        check_choice(self, "guide", GUIDES)
        check_real(self, "guide_coef", 0.0)
        check_real(self, "guide_decay", 0.0, 1.0)
        if self.guide_batch_size is not None:
            check_int(self, "guide_batch_size", 1)
        check_bool(self, "guide_std")
        check_real(self, "init_log_std", -20.0, 2.0, optional=True)

    @property
    def seed(self) -> int:
        return self.ppo.seed


class GuideTerm:
    """The guide term, as PPO's ``extra_loss``: lambda_k * mean H(guide, pi_theta) on one minibatch.

    Args:
        config: ``GuidedPPOConfig``.
        demos: the demonstrations ("demos"): raw observations and the expert's labels.
        teacher: pi_IL ("teacher"), read on the minibatch's states.
        teacher_input: maps the learner's inputs x to the teacher's (``teacher.normalize`` when the
            learner reads raw observations).

    ``k`` is the epoch whose weight applies (``GuidedUpdate`` sets it); ``sum`` and ``count``
    gather the unweighted cross-entropy of an epoch for the history.
    """

    def __init__(self, config: GuidedPPOConfig, demos: Optional[Demonstrations] = None,
                 teacher: Optional[GaussianPolicy] = None, teacher_input: Optional[Callable] = None):
        self.config, self.teacher, self.teacher_input = config, teacher, teacher_input
        self.batch_size = config.guide_batch_size or config.ppo.minibatch_size
        self.demo_obs = None if demos is None else demos.obs
        self.demo_act = None if demos is None else demos.act
        self.k, self.sum, self.count = 0, 0.0, 0

    @property
    def weight(self) -> float:
        return guide_weight(self.k, self.config.guide_coef, self.config.guide_decay)

    def __call__(self, policy: GaussianPolicy, minibatch: Batch, generator: torch.Generator) -> torch.Tensor:
        device = minibatch.obs.device
        if self.config.guide == "demos":
            # DAPG: n pairs (s, a*) of the demonstrations, the label a point mass (sigma_G = 0)
            idx = torch.randint(len(self.demo_obs), (self.batch_size,), generator=generator)
            x = policy.normalize(self.demo_obs[idx].to(device))
            mu_guide = self.demo_act[idx].to(device)
            std_guide = torch.zeros_like(mu_guide)
        else:
            # Kickstarting: the teacher's distribution at the learner's own states
            x = minibatch.obs
            with torch.no_grad():
                mu_guide = self.teacher(self.teacher_input(x))
                std_guide = self.teacher.std_like(mu_guide)
        mu = policy(x)
        std = policy.std_like(mu) if self.config.guide_std else policy.std_like(mu).detach()
        h = cross_entropy(mu_guide, std_guide, mu, std).mean()
        self.sum += float(h.detach())
        self.count += 1
        return self.weight * h


class GuidedUpdate:
    """PPO's minibatch loop (``update``) with the guide term added; one call per epoch.

    Passed to ``ppo.train`` as ``update_fn``. Its history fields: ``guide_weight`` (lambda_k)
    and ``guide_loss`` (the epoch's mean cross-entropy H(guide, pi_theta), before weighting).
    """

    def __init__(self, term: GuideTerm, first_epoch: int = 0, update: Callable = ppo.update):
        self.term, self.update = term, update
        self.term.k = first_epoch

    def __call__(self, policy, value_fn, optimizer, batch, config, generator, surrogate_fn=ppo.clipped_surrogate,
                 train_policy: bool = True) -> dict:
        self.term.sum, self.term.count = 0.0, 0
        weight = self.term.weight
        stats = self.update(policy, value_fn, optimizer, batch, config, generator, surrogate_fn,
                            train_policy=train_policy, extra_loss=self.term if weight > 0 else None)
        stats = {**stats, "guide_weight": weight,
                 "guide_loss": self.term.sum / self.term.count if self.term.count else float("nan")}
        self.term.k += 1
        return stats


def _teacher_input(teacher: GaussianPolicy, learner: Optional[GaussianPolicy], fresh_obs_norm: bool) -> Callable:
    """How the teacher reads the learner's inputs x: x are raw observations, or the teacher's own inputs.

    ``learner`` is the starting policy, None for a fresh one (which normalises if ``fresh_obs_norm``).
    """
    if (learner is None and not fresh_obs_norm) or (learner is not None and learner.obs_norm is None):
        return teacher.normalize
    same = learner is not None and teacher.obs_norm is not None and all(
        torch.equal(a, b) for a, b in zip(learner.obs_norm.state_dict().values(), teacher.obs_norm.state_dict().values()))
    if not same:
        raise ValueError("guide='teacher' reads the teacher on the learner's inputs: a learner that normalises its "
                         "observations must start from the teacher (policy=teacher), whose statistics it then keeps; "
                         "or use a learner without obs_norm")
    return lambda x: x


def train(
    env: EnvLike,
    config: GuidedPPOConfig = GuidedPPOConfig(),
    demos: Optional[Demonstrations] = None,
    teacher: Union[None, GaussianPolicy, str, os.PathLike] = None,
    policy: Union[None, GaussianPolicy, str, os.PathLike] = None,
    env_kwargs: Optional[dict] = None,
    quiet: bool = False,
    desc: str = "Guided PPO",
    *,
    resume: Optional[dict] = None,
    update_fn: Callable = ppo.update,
) -> TrainResult:
    """PPO with the guide term: DAPG on ``demos`` (``guide="demos"``) or Kickstarting from ``teacher``.

    Args:
        env: as for ``ppo.train``.
        config: ``GuidedPPOConfig``.
        demos: the expert's demonstrations (``guide="demos"``), e.g. those the clone was fitted on.
        teacher: pi_IL (``guide="teacher"``): a policy or a ``policy.pt`` path; not changed.
        policy: where pi_theta starts: a policy or path whose weights are copied into a network
            built from ``config.ppo.network`` (the clone: DAPG's behaviour-cloning start), or
            None for a fresh one. Not changed.
        resume: a snapshot of an interrupted run with the same arguments (``ppo.train``); the
            guide's weight goes on from the epoch where it stopped.
        update_fn: PPO's minibatch loop (``ppo.update``'s signature, with ``extra_loss``).

    Returns:
        ``ppo.train``'s ``TrainResult``, its history rows also holding ``guide_weight`` and
        ``guide_loss``. Ctrl-C keeps the finished epochs and the policy after the last of them.
    """
    check_config(config, GuidedPPOConfig, "guided_ppo.train")
    if config.guide == "demos" and (not isinstance(demos, Demonstrations) or len(demos) < 1):
        raise ValueError("guide='demos' (DAPG) needs the expert's demonstrations: demos=Demonstrations")
    if config.guide == "teacher" and teacher is None:
        raise ValueError("guide='teacher' (Kickstarting) needs the teacher pi_IL: teacher=<policy or policy.pt>")
    venv = make_vector_env(env, config.ppo.num_envs, env_kwargs)
    try:
        start = None
        if policy is not None:
            source = load_policy(policy) if isinstance(policy, (str, os.PathLike)) else policy
            if not isinstance(source, dict):
                check_policy_fits(source, venv, "the starting policy")
            start = copy_weights(source, policy_for(venv, config.ppo.network, init_log_std=0.0))
            if config.init_log_std is not None:
                start.log_std.data.fill_(config.init_log_std)
        term_teacher, teacher_input = None, None
        if config.guide == "teacher":
            term_teacher = load_policy(teacher) if isinstance(teacher, (str, os.PathLike)) else teacher
            check_policy_fits(term_teacher, venv, "the teacher pi_IL")
            term_teacher = copy.deepcopy(term_teacher).to(config.ppo.network.device).eval()
            teacher_input = _teacher_input(term_teacher, start, config.ppo.network.obs_norm)
        else:
            if tuple(demos.obs.shape[1:]) != tuple(venv.single_observation_space.shape):
                raise ValueError(f"the demonstrations' observations have shape {tuple(demos.obs.shape[1:])}; "
                                 f"the environment's are {tuple(venv.single_observation_space.shape)}")
        device = config.ppo.network.device
        term = GuideTerm(config, demos=None if demos is None else _on(demos, device), teacher=term_teacher,
                         teacher_input=teacher_input)
        first = 0 if resume is None else int(resume["epoch"])
        guided = GuidedUpdate(term, first, update_fn)
        # a learner that normalises and reads the teacher keeps the teacher's statistics fixed (see _teacher_input)
        fixed_norm = config.guide == "teacher" and start is not None and start.obs_norm is not None
        # a fresh pi_theta is built by ppo.train, after seeding (policy=None)
        result = ppo.train(venv, config.ppo, policy=start, quiet=quiet, desc=desc, update_fn=guided,
                           update_obs_norm=not fixed_norm, resume=resume)
    finally:
        if isinstance(env, str):  # close only what we opened
            venv.close()
    result.config = config
    return result


def _on(demos: Demonstrations, device) -> Demonstrations:
    """The demonstrations' tensors on ``device`` (once, not per minibatch)."""
    return Demonstrations(demos.obs.to(device), demos.act.to(device), demos.observation_space, demos.action_space,
                          dict(demos.source), demos.episode)
