"""Exercise 4b: IBRL's reward hook, the piece that turns PPO into IBRL (``ibrl.ImitationBonus``).

``ppo.train(..., reward_bonus=hook)`` calls ``hook(obs, act, logp_theta) -> bonus`` once per epoch,
on the epoch's env observations s_t (raw: as the environments returned them), the raw sampled
actions a_t (not clipped to the box) and log pi_theta(a_t|x_t). The student writes a factory::

    make_bonus(il_policy, bonus_lambda) -> hook

whose hook evaluates pi_IL's log-density of those actions in those states and returns the eq. (6)
bonus. The work is in reading pi_IL correctly: its network reads ``il_policy.normalize(obs)`` (it
may have observation statistics of its own), its density is evaluated at the raw action, and
the bonus is part of the reward, so it carries no gradient.

``check_imitation_hook`` compares the hook with ``ibrl.ImitationBonus(il_policy, bonus_lambda)``.
"""
from __future__ import annotations

import copy
from typing import Callable, Optional

import torch

from igrl_edu.algorithms import ibrl
from igrl_edu.exercises.engine import (
    CASE_SEED,
    Case,
    ExerciseError,
    Mistake,
    format_value,
    format_hint,
    fresh_seed,
    guard_for,
    refuse_reference,
    run_cases,
)
from igrl_edu.policies import GaussianPolicy

EXERCISE = "check_imitation_hook"
HOOK_ARGS = ("il_policy", "bonus_lambda", "obs", "act", "logp_theta")
#: The hook may not use the library's hook, nor IBRL's trainer that makes one (the formula
#: ``ibrl.imitation_bonus`` is allowed).
HOOK_FORBIDDEN = {"ibrl.ImitationBonus": ibrl.ImitationBonus, "ibrl.train": ibrl.train}
OBS_DIM = 4
#: The driving action box: steer in [-1, 1], brake and throttle in [0, 1].
ACTION_LOW, ACTION_HIGH = (-1.0, 0.0, 0.0), (1.0, 1.0, 1.0)


class Clone:
    """pi_IL as a case argument, with a short description for the failure message."""

    def __init__(self, policy: GaussianPolicy, description: str):
        self.policy, self.description = policy, description

    def __repr__(self) -> str:
        return self.description


