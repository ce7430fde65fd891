"""Exercise 6: DAgger's loop (Ross, Gordon & Bagnell 2011) from the library's pieces.

The student writes the loop::

    dagger_loop(venv, experts, initial, rounds, steps_per_round, imitation_config,
                beta_schedule=indicator, seed=0, fit=imitation.train) -> policy

round 0 fits the expert's demonstrations ``initial`` (behaviour cloning); each round i = 1 ..
``rounds`` then drives ``steps_per_round`` steps with the mixture beta_i expert + (1 - beta_i)
learner (the learner: the policy fitted last), labels every visited state with the EXPERT's
action, adds the new pairs to the data set and fits again on all of it, with ``fit``.

``check_dagger_loop`` runs it on ``PointWorld``, a point on a plane that moves by its action,
with a state-only expert. There every label can be recomputed from its state, and two
consecutive states show which action moved the point, hence who drove. A ``fit`` that records
what it is given shows the data set of every round. The checks, in order: how often ``fit``
was called; round 0's data is ``initial``; every round adds exactly ``steps_per_round`` pairs and
keeps the old ones; the labels are the expert's; in each round the share of steps the expert
drove matches beta_i, and the learner that drove is the policy fitted last; the policy returned
is the last one fitted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, List, Optional

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from igrl_edu.algorithms import imitation
from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.imitation import Demonstrations, ImitationConfig
from igrl_edu.exercises.engine import ExerciseError, format_hint, fresh_seed, require_intact, without_reference
from igrl_edu.exercises.reference import student_facing

EXERCISE = "check_dagger_loop"


@student_facing
def indicator_beta(i: int) -> float:
    """Ross et al.'s parameter-free schedule: the expert drives round 0 only (beta_0 = 1, then 0)."""
    return 1.0 if i == 0 else 0.0


@student_facing
def geometric_beta(decay: float) -> Callable[[int], float]:
    """beta_i = decay^i: the wheel handed over gradually."""
    return lambda i: float(decay) ** i


