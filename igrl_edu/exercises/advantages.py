"""Exercise 2: generalised advantage estimation, eq. (4) when lambda = 1 (``core.gae_advantages``)."""
from __future__ import annotations

from typing import Callable

import torch

from igrl_edu.algorithms import core
from igrl_edu.exercises.engine import (
    CASE_SEED,
    Case,
    Mistake,
    bools,
    floats,
    fresh_seed,
    over_time_first,
    random_shapes,
    run_cases,
)
from igrl_edu.exercises.returns import RETURN_FAMILY


GAE_ARGS = ("rew", "val", "next_val", "terminated", "truncated", "gamma", "gae_lambda")


def _gae_variant(rew, val, next_val, gamma, gae_lambda, zero_bootstrap, cut_sum, decay=None):
    """GAE with explicit masks: delta uses (1 - zero_bootstrap); the sum stops where cut_sum."""
    delta = rew + gamma * next_val * (1.0 - zero_bootstrap.to(rew.dtype)) - val
    keep = 1.0 - cut_sum.to(rew.dtype)
    decay = gamma * gae_lambda if decay is None else decay
    adv, running = torch.zeros_like(rew), torch.zeros_like(rew[0])
    for t in reversed(range(rew.shape[0])):
        running = delta[t] + decay * keep[t] * running
        adv[t] = running
    return adv


def _gae_with_next_row_values(rew, val, next_val, terminated, truncated, gamma, gae_lambda):
    """GAE that takes V(s_(t+1)) from val[t+1], ignoring the final-observation values in next_val."""
    shifted = torch.cat([val[1:], next_val[-1:]])
    return core.gae_advantages(rew, val, shifted, terminated, truncated, gamma, gae_lambda)


GAE_MISTAKES = (
    Mistake(
        "no_reset",
        lambda r, v, nv, term, trunc, g, gae_lambda: _gae_variant(r, v, nv, g, gae_lambda, term, torch.zeros_like(term)),
        "Your advantages run across episode boundaries. After an episode end (terminated OR truncated) the "
        "next step belongs to another episode: stop the sum there, A_t = delta_t + gamma * lambda * "
        "(1 - done_t) * A_(t+1) with done_t = terminated_t | truncated_t.",
    ),
    Mistake(
        "no_reset_at_truncation",
        lambda r, v, nv, term, trunc, g, gae_lambda: _gae_variant(r, v, nv, g, gae_lambda, term, term),
        "At a truncation you keep adding the next episode's advantages. A time limit also ends the episode: "
        "the running sum must stop at terminated | truncated (only delta_t's bootstrap differs between them).",
    ),
    Mistake(
        "no_bootstrap_at_truncation",
        lambda r, v, nv, term, trunc, g, gae_lambda: _gae_variant(r, v, nv, g, gae_lambda, term | trunc, term | trunc),
        "You treat truncation like termination. A time limit is not a terminal state: s_(t+1) still has a "
        "value, so keep gamma * next_val[t] in delta_t where truncated (this is eq. (4)'s gamma^(T-t) V(s_T) "
        "term). Only `terminated` zeroes the bootstrap.",
    ),
    Mistake(
        "bootstrap_at_termination",
        lambda r, v, nv, term, trunc, g, gae_lambda: _gae_variant(r, v, nv, g, gae_lambda, torch.zeros_like(term), term | trunc),
        "You bootstrap from V(s_(t+1)) after a termination. A terminal state has value 0: delta_t = r_t + "
        "gamma * (1 - terminated_t) * next_val[t] - val[t].",
    ),
    Mistake(
        "values_from_next_row",
        _gae_with_next_row_values,
        "At a truncation you use val[t+1] as V(s_(t+1)), but val[t+1] is the value of the FIRST state of the "
        "next episode. Use next_val[t]: it holds V of the last observation before the reset.",
    ),
    Mistake(
        "no_lambda",
        lambda r, v, nv, term, trunc, g, gae_lambda: core.gae_advantages(r, v, nv, term, trunc, g, 1.0),
        "You forgot lambda: the running sum decays by gamma * lambda per step (A_t = delta_t + gamma * lambda * "
        "A_(t+1)), not by gamma alone.",
    ),
    Mistake(
        "no_gamma_in_sum",
        lambda r, v, nv, term, trunc, g, gae_lambda: _gae_variant(r, v, nv, g, gae_lambda, term, term | trunc, decay=gae_lambda),
        "The running sum must decay by gamma * lambda per step; yours decays by lambda alone.",
    ),
    Mistake(
        "td_residual_only",
        lambda r, v, nv, term, trunc, g, gae_lambda: core.gae_advantages(r, v, nv, term, trunc, g, 0.0),
        "Your answer is only the TD residual delta_t (GAE with lambda = 0). Accumulate the later residuals: "
        "A_t = delta_t + gamma * lambda * A_(t+1).",
    ),
    Mistake(
        "off_by_one",
        lambda r, v, nv, term, trunc, g, gae_lambda: g * gae_lambda * core.gae_advantages(r, v, nv, term, trunc, g, gae_lambda),
        "Off by one step of discount: the residual delta_t of step t has weight (gamma lambda)^0 = 1. Use "
        "A_t = delta_t + gamma * lambda * A_(t+1), not gamma * lambda * (delta_t + A_(t+1)).",
    ),
    Mistake(
        "returned_returns",
        lambda r, v, nv, term, trunc, g, gae_lambda: core.gae_advantages(r, v, nv, term, trunc, g, gae_lambda) + v,
        "Your answer is A_t + V(s_t): the value target, not the advantage. Return the advantages (subtract "
        "V(s_t) once, inside delta_t).",
    ),
    Mistake(
        "time_not_first",
        over_time_first(core.gae_advantages),
        "Your answer is right for (T,) inputs but not for (T, N): time is the FIRST dimension; index "
        "rew[t] (a row of N environments), not rew[:, t].",
    ),
)