def _clone_policy(seed: int, obs_norm: bool) -> Clone:
    """A small pi_IL: a fitted-looking sigma and, with ``obs_norm``, observation statistics of its own."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        policy = GaussianPolicy((OBS_DIM,), ACTION_LOW, ACTION_HIGH, hidden=(8,), obs_norm=obs_norm)
        with torch.no_grad():
            policy.mu_head.weight.normal_(0.0, 0.5)  # a mean that depends on the state
            policy.log_std.copy_(torch.tensor([-1.5, -2.0, -1.2]))
            if obs_norm:
                policy.obs_norm.mean.copy_(torch.tensor([2.0, -1.0, 0.5, 3.0]))
                policy.obs_norm.var.copy_(torch.tensor([4.0, 0.25, 1.0, 9.0]))
    norm = ("with its own observation statistics (obs_norm: mean (2, -1, 0.5, 3), var (4, 0.25, 1, 9))"
            if obs_norm else "without observation statistics")
    return Clone(policy.eval(), f"a GaussianPolicy on 4-D observations, sigma = exp(-1.5, -2, -1.2), {norm}")


def hook_cases(seed: int = CASE_SEED) -> list:
    """Cases for ``check_imitation_hook``: raw observations, actions inside and outside the box, one sample."""
    plain, normed = _clone_policy(seed, False), _clone_policy(seed + 1, True)
    gen = torch.Generator().manual_seed(seed)

    def states(m):
        return torch.tensor([2.0, -1.0, 0.5, 3.0]) + torch.tensor([2.0, 0.5, 1.0, 3.0]) * torch.randn(m, OBS_DIM, generator=gen)

    def inside(m):
        return torch.stack([2 * torch.rand(m, generator=gen) - 1, torch.rand(m, generator=gen), torch.rand(m, generator=gen)], 1)

    def outside(m):  # pi_theta's raw samples: about half of them outside the box
        return torch.tensor([0.0, 0.1, 0.3]) + 0.8 * torch.randn(m, 3, generator=gen)

    def logp(m):
        return 1.5 * torch.randn(m, generator=gen) - 1.0

    return [
        Case("actions inside the box, pi_IL without observation statistics",
             (plain, 0.05, states(6), inside(6), logp(6)), HOOK_ARGS),
        Case("pi_IL normalises its observations (obs_norm); actions inside the box",
             (normed, 0.1, states(6), inside(6), logp(6)), HOOK_ARGS),
        Case("raw actions outside the box (pi_theta's samples are not clipped)",
             (plain, 0.05, states(8), outside(8), logp(8)), HOOK_ARGS),
        Case("a single sample", (normed, 0.2, states(1), outside(1), logp(1)), HOOK_ARGS),
        Case("an epoch of 2500 samples, lambda = 0.2", (normed, 0.2, states(2500), outside(2500), logp(2500)), HOOK_ARGS),
    ]


def _reference(il: Clone, bonus_lambda, obs, act, logp_theta):
    return ibrl.ImitationBonus(il.policy, bonus_lambda)(obs, act, logp_theta)


def _wrong(density: Callable) -> Callable:
    """A hook whose log pi_IL is ``density(policy, obs, act)``, and the eq. (6) formula."""

    @torch.no_grad()
    def wrong(il: Clone, bonus_lambda, obs, act, logp_theta):
        return bonus_lambda * (density(il.policy, obs, act) - logp_theta)

    return wrong


@torch.no_grad()
def _only_expert_term(il: Clone, bonus_lambda, obs, act, logp_theta):
    return bonus_lambda * il.policy.log_prob(il.policy.normalize(obs), act)


HOOK_MISTAKES = (
    Mistake("not_normalised", _wrong(lambda p, obs, act: p.log_prob(obs, act)),
            "pi_IL's network reads normalised observations when it has statistics of its own: evaluate "
            "il_policy.log_prob(il_policy.normalize(obs), act). The hook receives the RAW env observations, because "
            "pi_IL's statistics are not pi_theta's."),
    Mistake("clipped_actions", _wrong(lambda p, obs, act: p.log_prob(p.normalize(obs), p.clip(act))),
            "You clipped the actions to the box. Eq. (6) compares two densities at ONE point, the raw sample a_t, "
            "at which log pi_theta was evaluated too (errata.md, erratum 7; lesson 06)."),
    Mistake("density_at_its_mean", _wrong(lambda p, obs, act: p.log_prob(p.normalize(obs), p(p.normalize(obs)))),
            "You evaluated pi_IL at its own mean action, which ignores the action taken. Evaluate it at the sampled "
            "action `act`."),
    Mistake("wrong_sign", lambda il, lam, obs, act, logp: -_reference(il, lam, obs, act, logp),
            "Wrong sign: the bonus is positive where pi_IL finds the action MORE likely than pi_theta does."),
    Mistake("no_lambda", lambda il, lam, obs, act, logp: _reference(il, lam, obs, act, logp) / lam,
            "You forgot lambda (bonus_lambda), the weight of the bonus against the env reward."),
    Mistake("only_expert_term", _only_expert_term,
            "You dropped -log pi_theta: without it the bonus has no entropy term and pushes pi_theta's std to 0 "
            "(errata.md, erratum 8)."),
)


HOOK_HINT = (
    "Three things to get right: which input pi_IL's network reads (il_policy.normalize of the raw observation), "
    "at which action its density is evaluated (the raw sample), and that the bonus is a reward, not a loss. Lesson "
    "06, section 1, and errata.md, errata 7 and 8."
)


def _no_gradient_check(student: Callable) -> Optional[tuple]:
    """The bonus is part of the reward: it must carry no autograd graph back into pi_IL."""
    case = hook_cases(fresh_seed())[1]
    out = student(*case.args)
    if isinstance(out, torch.Tensor) and out.requires_grad:
        return ("your bonus carries a gradient back into pi_IL's parameters.\n"
                f"  inputs: {case.name}; bonus = {format_value(out.detach())}\n"
                + format_hint("The bonus is absorbed into the reward (eq. 6): PPO never differentiates it. Compute it under "
                        "torch.no_grad() (or detach it): otherwise every epoch builds a graph through pi_IL for "
                        "nothing."),
                "keeps_gradient")
    return None


def check_imitation_hook(make_bonus: Callable, quiet: bool = False) -> bool:
    """Check a student's IBRL reward hook against ``ibrl.ImitationBonus``.

    Args:
        make_bonus: ``make_bonus(il_policy, bonus_lambda) -> hook`` with
            ``hook(obs, act, logp_theta) -> bonus``: raw env observations (M, *obs_shape), raw
            sampled actions (M, A), log pi_theta(a|x) (M,) -> the eq. (6) bonus (M,).
        quiet: don't print the success line.

    Returns:
        True if every case passes.

    Raises:
        ExerciseError: the first failing case, with a hint; ``ReferenceUsedError`` if the hook
        uses ``ibrl.ImitationBonus``.
    """
    if not callable(make_bonus):
        raise TypeError(f"{EXERCISE} needs a function; got {type(make_bonus).__name__}")
    refuse_reference(EXERCISE, make_bonus, HOOK_FORBIDDEN)
    guard = guard_for(EXERCISE, HOOK_FORBIDDEN)

    def student(il: Clone, bonus_lambda, obs, act, logp_theta):
        # a copy: the hook may not change pi_IL; both the factory and the hook run under the guard
        hook = guard.call(make_bonus, copy.deepcopy(il.policy), bonus_lambda)
        if not callable(hook):
            raise ExerciseError(f"{EXERCISE}: make_bonus returned a {type(hook).__name__}, not a function.\n"
                                + format_hint("make_bonus(il_policy, bonus_lambda) must RETURN the hook, a function "
                                        "hook(obs, act, logp_theta) -> bonus (define it inside and return it)."),
                                EXERCISE, "make_bonus", "no_hook")
        refuse_reference(EXERCISE, hook, HOOK_FORBIDDEN)
        return guard.call(hook, obs, act, logp_theta)

    return run_cases(EXERCISE, student, _reference, hook_cases(fresh_seed()), HOOK_MISTAKES, HOOK_HINT,
                     extra_checks=(_no_gradient_check,), quiet=quiet, forbidden=HOOK_FORBIDDEN, guard=False)


__all__ = ["HOOK_MISTAKES", "check_imitation_hook", "hook_cases"]