@student_facing
class PointWorld(gym.Env):
    """A point on a plane that moves by its action: s_{t+1} = s_t + ``DT`` * a_t.

    Observation: the position (x, y), m, in [-10, 10]^2. Action: the velocity (vx, vy), m/s, in
    [-1, 1]^2. Reward: 0 (DAgger needs none). Starting state: uniform in [-3, 3]^2 (from
    ``np_random``). Episode end: never terminates; a time limit of ``max_steps`` steps truncates.
    Arguments: ``max_steps``. Version history: v0 (the DAgger checker's world).
    """

    DT = 0.5  # s per step

    def __init__(self, max_steps: int = 50):
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.max_steps, self._t, self._pos = int(max_steps), 0, np.zeros(2, np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._pos = 0, self.np_random.uniform(-3.0, 3.0, 2).astype(np.float32)
        return self._pos.copy(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        self._pos = np.clip(self._pos + np.float32(self.DT) * a, -10.0, 10.0).astype(np.float32)
        self._t += 1
        return self._pos.copy(), 0.0, False, self._t >= self.max_steps, {}


@student_facing
def point_expert(obs, env=None) -> np.ndarray:
    """Drives to the origin; reads only the observation, so its label can be recomputed from a state."""
    return np.clip(-0.8 * np.asarray(obs, np.float32), -1.0, 1.0).astype(np.float32)


def point_world(num_envs: int, max_steps: int = 50) -> SyncVectorEnv:
    return SyncVectorEnv([lambda: PointWorld(max_steps) for _ in range(num_envs)], autoreset_mode=AutoresetMode.SAME_STEP)


@dataclass(frozen=True)
class LoopCase:
    name: str
    rounds: int
    steps_per_round: int
    num_envs: int
    beta: Callable[[int], float]
    beta_text: str
    seed: int


def dagger_cases(seed: int = 0) -> list:
    """The checker's two loops; ``seed`` (fresh on every check) seeds the demonstrations and the loop."""
    return [
        LoopCase("2 rounds of 40 steps (2 cars), beta = 1, 0, 0 (the expert only labels after round 0)",
                 2, 40, 2, indicator_beta, "1, 0, 0", seed),
        LoopCase("3 rounds of 64 steps (4 cars), beta = 0.5^i (the expert drives half of round 1)",
                 3, 64, 4, geometric_beta(0.5), "1, 0.5, 0.25, 0.125", seed + 1),
    ]


#: Algorithm 1 for the checker: a small network, a few epochs (the loop, not the fit, is checked).
CHECK_FIT = ImitationConfig(epochs=3, batch_size=16, network=NetworkConfig(arch="mlp", hidden=(8,)))


@student_facing
class RecordingFit:
    """``imitation.train`` that records every data set it is given and every policy it returns."""

    def __init__(self):
        self.datasets: List[Demonstrations] = []
        self.policies: list = []

    def __call__(self, demos, config, policy=None, **kwargs):
        if not isinstance(demos, Demonstrations):
            raise ExerciseError(f"{EXERCISE}: fit was given a {type(demos).__name__}, not Demonstrations.\n"
                                + format_hint("Aggregate with `data = data + new` (Demonstrations add up) and fit on `data`."),
                                EXERCISE, "fit", "not_demonstrations")
        self.datasets.append(Demonstrations(demos.obs.clone(), demos.act.clone(), demos.observation_space,
                                            demos.action_space, dict(demos.source)))
        kwargs.setdefault("quiet", True)
        result = imitation.train(demos, config, policy, **kwargs)
        self.policies.append(result.policy)
        return result


def _implied_actions(obs: torch.Tensor) -> torch.Tensor:
    """(M, M, 2): the action that would move the point from state i to state j in one step."""
    return (obs[None, :, :] - obs[:, None, :]) / PointWorld.DT


def _who_drove(obs: torch.Tensor, learner, tol: float = 1e-4) -> tuple:
    """(steps the expert drove, steps the learner drove, steps with no successor in the data)."""
    implied = _implied_actions(obs)
    expert_a = torch.from_numpy(point_expert(obs.numpy()))
    with torch.no_grad():
        learner_a = learner.mean_action(obs)
    by_expert = ((implied - expert_a[:, None, :]).abs().max(-1).values < tol).any(1)
    by_learner = ((implied - learner_a[:, None, :]).abs().max(-1).values < tol).any(1)
    return int((by_expert & ~by_learner).sum()), int((by_learner & ~by_expert).sum()), int((~by_expert & ~by_learner).sum())


def _fail(case: LoopCase, index: int, n: int, problem: str, hint: str, mistake: Optional[str]):
    lines = [f"{EXERCISE}: case {index + 1} of {n} failed: {case.name}", f"  problem:      {problem}"]
    if index:
        lines.append(f"  ({index} case{'s' if index > 1 else ''} passed before this one.)")
    lines.append(format_hint(hint))
    raise ExerciseError("\n".join(lines), EXERCISE, case.name, mistake)


def _forbidden() -> dict:
    """The library's own DAgger is off limits: every function of ``igrl_edu.algorithms.dagger`` (its
    ``train``, its round loop, whatever they are named), where the installed version has it."""
    try:
        from igrl_edu.algorithms import dagger
    except ImportError:
        return {}
    return {"dagger": dagger}


def _check_case(fn: Callable, case: LoopCase, index: int, n: int) -> None:
    venv = point_world(case.num_envs)
    try:
        initial = imitation.collect_demonstrations(venv, point_expert, 10 * case.num_envs, seed=100 + case.seed,
                                                   num_envs=case.num_envs)
        fit = RecordingFit()
        try:
            policy = fn(venv, point_expert, initial, case.rounds, case.steps_per_round, CHECK_FIT,
                        beta_schedule=case.beta, seed=case.seed, fit=fit)
        except (NotImplementedError, ExerciseError):
            raise
        except Exception as exc:
            _fail(case, index, n, f"your loop raised {type(exc).__name__}: {exc}",
                  "Read the traceback above this message. The pieces: Runner(venv), runner.reset(seed=...), "
                  "runner.run(actor, recorder, n_steps=...), ExpertActor(experts, learner=..., beta=..., seed=...), "
                  "DemonstrationRecorder().demonstrations(venv), data + new, fit(data, imitation_config).policy.", None)
    finally:
        venv.close()
    fail = lambda problem, hint, mistake: _fail(case, index, n, problem, hint, mistake)  # noqa: E731
    data = fit.datasets
    if len(data) != case.rounds + 1:
        fail(f"fit was called {len(data)} times; expected {case.rounds + 1} (round 0 on the demonstrations, then once "
             f"per round)", "Fit once on `initial` before the first round, then once at the end of every round, on "
             "everything collected so far. Pass `fit` the data and `imitation_config`: use the `fit` you are given.",
             "wrong_number_of_fits")
    if not (torch.equal(data[0].obs, initial.obs) and torch.equal(data[0].act, initial.act)):
        fail("the first fit was not on the expert's demonstrations `initial`",
             "Round 0 is behaviour cloning: fit `initial` first; its policy drives round 1.", "round_0_not_initial")
    for i in range(1, len(data)):
        before, now = data[i - 1], data[i]
        added = len(now) - len(before)
        if added != case.steps_per_round:
            dropped = len(now) == case.steps_per_round
            fail(f"round {i}'s fit got only the round's own {len(now)} pairs (the data set before it held "
                 f"{len(before)})" if dropped else
                 f"round {i}'s fit got {len(now)} pairs, {added:+d} on round {i - 1}'s {len(before)}; expected "
                 f"{case.steps_per_round} new pairs added",
                 "DAgger AGGREGATES: fit on the old pairs plus the new ones (data = data + new), not on the new round "
                 "alone." if dropped else
                 f"Each round drives steps_per_round = {case.steps_per_round} steps in all: "
                 f"{case.steps_per_round // case.num_envs} per car.",
                 "no_aggregation" if dropped else "wrong_round_size")
        if not (torch.equal(now.obs[: len(before)], before.obs) and torch.equal(now.act[: len(before)], before.act)):
            fail(f"round {i}'s data set does not start with round {i - 1}'s pairs unchanged",
                 "Keep every old pair as it was (data = data + new): DAgger never relabels or drops what it collected.",
                 "changed_old_pairs")
        new_obs, new_act = now.obs[len(before):], now.act[len(before):]
        expert = torch.from_numpy(point_expert(new_obs.numpy()))
        if not torch.allclose(new_act, expert, atol=1e-5):
            learner = fit.policies[i - 1]
            with torch.no_grad():
                executed = learner.mean_action(new_obs)
            what = ("the learner's actions" if torch.allclose(new_act, executed, atol=1e-4)
                    else "not the expert's actions at those states")
            fail(f"round {i}'s new labels are {what}",
                 "The label is ALWAYS the expert's action at the visited state, whoever drove: record the "
                 "ExpertActor's label (DemonstrationRecorder does), not the executed action.", "wrong_labels")
        beta = case.beta(i)
        by_expert, by_learner, _ = _who_drove(new_obs, fit.policies[i - 1])
        stale = _who_drove(new_obs, fit.policies[0])[1] if i > 1 else 0
        driven = by_expert + by_learner
        share = by_expert / driven if driven else float("nan")
        if beta == 0.0 and by_expert > 0 and by_learner == 0:
            fail(f"in round {i} (beta = 0) the expert drove {by_expert} of the {driven} steps that show who drove",
                 "With beta_i = 0 the LEARNER drives and the expert only labels: ExpertActor(experts, learner=policy, "
                 "beta=beta_schedule(i), ...), with policy the one fitted last.", "expert_drove")
        if i > 1 and by_learner == 0 and stale > 0:
            fail(f"in round {i} the car was driven by round 0's clone, not by the policy fitted after round {i - 1}",
                 "Each round's learner is the policy fitted at the end of the previous round: keep the policy that "
                 "fit returns and give it to the next round's ExpertActor.", "stale_learner")
        if driven and not math.isnan(share) and (abs(share - beta) > 0.3 or (beta == 0.0 and share > 0)):
            fail(f"in round {i} the expert drove {share:.0%} of the steps; beta_{i} = {beta:g}",
                 "Per step and car, the expert's action is sent with probability beta_i: ExpertActor(experts, "
                 "learner=policy, beta=beta_schedule(i), seed=...) does it; round i uses beta_schedule(i).",
                 "wrong_beta")
    final = fit.policies[-1] if fit.policies else None
    if policy is not final:
        fail("the policy returned is not the one fitted on the whole aggregate in the last round",
             "Return the policy of the last fit (Ross et al. also allow the best round on a validation measure; "
             "this loop returns the last).", "wrong_policy_returned")


def check_dagger_loop(fn: Callable, quiet: bool = False) -> bool:
    """Check a student's DAgger loop on ``PointWorld`` (see the module docstring for what is checked).

    Args:
        fn: ``fn(venv, experts, initial, rounds, steps_per_round, imitation_config, beta_schedule=...,
            seed=0, fit=imitation.train) -> policy``.
        quiet: don't print the success line.

    Raises:
        ExerciseError: the first failing check, with a hint.
    """
    if not callable(fn):
        raise TypeError(f"{EXERCISE} needs a function; got {type(fn).__name__}")
    require_intact(EXERCISE)
    student = without_reference(EXERCISE, fn, _forbidden())
    cases = dagger_cases(fresh_seed() % 100_000)
    for i, case in enumerate(cases):
        _check_case(student, case, i, len(cases))
    if not quiet:
        print(f"✓ {EXERCISE}: passed {len(cases)} cases (fits, aggregation, labels, who drove, the policy returned)")
    return True


__all__ = ["PointWorld", "check_dagger_loop", "geometric_beta", "indicator_beta", "point_expert", "point_world"]
