"""Exercise 3: PPO's clipped surrogate objective, eq. (5) corrected (``core.clipped_surrogate``)."""
from __future__ import annotations

from typing import Callable, Optional

import torch

from igrl_edu.algorithms import core, ppo
from igrl_edu.exercises.engine import (
    CASE_SEED,
    Case,
    Mistake,
    format_value,
    format_hint,
    floats,
    fresh_seed,
    random_shapes,
    run_cases,
)

#: The surrogate and the PPO code that computes it (per-sample objectives are -loss of one-sample minibatches).
SURROGATE_FORBIDDEN = {"core.clipped_surrogate": core.clipped_surrogate, "ppo.ppo_losses": ppo.ppo_losses,
                       "ppo.update": ppo.update}

SURROGATE_ARGS = ("ratio", "adv", "clip_eps")

SURROGATE_MISTAKES = (
    Mistake(
        "clipped_product",
        lambda r, a, e: torch.minimum(r * a, torch.clamp(r * a, 1 - e, 1 + e)),
        "You clipped the product R*A, as eq. (5) is PRINTED in the paper; that is a misprint (errata.md, "
        "erratum 4). PPO clips the RATIO, not the product (lesson 04, section 3). Clipping R*A bounds the "
        "objective by the size of A instead of bounding how far the policy moved: at R = 1 a sample with "
        "A > 1+eps is already clipped and gets no gradient at all.",
    ),
    Mistake(
        "max_instead_of_min",
        lambda r, a, e: torch.maximum(r * a, torch.clamp(r, 1 - e, 1 + e) * a),
        "Use min, not max. PPO keeps the PESSIMISTIC of the clipped and unclipped objectives, so that moving "
        "the ratio far from 1 never looks better than moving it to the clip edge.",
    ),
    Mistake(
        "clip_only",
        lambda r, a, e: torch.clamp(r, 1 - e, 1 + e) * a,
        "You return only clip(R, 1-eps, 1+eps) * A. Take the minimum with the unclipped R * A as well: "
        "without it, a ratio that moved the WRONG way (e.g. R < 1-eps for A > 0) is clipped too and its "
        "gradient is lost.",
    ),
    Mistake(
        "no_clip",
        lambda r, a, e: r * a,
        "Your answer is R * A, the unclipped surrogate (TRPO's without its constraint). Clip the ratio: "
        "min(R*A, clip(R, 1-eps, 1+eps) * A).",
    ),
    Mistake(
        "negated",
        lambda r, a, e: -core.clipped_surrogate(r, a, e),
        "Your answer has the wrong sign: return the objective to MAXIMISE, min(R*A, clip(R)*A). The trainer "
        "turns it into a loss itself (policy_loss = -mean(...)).",
    ),
    Mistake(
        "clip_around_zero",
        lambda r, a, e: torch.minimum(r * a, torch.clamp(r, -e, e) * a),
        "The clip interval is [1-eps, 1+eps], around R = 1 (the old policy), not [-eps, eps].",
    ),
    Mistake(
        "mean_not_min",
        lambda r, a, e: 0.5 * (r * a + torch.clamp(r, 1 - e, 1 + e) * a),
        "Take the elementwise minimum (torch.minimum) of R*A and clip(R)*A, not their average.",
    ),
)

SURROGATE_HINT = (
    "Eq. (5) as PPO means it (errata.md, erratum 4; lesson 04, section 3), elementwise with torch "
    "operations. Check both signs of A: for A > 0 the objective stops growing above R = 1+eps; for A < 0 "
    "it stops growing below R = 1-eps; a ratio that moved the wrong way is never clipped."
)