GAE_HINT = (
    "Two steps. (1) The one-step TD residuals, bootstrapped from next_val[t] unless terminated[t]. (2) A "
    "running sum backwards in time that decays by gamma * lambda per step and stops at either kind of "
    "episode end. Truncation keeps the bootstrap; termination drops it. Lesson 04, section 1 ('GAE with "
    "lambda = 1 is eq. (4)')."
)


def _random_episode_ends(shape, gen) -> tuple:
    """Disjoint terminated / truncated flags, about 10% and 15% of the steps."""
    u = torch.rand(shape, generator=gen)
    return u < 0.1, (u >= 0.1) & (u < 0.25)


def gae_cases(seed: int = CASE_SEED) -> list:
    """Cases for ``check_gae``: hand-made ones (eq. 4, lambda = 0, each kind of end), then random."""
    F, T = False, True
    none2, none3 = bools(F, F), bools(F, F, F)
    cases = [
        Case(
            "lambda = 1 on one trajectory is eq. (4): A = 2.5, 3",
            (floats(1, 2), floats(0.5, 1.0), floats(1.0, 4.0), none2, none2, 0.5, 1.0),
            GAE_ARGS,
        ),
        Case(
            "lambda = 0 is the TD residual: A = 1, 3",
            (floats(1, 2), floats(0.5, 1.0), floats(1.0, 4.0), none2, none2, 0.5, 0.0),
            GAE_ARGS,
        ),
        Case(
            "lambda = 0.5: A = 1.75, 3",
            (floats(1, 2), floats(0.5, 1.0), floats(1.0, 4.0), none2, none2, 0.5, 0.5),
            GAE_ARGS,
        ),
        Case(
            "terminated after step 1 (V(s_2) = 9 must be ignored)",
            (floats(1, 1, 1), floats(0.5, 0.5, 0.5), floats(0.5, 9.0, 0.5), bools(F, T, F), none3, 0.9, 0.8),
            GAE_ARGS,
        ),
        Case(
            "truncated after step 1 (bootstrap from next_val = 2, not val[2] = 0.3)",
            (floats(1, 1, 1), floats(0.5, 0.5, 0.3), floats(0.5, 2.0, 0.5), none3, bools(F, T, F), 0.9, 0.8),
            GAE_ARGS,
        ),
        Case(
            "a single step, truncated",
            (floats(1.0), floats(0.5), floats(2.0), bools(F), bools(T), 0.9, 0.95),
            GAE_ARGS,
        ),
        Case(
            "two environments (T=4, N=2): one terminates, the other is truncated",
            (
                torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.0, 1.0]]),
                torch.tensor([[0.2, 0.1], [0.4, 0.3], [0.6, 0.5], [0.8, 0.7]]),
                torch.tensor([[0.4, 0.3], [5.0, 0.5], [0.8, 3.0], [0.9, 0.6]]),
                torch.tensor([[F, F], [T, F], [F, F], [F, F]]),
                torch.tensor([[F, F], [F, F], [F, T], [F, F]]),
                0.9,
                0.9,
            ),
            GAE_ARGS,
        ),
    ]
    gen = torch.Generator().manual_seed(seed)
    params = ((0.99, 0.95), (0.9, 0.5), (0.99, 0.95), (0.8, 0.9), (0.95, 0.7), (0.99, 0.95), (0.9, 0.8))
    for shape, (gamma, gae_lambda) in zip(random_shapes(), params):
        rew, val = torch.randn(shape, generator=gen), torch.randn(shape, generator=gen)
        terminated, truncated = _random_episode_ends(shape, gen)
        # as in a rollout: V(s_(t+1)) is the next row's value, except after an episode end
        # (the final observation's value) and after the last step
        next_val = torch.randn(shape, generator=gen)
        inside = ~(terminated | truncated)[:-1]
        next_val[:-1] = torch.where(inside, val[1:], next_val[:-1])
        cases.append(
            Case(
                f"random, shape {shape}, gamma = {gamma}, lambda = {gae_lambda}",
                (rew, val, next_val, terminated, truncated, gamma, gae_lambda),
                GAE_ARGS,
            )
        )
    return cases


def check_gae(fn: Callable, quiet: bool = False) -> bool:
    """Check a student's GAE(gamma, lambda) advantages against ``core.gae_advantages``.

    A_t = sum_l (gamma gae_lambda)^l delta_(t+l) within an episode, with
    delta_t = r_t + gamma (1 - terminated_t) V(s_(t+1)) - V(s_t). With gae_lambda = 1 on one
    trajectory this is eq. (4) (errata.md, erratum 5).

    Args:
        fn: ``fn(rew, val, next_val, terminated, truncated, gamma, gae_lambda) -> adv``; the first five
            (T,) or (T, N) tensors (``next_val[t]`` = V(s_(t+1)), the final observation's value
            where the episode was truncated after step t), gamma and gae_lambda floats.
        quiet: don't print the success line.

    Returns:
        True if every case passes.

    Raises:
        ExerciseError: the first failing case, with a hint.
        ReferenceUsedError: the function uses ``returns.RETURN_FAMILY`` or the checkers' code
            (``core.td_residuals`` is allowed: it is part of the way, not the answer).
    """
    return run_cases("check_gae", fn, core.gae_advantages, gae_cases(fresh_seed()), GAE_MISTAKES, GAE_HINT, quiet=quiet,
                     forbidden=RETURN_FAMILY)
