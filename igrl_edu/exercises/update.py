"""Exercise 5: PPO's update, the minibatch loop (``ppo.update``) and its losses (``ppo.ppo_losses``).

The student writes a function with the signature of ``ppo.update``::

    update_fn(policy, value_fn, optimizer, batch, config, generator, surrogate_fn, train_policy=True) -> dict

which ``ppo.train(..., update_fn=)`` calls once per epoch. ``check_ppo_update`` runs it and the
library's ``ppo.update`` on the same small problem (the same networks, optimizer, batch, config
and generator seed) and compares

1. the dict it returns (``policy_loss``, ``value_loss``, ``entropy``, ``approx_kl``, ``clip_frac``:
   the trainer writes them into its history);
2. every parameter of the policy and the value function after the update;
3. the diagnostics, key by key.

The problems are in float64, so that a right answer agrees to ~1e-12 and the tolerance (1e-6)
only has to absorb harmless differences of order (e.g. ``eps`` in the normalisation).

Diagnosis of a wrong answer, from the most to the least direct evidence: the optimizer's
``step``/``zero_grad`` calls are counted; the generator's state shows whether the minibatches
were drawn from it; then the student's parameters are compared with those of the reference
run with one typical slip (a ``Mistake``), on every case. Each slip is made by changing what
the reference is given (its config, its batch, its surrogate or its optimizer), never by a
second copy of the update, so that the slips follow ``ppo.update`` wherever it goes.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Optional

import torch

from igrl_edu.algorithms import core, ppo
from igrl_edu.algorithms.rollout import Batch
from igrl_edu.exercises.engine import (
    CASE_SEED,
    Case,
    ExerciseError,
    Mistake,
    diagnose_mistake,
    format_hint,
    private_copy,
    without_reference,
)
from igrl_edu.policies import GaussianPolicy, make_value

#: What the update must return: the trainer's history columns, means over all minibatch steps.
UPDATE_KEYS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
#: The library functions the student's update may not call: the update itself and its losses.
UPDATE_FORBIDDEN = {"ppo.update": ppo.update, "ppo.ppo_losses": ppo.ppo_losses}
#: Tolerances in float64: a right answer agrees to ~1e-12.
PARAM_RTOL, PARAM_ATOL = 1e-5, 1e-6
STAT_RTOL, STAT_ATOL = 1e-5, 1e-7
#: The small problem: observation and action sizes, hidden width.
OBS_DIM, ACT_DIM, HIDDEN = 5, 2, (8,)

EXERCISE = "check_ppo_update"


@dataclass(frozen=True)
class UpdateCase:
    """One update to compare: a config, a batch size, a seed, and how the update is called.

    Attributes:
        name: shown in the failure message.
        config: the ``PPOConfig`` passed to the update (its update fields matter here).
        n_samples: samples M in the batch.
        seed: builds the networks and the batch, and seeds the generator.
        train_policy: the argument of that name (False: RRI's value warm-up).
        surrogate: the ``surrogate_fn`` passed (None: ``core.clipped_surrogate``).
        stale_logp: noise on log pi_old, so that ratios start away from 1 (as after many steps).
    """

    name: str
    config: ppo.PPOConfig
    n_samples: int
    seed: int
    train_policy: bool = True
    surrogate: Optional[Callable] = None
    stale_logp: float = 0.0

    @property
    def surrogate_fn(self) -> Callable:
        return core.clipped_surrogate if self.surrogate is None else self.surrogate

    def settings(self) -> str:
        c = self.config
        return (f"update_epochs={c.update_epochs}, minibatch_size={c.minibatch_size} of {self.n_samples} samples, "
                f"lr={c.lr:g}, clip_eps={c.clip_eps:g}, norm_adv={c.norm_adv}, vf_coef={c.vf_coef:g}, "
                f"ent_coef={c.ent_coef:g}, max_grad_norm={c.max_grad_norm:g}, target_kl={c.target_kl}, "
                f"train_policy={self.train_policy}, surrogate_fn={getattr(self.surrogate_fn, '__name__', 'a function')}")


def _config(**overrides) -> ppo.PPOConfig:
    # one global gradient norm, the form the homework teaches (ppo.update clips per network by default)
    settings = dict(steps_per_epoch=64, minibatch_size=16, update_epochs=2, lr=1e-2, clip_grad="global")
    settings.update(overrides)
    return ppo.PPOConfig(**settings)


def unclipped_surrogate(ratio, adv, clip_eps):
    """R * A: a surrogate_fn other than the default, to see that the update uses the one it is given."""
    return ratio * adv


def update_cases(seed: int = CASE_SEED) -> list:
    """The cases of ``check_ppo_update``: from one pass to early stopping, value-only and another surrogate."""
    return [
        UpdateCase("one pass over 48 samples in minibatches of 16 (3 steps)",
                   _config(steps_per_epoch=48, update_epochs=1), 48, seed),
        UpdateCase("4 passes of 4 minibatches, stale log-probabilities (the clip is active)",
                   _config(update_epochs=4, lr=3e-2), 64, seed + 1, stale_logp=0.3),
        UpdateCase("a ragged last minibatch (50 samples, minibatches of 16), entropy bonus, raw advantages",
                   _config(steps_per_epoch=50, update_epochs=3, norm_adv=False, ent_coef=0.05, vf_coef=1.0,
                           max_grad_norm=10.0), 50, seed + 2),
        UpdateCase("target_kl = 0.003 stops the passes early",
                   _config(update_epochs=8, lr=5e-2, target_kl=0.003), 64, seed + 3),
        UpdateCase("train_policy=False (RRI's value warm-up): only the value loss is minimised",
                   _config(update_epochs=2), 64, seed + 4, train_policy=False),
        UpdateCase("surrogate_fn = unclipped R * A: the update must use the surrogate it is given",
                   _config(update_epochs=2, lr=3e-2), 64, seed + 5, surrogate=unclipped_surrogate, stale_logp=0.3),
    ]


# --------------------------------------------------------------------------------------------
# Running an update on a case
# --------------------------------------------------------------------------------------------


class CountingAdam(torch.optim.Adam):
    """Adam that counts its ``step`` and ``zero_grad`` calls (for the diagnosis).

    ``skip_zero_grad`` makes ``zero_grad`` do nothing: the reference run with that slip.
    """

    def __init__(self, params, skip_zero_grad: bool = False, **kwargs):
        super().__init__(params, **kwargs)
        self.steps, self.zero_grads, self.skip_zero_grad = 0, 0, skip_zero_grad

    def step(self, closure=None):
        self.steps += 1
        return super().step(closure)

    def zero_grad(self, set_to_none: bool = True) -> None:
        self.zero_grads += 1
        if not self.skip_zero_grad:
            super().zero_grad(set_to_none)


class InOrderBatch(Batch):
    """A batch that hands out its minibatches in storage order, whatever indices it is asked for.

    An update asks for ``batch[perm[lo:lo + minibatch_size]]`` for lo = 0, mb, 2 mb, ... in
    every pass (``ppo.update`` through ``batch.minibatches(perm, mb)``); this batch answers the
    k-th request with samples ``[lo, lo + mb)`` instead: the reference run of an update that does
    not shuffle.
    """

    def __init__(self, batch: Batch, minibatch_size: int):
        super().__init__(batch.obs, batch.act, batch.logp, batch.adv, batch.ret)
        self._mb, self._requests = minibatch_size, 0

    def __getitem__(self, idx) -> Batch:
        per_pass = math.ceil(len(self) / self._mb)
        lo = (self._requests % per_pass) * self._mb
        self._requests += 1
        return Batch.__getitem__(self, slice(lo, lo + self._mb))

    def minibatches(self, perm: torch.Tensor, size: int):
        for lo in range(0, len(perm), size):
            yield Batch.__getitem__(self, slice(lo, lo + size))


@dataclass
class Problem:
    """The networks, optimizer, batch and generator of one case (fresh for every run)."""

    policy: GaussianPolicy
    value_fn: torch.nn.Module
    optimizer: CountingAdam
    batch: Batch
    generator: torch.Generator


def make_problem(case: UpdateCase, skip_zero_grad: bool = False) -> Problem:
    """The same problem every time for a case: float64 networks, an Adam as ``ppo.train`` makes it."""
    with torch.random.fork_rng():  # the notebook's own random state is left alone
        torch.manual_seed(case.seed)
        policy = GaussianPolicy((OBS_DIM,), [-1.0] * ACT_DIM, [1.0] * ACT_DIM, hidden=HIDDEN).double()
        value_fn = make_value(policy).double()
        obs = torch.randn(case.n_samples, OBS_DIM, dtype=torch.float64)
        with torch.no_grad():
            dist = policy.distribution(obs)
            act = dist.sample()
            logp = dist.log_prob(act) + case.stale_logp * torch.randn(case.n_samples, dtype=torch.float64)
        adv = 1.5 * torch.randn(case.n_samples, dtype=torch.float64) + 0.3  # a mean and a spread to normalise
        ret = torch.randn(case.n_samples, dtype=torch.float64) + 0.5
    params = [p for p in list(policy.parameters()) + list(value_fn.parameters()) if p.requires_grad]
    optimizer = CountingAdam(params, skip_zero_grad=skip_zero_grad, lr=case.config.lr, eps=1e-5, foreach=True)
    return Problem(policy, value_fn, optimizer, Batch(obs, act, logp, adv, ret), torch.Generator().manual_seed(case.seed))


@dataclass
class Outcome:
    """What one run of an update left behind."""

    stats: object  # what the update returned
    params: torch.Tensor  # every parameter after the update, flattened: policy's, then value's
    names: list  # (name, numel) per parameter, in that order
    steps: int  # optimizer.step() calls
    zero_grads: int  # optimizer.zero_grad() calls
    drew_from_generator: bool  # the generator's state changed


def flat_parameters(problem: Problem) -> tuple:
    named = [(f"policy.{n}", p) for n, p in problem.policy.named_parameters()]
    named += [(f"value_fn.{n}", p) for n, p in problem.value_fn.named_parameters()]
    flat = torch.cat([p.detach().flatten() for _, p in named])
    return flat, [(n, p.numel()) for n, p in named]


def run_update(update_fn: Callable, case: UpdateCase, *, config: Optional[ppo.PPOConfig] = None,
               batch: Optional[Callable[[Batch], Batch]] = None, surrogate_fn: Optional[Callable] = None,
               train_policy: Optional[bool] = None, skip_zero_grad: bool = False) -> Outcome:
    """Run ``update_fn`` on a fresh copy of ``case``'s problem; the keywords change what it is given."""
    problem = make_problem(case, skip_zero_grad)
    start = problem.generator.get_state()
    given = problem.batch if batch is None else batch(problem.batch)
    stats = update_fn(problem.policy, problem.value_fn, problem.optimizer, given, config or case.config,
                      problem.generator, surrogate_fn or case.surrogate_fn,
                      train_policy=case.train_policy if train_policy is None else train_policy)
    params, names = flat_parameters(problem)
    return Outcome(stats, params, names, problem.optimizer.steps, problem.optimizer.zero_grads,
                   not torch.equal(start, problem.generator.get_state()))


# --------------------------------------------------------------------------------------------
# Typical slips, as changes to what the reference is given
# --------------------------------------------------------------------------------------------


def _with(config: ppo.PPOConfig, **fields) -> ppo.PPOConfig:
    """``config`` with fields set without validation (a negative ent_coef imitates a sign slip)."""
    out = dataclasses.replace(config)
    for name, value in fields.items():
        object.__setattr__(out, name, value)
    return out


def _whole_batch_normalised(batch: Batch) -> Batch:
    return Batch(batch.obs, batch.act, batch.logp, core.normalize(batch.adv), batch.ret)


def _in_order(case: UpdateCase) -> Callable[[Batch], Batch]:
    return lambda batch: InOrderBatch(batch, case.config.minibatch_size)


def _slip(change: Callable[[UpdateCase], dict]) -> Callable[[UpdateCase], torch.Tensor]:
    """The parameters after ``ppo.update`` run with one change: ``change(case)`` are ``run_update``'s keywords."""
    return lambda case: run_update(ppo.update, case, **change(case)).params


UPDATE_MISTAKES = (
    Mistake("no_shuffle", _slip(lambda c: dict(batch=_in_order(c))),
            "Your minibatches are the same contiguous slices in every pass: shuffle. Draw one permutation of the "
            "batch per pass with torch.randperm(len(batch), generator=generator), and cut the minibatches from it."),
    Mistake("no_zero_grad", _slip(lambda c: dict(skip_zero_grad=True)),
            "Your gradients pile up from one minibatch to the next: call optimizer.zero_grad() before every "
            "backward(). PyTorch ADDS each backward's gradient to .grad."),
    Mistake("adv_normalised_over_batch", _slip(lambda c: dict(batch=_whole_batch_normalised, config=_with(c.config, norm_adv=False))),
            "You normalise the advantages once over the whole batch. The library (like CleanRL) normalises them per "
            "MINIBATCH, with the minibatch's own mean and std (core.normalize(mb.adv)), when config.norm_adv is True."),
    Mistake("adv_not_normalised", _slip(lambda c: dict(config=_with(c.config, norm_adv=False))),
            "You never normalise the advantages. With config.norm_adv True (the default), normalise each minibatch's "
            "advantages with core.normalize before the surrogate."),
    Mistake("adv_normalised_always", _slip(lambda c: dict(config=_with(c.config, norm_adv=True))),
            "You normalise the advantages although config.norm_adv is False: read the flag."),
    Mistake("value_loss_without_half", _slip(lambda c: dict(config=_with(c.config, vf_coef=2 * c.config.vf_coef))),
            "Your value loss is twice the library's: it is HALF the mean squared error, 0.5 * mean((V - G)^2), "
            "weighted by config.vf_coef (lesson 04, 'PPO in the library')."),
    Mistake("no_grad_clipping", _slip(lambda c: dict(config=_with(c.config, max_grad_norm=1e12))),
            "You do not clip the gradient. After backward() and before step(), clip the global norm of all "
            "parameters' gradients to config.max_grad_norm: torch.nn.utils.clip_grad_norm_(params, max_norm), with "
            "params the optimizer's (optimizer.param_groups)."),
    Mistake("entropy_sign", _slip(lambda c: dict(config=_with(c.config, ent_coef=-c.config.ent_coef))),
            "Your entropy term has the wrong sign: the entropy is a BONUS, so the loss SUBTRACTS ent_coef * entropy "
            "(minimising the loss raises the entropy)."),
    Mistake("ignores_train_policy", _slip(lambda c: dict(train_policy=True)),
            "With train_policy=False only the value function may learn (RRI's warm-up): minimise "
            "config.vf_coef * value_loss alone, so that the policy gets no gradient."),
    Mistake("ignores_surrogate_fn", _slip(lambda c: dict(surrogate_fn=core.clipped_surrogate)),
            "Use the surrogate_fn you are given (the trainer passes the one it was given, e.g. your HW2 function): "
            "don't call core.clipped_surrogate or your own by name."),
    Mistake("ignores_target_kl", _slip(lambda c: dict(config=_with(c.config, target_kl=None))),
            "With config.target_kl set, stop the passes early: after each pass, if the mean approx_kl of that pass's "
            "minibatches exceeds target_kl, skip the remaining passes."),
    Mistake("ratio_inverted", _slip(lambda c: dict(surrogate_fn=lambda r, a, e: c.surrogate_fn(1.0 / r, a, e))),
            "Your ratio is upside down: R = pi_theta / pi_old, i.e. exp(log pi_theta(a|x) - batch.logp), with the "
            "NEW log-probability first."),
    Mistake("policy_loss_sign", _slip(lambda c: dict(surrogate_fn=lambda r, a, e: -c.surrogate_fn(r, a, e))),
            "Your policy loss has the wrong sign: the surrogate is to be MAXIMISED, so the loss to minimise is MINUS "
            "its mean."),
)

UPDATE_HINT = (
    "Check, in order: one permutation per pass from `generator`; per minibatch: the ratio from the new and old "
    "log-probabilities, the (normalised) advantages, the surrogate_fn you are given, the value loss, the entropy "
    "bonus, zero_grad, backward, clip_grad_norm_ over the optimizer's parameters, step; the early stop after a pass. "
    "Lesson 04, 'PPO in the library', has the losses."
)


# --------------------------------------------------------------------------------------------
# The checker
# --------------------------------------------------------------------------------------------


def stats_problem(stats) -> Optional[str]:
    """None if ``stats`` is a dict of the five diagnostics as finite numbers; else what is wrong."""
    if not isinstance(stats, dict):
        return f"it returned a {type(stats).__name__}, not a dict"
    missing = [k for k in UPDATE_KEYS if k not in stats]
    if missing:
        return f"its dict lacks {', '.join(missing)} (it must hold {', '.join(UPDATE_KEYS)})"
    for key in UPDATE_KEYS:
        try:
            value = float(stats[key])
        except (TypeError, ValueError, RuntimeError):
            return f"its {key!r} is a {type(stats[key]).__name__}, not a number"
        if not math.isfinite(value):
            return f"its {key!r} is {value}"
    return None


def _largest_difference(got: Outcome, expected: Outcome) -> str:
    diff = (got.params - expected.params).abs()
    i, offset = int(diff.argmax()), 0
    for name, numel in expected.names:
        if i < offset + numel:
            return f"largest difference {float(diff[i]):.3g} in {name}"
        offset += numel
    return f"largest difference {float(diff.max()):.3g}"


def _recorded_minibatches(case: UpdateCase) -> list:
    """Per minibatch step of the reference: (ratio, adv as the surrogate saw it), to diagnose diagnostics."""
    seen = []

    def recording(ratio, adv, clip_eps):
        seen.append((ratio.detach().clone(), adv.detach().clone()))
        return case.surrogate_fn(ratio, adv, clip_eps)

    run_update(ppo.update, case, surrogate_fn=recording)
    return seen


def _diagnostic_hint(key: str, got: float, case: UpdateCase) -> str:
    minibatches = _recorded_minibatches(case)
    if key == "approx_kl" and minibatches:
        k1 = sum(float((-r.log()).mean()) for r, _ in minibatches) / len(minibatches)
        if math.isclose(got, k1, rel_tol=STAT_RTOL, abs_tol=STAT_ATOL):
            return ("Your approx_kl is the mean of -log R (the k1 estimator, which can be negative). The library "
                    "uses the k3 estimator, mean((R - 1) - log R), always >= 0 (lesson 04, 'PPO in the library').")
    if key in ("approx_kl", "clip_frac", "policy_loss") and minibatches:
        r, a = minibatches[-1]
        last = {"approx_kl": float(((r - 1) - r.log()).mean()),
                "clip_frac": float(((r - 1).abs() > case.config.clip_eps).double().mean()),
                "policy_loss": float(-case.surrogate_fn(r, a, case.config.clip_eps).mean())}[key]
        if math.isclose(got, last, rel_tol=STAT_RTOL, abs_tol=STAT_ATOL):
            return (f"Your {key} is the LAST minibatch's. Return the mean over every minibatch step of every pass "
                    f"(the trainer logs one number per epoch).")
    return (f"Compute {key} on each minibatch from the same forward pass as the loss (before the step), and "
            f"return its mean over all minibatch steps of all passes. Lesson 04, 'PPO in the library', defines "
            f"approx_kl and clip_frac.")


def _fail(case: UpdateCase, index: int, n: int, problem: str, hint: str, mistake: Optional[str], extra: str = ""):
    lines = [f"{EXERCISE}: case {index + 1} of {n} failed: {case.name}", f"  settings:     {case.settings()}",
             f"  problem:      {problem}"]
    if extra:
        lines.append(f"  {extra}")
    if index:
        lines.append(f"  ({index} case{'s' if index > 1 else ''} passed before this one.)")
    lines.append(format_hint(hint))
    raise ExerciseError("\n".join(lines), EXERCISE, case.name, mistake)


def _structural_hint(got: Outcome, expected: Outcome, case: UpdateCase) -> Optional[tuple]:
    """(hint, mistake) from the optimizer's counters and the generator, or None."""
    per_pass = math.ceil(case.n_samples / case.config.minibatch_size)
    counts = (f"optimizer.step() calls: expected {expected.steps}, yours {got.steps}; "
              f"optimizer.zero_grad() calls: expected {expected.zero_grads}, yours {got.zero_grads}")
    if got.steps == 0:
        return ("Your update never stepped the optimizer it was given. Use `optimizer` (the trainer's Adam, which "
                "keeps its moments from epoch to epoch); don't make a new one.", "optimizer_not_used", counts)
    passes = expected.steps // per_pass
    if got.steps != expected.steps and got.steps in (passes, case.config.update_epochs):
        return ("You step once per pass over the batch. PPO takes one gradient step per MINIBATCH: zero_grad, "
                "backward, clip, step inside the minibatch loop.", "step_per_pass", counts)
    if got.steps != expected.steps and case.config.target_kl is None:
        return (f"ppo.update takes update_epochs x minibatches = {case.config.update_epochs} x {per_pass} steps "
                f"(the last minibatch of a pass may be smaller than minibatch_size); yours took {got.steps}.",
                "wrong_number_of_steps", counts)
    if not got.drew_from_generator and not torch.allclose(
            got.params, _slip(lambda c: dict(batch=_in_order(c)))(case), rtol=PARAM_RTOL, atol=PARAM_ATOL):
        return ("Your update never drew from `generator`. Shuffle with torch.randperm(len(batch), generator=generator), "
                "once per pass: the trainer's seed then decides the minibatches, and runs are reproducible.",
                "wrong_rng", counts)
    return None


def check_ppo_update(fn: Callable, quiet: bool = False) -> bool:
    """Check a student's PPO update (the minibatch loop, losses, clipping, diagnostics) against ``ppo.update``.

    Args:
        fn: ``fn(policy, value_fn, optimizer, batch, config, generator, surrogate_fn,
            train_policy=True) -> dict`` with the signature of ``ppo.update``; it must not call
            ``ppo.update`` or ``ppo.ppo_losses``.
        quiet: don't print the success line.

    Returns:
        True if every case passes (the same parameters after the update, and the same
        diagnostics, within 1e-6); prints ``✓ ... passed N cases``.

    Raises:
        ExerciseError: the first failing case, with its settings, what differs and a HINT.
    """
    if not callable(fn):
        raise TypeError(f"{EXERCISE} needs a function; got {type(fn).__name__}")
    reference = private_copy(ppo.update)
    student = without_reference(EXERCISE, fn, UPDATE_FORBIDDEN)
    cases = update_cases()
    got, expected = [], []
    for i, case in enumerate(cases):
        expected.append(run_update(reference, case))
        try:
            got.append(run_update(student, case))
        except (NotImplementedError, ExerciseError):
            raise
        except Exception as exc:
            _fail(case, i, len(cases), f"your update raised {type(exc).__name__}: {exc}",
                  "Read the traceback above this message; the batch is a Batch (obs, act, logp, adv, ret) of M samples, "
                  "minibatches are batch[idx], and the last minibatch of a pass may be smaller.", None)

    for i, (case, out, ref) in enumerate(zip(cases, got, expected)):
        problem = stats_problem(out.stats)
        if problem is not None:
            _fail(case, i, len(cases), f"your update's return value is wrong: {problem}",
                  f"Return a dict of plain numbers, {', '.join(UPDATE_KEYS)}: the means over all minibatch steps. The "
                  "trainer writes them into its history.", "bad_return")
        if not torch.allclose(out.params, ref.params, rtol=PARAM_RTOL, atol=PARAM_ATOL):
            structural = _structural_hint(out, ref, case)
            if structural is not None:
                hint, mistake, counts = structural
            else:
                answers = [o.params for o in got]
                named = [Case(c.name, (c,), ("case",)) for c in cases]
                found = diagnose_mistake(answers, named, UPDATE_MISTAKES, i)
                hint, mistake = (found.hint, found.name) if found else (UPDATE_HINT, None)
                counts = ""
            _fail(case, i, len(cases), f"the parameters after your update differ from ppo.update's "
                  f"({_largest_difference(out, ref)})", hint, mistake, counts)
        for key in UPDATE_KEYS:
            want, have = float(ref.stats[key]), float(out.stats[key])
            if not math.isclose(have, want, rel_tol=STAT_RTOL, abs_tol=STAT_ATOL):
                _fail(case, i, len(cases), f"the parameters match, but the diagnostic {key} differs: expected "
                      f"{want:.6g}, got {have:.6g}", _diagnostic_hint(key, have, case), f"wrong_{key}")
    if not quiet:
        print(f"✓ {EXERCISE}: passed {len(cases)} cases (parameters and diagnostics equal to ppo.update's)")
    return True


__all__ = ["UPDATE_KEYS", "UPDATE_MISTAKES", "UpdateCase", "check_ppo_update", "run_update", "update_cases"]