def surrogate_cases(seed: int = CASE_SEED) -> list:
    """Cases for ``check_clipped_surrogate``: ratio 1, both sides of the clip, both signs of A."""
    cases = [
        Case(
            "ratio 1 (theta = theta_old): the objective is A",
            (floats(1, 1, 1), floats(2, -1, 0.5), 0.2),
            SURROGATE_ARGS,
        ),
        Case(
            "A > 0: 0.5, 1.1 pass, 1.5 is clipped to 1.2",
            (floats(0.5, 1.1, 1.5), floats(1, 1, 1), 0.2),
            SURROGATE_ARGS,
        ),
        Case(
            "A < 0: 0.5 is clipped to 0.8, 0.9 and 1.5 pass",
            (floats(0.5, 0.9, 1.5), floats(-1, -1, -1), 0.2),
            SURROGATE_ARGS,
        ),
        Case("R = 3, A = 0.5: min(1.5, 1.2 * 0.5) = 0.6", (floats(3.0), floats(0.5), 0.2), SURROGATE_ARGS),
        Case("A = 2 at R = 1.05: inside the clip, 2.1", (floats(1.05), floats(2.0), 0.2), SURROGATE_ARGS),
        Case(
            "both signs, both sides (T=2, N=3), eps = 0.1",
            (
                torch.tensor([[0.7, 1.0, 1.4], [0.7, 1.0, 1.4]]),
                torch.tensor([[1.5, 1.5, 1.5], [-1.5, -1.5, -1.5]]),
                0.1,
            ),
            SURROGATE_ARGS,
        ),
    ]
    gen = torch.Generator().manual_seed(seed)
    for shape, eps in zip(random_shapes(), (0.2, 0.2, 0.1, 0.3, 0.2, 0.25, 0.2)):
        ratio = torch.exp(0.4 * torch.randn(shape, generator=gen))  # both sides of [1-eps, 1+eps]
        adv = 2.0 * torch.randn(shape, generator=gen)
        cases.append(Case(f"random, shape {shape}, eps = {eps}", (ratio, adv, eps), SURROGATE_ARGS))
    return cases


def _surrogate_gradient_check(fn: Callable) -> Optional[tuple]:
    """The student's objective must be differentiable in the ratio, with PPO's gradient."""
    ratio = floats(0.5, 0.95, 1.5, 0.5, 1.05, 1.5)
    adv = floats(1, 1, 1, -1, -1, -1)
    student_ratio = ratio.clone().requires_grad_(True)
    out = fn(student_ratio, adv, 0.2)
    if not isinstance(out, torch.Tensor) or not out.requires_grad:
        return (
            "no gradient flows from your objective back to the ratio (it is a constant for autograd).\n"
            f"  inputs: ratio = {format_value(ratio)}, adv = {format_value(adv)}, clip_eps = 0.2\n"
            + format_hint("PPO differentiates the objective with respect to theta through R. Use torch operations "
                    "only: no .item(), .numpy(), .detach(), torch.no_grad() or torch.tensor(...) around the ratio."),
            "no_gradient",
        )
    (grad,) = torch.autograd.grad(out.sum(), student_ratio, allow_unused=True)
    ref_ratio = ratio.clone().requires_grad_(True)
    core.clipped_surrogate(ref_ratio, adv, 0.2).sum().backward()
    if grad is None or not torch.allclose(grad, ref_ratio.grad, atol=1e-6):
        return (
            "your objective has the right values but the wrong gradient with respect to the ratio.\n"
            f"  inputs:   ratio = {format_value(ratio)}, adv = {format_value(adv)}, clip_eps = 0.2\n"
            f"  expected d(objective)/d(ratio) = {format_value(ref_ratio.grad)}\n"
            f"  got                            = {format_value(grad)}\n"
            + format_hint("Where the clip is active the gradient must be 0; elsewhere it is A. Don't build the answer "
                    "from detached values."),
            "wrong_gradient",
        )
    return None


def check_clipped_surrogate(fn: Callable, quiet: bool = False) -> bool:
    """Check a student's clipped surrogate objective against ``core.clipped_surrogate``.

    Per sample, to be maximised: min(R_t A_t, clip(R_t, 1 - eps, 1 + eps) A_t), the correct
    eq. (5) (the paper prints clip(R_t A_t, 1 +- eps), errata.md, erratum 4). The last case checks
    that gradients flow to the ratio and equal PPO's.

    Args:
        fn: ``fn(ratio, adv, clip_eps) -> objective``; ``ratio`` and ``adv`` (T,) or (T, N).
        quiet: don't print the success line.

    Returns:
        True if every case passes.

    Raises:
        ExerciseError: the first failing case, with a hint.
    """
    return run_cases(
        "check_clipped_surrogate", fn, core.clipped_surrogate, surrogate_cases(fresh_seed()), SURROGATE_MISTAKES,
        SURROGATE_HINT, extra_checks=(_surrogate_gradient_check,), quiet=quiet, forbidden=SURROGATE_FORBIDDEN,
    )
