"""Exercise 8: Algorithm 2 with a baseline, written end to end, must learn to drive the lane task.

The student writes the whole algorithm (Algorithm 2 of the paper with Psi_t = reward-to-go minus
a learned V(s_t), eq. 3), from an empty function to a trained policy::

    def policy_gradient(env, policy, value_fn, config):
        ...                          # collect, reward-to-go, baseline, eq. (3) step, fit V
        return policy, history       # history: one dict per epoch with "reward_per_step"

and ``check_policy_gradient(policy_gradient)`` runs it on the car world's lane task from scratch
(the env, a fresh policy and value network, ``LANE_PG``'s settings and seed, all made by the
checker), then drives the policy it returns itself: one deterministic 20 s episode from each of
the 12 spawn points. The target (``PG_TARGET``): a mean distance driven along the road of at
least 60 m, within the budget of ``LANE_PG`` (40 epochs of 1000 car-steps), on seed 0 or, if it
misses there, on seed 1 (one retry: a right implementation missed on one seed in seven).

Why a distance. The lane reward pays for being on the road, near the centreline, heading along
it and near the target speed; a car that stands still collects most of it (about 0.7 per step)
and never leaves the road. Measured with these settings (the solution's code): the untrained
policy stands nearly still (3 to 4 m in 20 s); Algorithm 2 with a baseline, written right, drove
95 to 159 m on six of seeds 0-6 and 25 m on the seventh (seed 4); with the baseline left out
(Psi_t = G_t) 2 to 7 m on seeds 0-2, and with the step descending 0.1 m on seed 0. The target
sits between them, and the retry keeps a right implementation's chance of missing near 1/36.

What the checker enforces while the student's function runs (``reference.Guard``):

- the library's algorithms are off limits: ``policy_gradient`` (its ``train``, ``psi_weights``,
  ``gradient_estimate``), ``core`` (``discounted_returns``, ``policy_gradient_loss``, ...), PPO,
  RRI, IBRL, DAgger, cloning (``imitation``, ``lane_task.clone``, the lane expert), the rollout
  machinery (``Runner``, ``PolicyActor``, ``RolloutBuffer``) and the checkers' own code: the
  loop, the sums and the loss are the exercise. Allowed: the env, the policy's methods
  (``normalize``, ``sample``, ``log_prob``, ``obs_norm.update``), the value network, torch;
- the budget: every car-step of the car world counts, on the env handed over or any other
  (counted in the physics, ``Car.step`` and ``CarFleet.step``, whatever env drives them); one
  step past ``config.epochs x config.steps_per_epoch`` stops the run.

What it cannot see (the grading notes say so): weights loaded from a file or computed in another
process, and a policy set by hand; the notebook's code is read by the grader.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.env_adapters import make_vector_env
from igrl_edu.algorithms.policy_gradient import PGConfig
from igrl_edu.algorithms.training import policy_for, seed_everything
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.car_fleet import CarFleet
from igrl_edu.envs.car_physics import Car
from igrl_edu.exercises.engine import ExerciseError, format_hint, guard_for, refuse_reference
from igrl_edu.exercises.integrity import require_intact
from igrl_edu.experiments.driving import evaluate_lane_policy
from igrl_edu.experiments.lane_task import ALL_SPAWNS, lane_env_kwargs
from igrl_edu.policies import GaussianPolicy, ValueFunction, make_value

EXERCISE = "check_policy_gradient"

#: The homework's settings: Algorithm 2 with a baseline from scratch on the lane task.
LANE_PG = PGConfig(
    epochs=40,  # K: 40 gradient steps
    steps_per_epoch=1000,  # T: car-steps per epoch, all cars together (the paper's 1000)
    num_envs=8,  # 8 cars in lockstep: 125 steps each per epoch
    lr=1e-2,  # eta: Adam, one step per epoch
    gamma=0.8,  # a short horizon (~5 steps, 0.5 s): with 0.99 the sum of ~0.7 per step for staying
    # on the road drowns what the speed and the heading add
    psi="baseline",  # Psi_t = reward-to-go - V(s_t)
    vf_lr=1e-2,  # Adam step size of V
    vf_iters=50,  # regression steps of V on the reward-to-go per epoch
    seed=0,
    network=NetworkConfig(arch="mlp", hidden=(32, 32), init_log_std=-1.0, obs_norm=True),  # sigma ~ 0.37
)


@dataclass(frozen=True)
class PGTarget:
    """What a trained policy must do, and with what."""

    min_distance: float = 60.0  # m along the road, mean of the evaluation episodes
    seeds: tuple = (0, 1)  # the checker's seeds (env, initial weights, sampling), run in this order ...
    seeds_needed: int = 1  # ... until this many reach min_distance (1: a second seed if the first misses)
    eval_spawn_indices: tuple = ALL_SPAWNS  # one deterministic episode from each spawn point
    eval_seeds: tuple = (0,)  # ... per reset seed (it draws the initial speed)

    def describe(self, config: PGConfig = LANE_PG) -> str:
        return (f"a mean distance driven of at least {self.min_distance:g} m over {len(self.eval_spawn_indices)} "
                f"deterministic episodes, in {config.epochs * config.steps_per_epoch} car-steps per seed, on "
                f"{self.seeds_needed} of the seeds {self.seeds} (run in order until reached)")


PG_TARGET = PGTarget()


@dataclass
class PGSeedResult:
    """One seed of ``check_policy_gradient``: what the student's run did and how its policy drove."""

    seed: int
    distance: float  # m, mean over the evaluation episodes (the target's measure)
    success_rate: float  # share of the episodes on the road to the end
    untrained_distance: float  # the same measure for the policy as handed over
    env_steps: int  # car-steps the student's function took
    seconds: float  # wall time of the student's function
    history: list  # what the student's function returned as its history
    policy: GaussianPolicy = field(repr=False, default=None)


@dataclass
class PGResult:
    """What ``check_policy_gradient`` found."""

    reached: bool
    target: PGTarget
    seeds: list  # PGSeedResult per seed run (the last is the one that decided)

    def column(self, key: str, seed_index: int = 0) -> np.ndarray:
        """A column of the student's history on one seed (``reward_per_step`` per epoch, say)."""
        return np.array([float(row[key]) for row in self.seeds[seed_index].history])


def forbidden() -> dict:
    """Everything a student's Algorithm 2 may not run: the library's algorithms, the rollout machinery,
    cloning and the lane expert (the checkers' own code is always off limits)."""
    from igrl_edu.algorithms import core, dagger, ibrl, imitation, policy_gradient, ppo, rri
    from igrl_edu.algorithms.rollout import RolloutBuffer
    from igrl_edu.algorithms.runner import ExpertActor, PolicyActor, Runner
    from igrl_edu.envs.experts import LaneExpert
    from igrl_edu.experiments import lane_task

    return {"policy_gradient": policy_gradient, "core": core, "ppo": ppo, "rri": rri, "ibrl": ibrl, "dagger": dagger,
            "imitation": imitation, "Runner": Runner, "PolicyActor": PolicyActor, "ExpertActor": ExpertActor,
            "RolloutBuffer": RolloutBuffer, "LaneExpert": LaneExpert, "lane_task.clone": lane_task.clone,
            "lane_task.expert_demonstrations": lane_task.expert_demonstrations}


def _cars(frame) -> int:
    return len(frame.f_locals["actions"])


#: The car world's physics steps, and what one call of each costs in car-steps: a single car's
#: ``Car.step`` (what ``CarWorldEnv.step`` runs once) and a fleet's ``CarFleet.step`` (what the
#: vector env runs once for all its cars). Counted there, below the envs, whatever drives them.
STEP_CODES = {CarFleet.step.__code__: ("car-steps", _cars), Car.step.__code__: "car-steps"}


def lane_pg_task(config: PGConfig = LANE_PG, seed: Optional[int] = None):
    """(env, policy, value_fn) for Algorithm 2 on the lane task: the vector env of ``config.num_envs``
    cars, a fresh policy built as ``config.network`` says and a value network of the same body, all
    seeded with ``seed`` (``config.seed`` if None)."""
    seed_everything(config.seed if seed is None else seed)
    env = make_vector_env(CAR_WORLD_ID, config.num_envs, lane_env_kwargs())
    policy = policy_for(env, config.network)
    return env, policy, make_value(policy)


def _fail(what: str, hint: str, mistake: str, seed: Optional[int] = None) -> None:
    where = f" (seed {seed})" if seed is not None else ""
    raise ExerciseError(f"{EXERCISE}{where}: {what}\n" + format_hint(hint), EXERCISE, "lane task", mistake)


TARGET_HINT = (
    "Check, in this order: the step ascends J (minimise -mean(Psi_t * log pi(a_t|x_t))); Psi_t = G_t - V(x_t) "
    "with V detached (the baseline must not get the policy's gradient); G_t restarts after every episode end "
    "(terminated or truncated) and at the epoch's last step; log pi of the RAW sample (the second value of "
    "policy.sample), not of the clipped action sent to the env; the same x = policy.normalize(s) for acting and "
    "for log pi, with policy.obs_norm.update(s) before normalising; one gradient step per epoch, then V fitted "
    "to G_t for vf_iters steps; every epoch starts with env.reset.")


def _returned(out, handed: GaussianPolicy, seed: int) -> tuple:
    if not (isinstance(out, tuple) and len(out) == 2):
        _fail(f"your function returned a {type(out).__name__}; expected (policy, history)",
              "Return the trained policy and the list of per-epoch rows: `return policy, history`.", "bad_return", seed)
    policy, history = out
    if not isinstance(policy, GaussianPolicy) or policy.spec != handed.spec:
        _fail(f"the policy returned is a {type(policy).__name__}" + ("" if not isinstance(policy, GaussianPolicy)
              else " of another architecture") + "; expected the GaussianPolicy it was given, trained",
              "Train the policy passed in (its weights, in place) and return it.", "bad_return", seed)
    if not isinstance(history, list) or not all(isinstance(r, dict) and "reward_per_step" in r for r in history):
        _fail("the history returned is not a list of dicts with a 'reward_per_step' entry",
              "Append one dict per epoch, e.g. {'epoch': k, 'reward_per_step': float(rew.mean())}.", "bad_return", seed)
    return policy, history


def check_policy_gradient(fn: Callable, config: PGConfig = LANE_PG, target: PGTarget = PG_TARGET,
                          quiet: bool = False) -> PGResult:
    """Run a student's Algorithm 2 on the lane task, drive its policy, and say whether the target is reached.

    Args:
        fn: ``fn(env, policy, value_fn, config) -> (policy, history)``; ``env`` is the lane task's
            vector env of ``config.num_envs`` cars (same-step autoreset), ``policy`` a fresh
            ``GaussianPolicy``, ``value_fn`` a fresh ``ValueFunction`` reading the policy's inputs.
        config: the settings handed to ``fn`` (``LANE_PG``; the target is set for them); its
            ``epochs x steps_per_epoch`` is the budget of car-steps.
        target: ``PG_TARGET``.
        quiet: print nothing.

    Returns:
        ``PGResult`` (per seed: distance, success rate, the untrained policy's distance, car-steps,
        time, the student's history and policy).

    Raises:
        ReferenceUsedError: ``fn`` holds or runs the library's algorithms (see ``forbidden``), or
            takes more car-steps than the budget.
        ExerciseError: a bad return value, or the target missed (with the usual slips as a hint).
    """
    if not callable(fn):
        raise TypeError(f"{EXERCISE} needs a function; got {type(fn).__name__}")
    require_intact(EXERCISE)
    if not 1 <= target.seeds_needed <= len(target.seeds):
        raise ValueError(f"PGTarget.seeds_needed must be between 1 and len(seeds); got {target.seeds_needed}")
    if type(config) is not PGConfig or config.psi != "baseline":
        _fail(f"the settings must be a PGConfig with psi='baseline'; got {config!r}",
              "Leave config out: the checker uses exercises.LANE_PG.", "protocol")
    budget = config.epochs * config.steps_per_epoch
    refuse_reference(EXERCISE, fn, forbidden())
    results = []
    for seed in target.seeds:
        cfg = PGConfig(**{**{f: getattr(config, f) for f in config.__dataclass_fields__}, "seed": int(seed)})
        env, policy, value_fn = lane_pg_task(cfg)
        untrained = copy.deepcopy(policy)
        guard = guard_for(EXERCISE, forbidden(), counted=STEP_CODES, limits={"car-steps": budget})
        start = time.perf_counter()
        try:
            out = guard.call(fn, env, policy, value_fn, cfg)
        finally:
            env.close()
        seconds = time.perf_counter() - start
        trained, history = _returned(out, policy, seed)
        if all(torch.equal(a, b) for a, b in zip(trained.state_dict().values(), untrained.state_dict().values())):
            _fail("the policy returned has the weights it was handed: nothing was learned",
                  "Take an Adam step on the policy's parameters every epoch.", "no_update", seed)
        evaluate = lambda p: evaluate_lane_policy(p, target.eval_spawn_indices, target.eval_seeds)  # noqa: E731
        scores, before = evaluate(trained), evaluate(untrained)
        run = PGSeedResult(int(seed), float(scores.mean_distance), float(scores.success_rate),
                           float(before.mean_distance), guard.counts["car-steps"], seconds, history, trained)
        results.append(run)
        if not quiet:
            print(f"seed {run.seed}: {run.env_steps} car-steps in {run.seconds:.0f} s; distance driven {run.distance:.1f} m "
                  f"(untrained {run.untrained_distance:.1f} m), success rate {run.success_rate:.2f}")
        if sum(r.distance >= target.min_distance for r in results) >= target.seeds_needed:
            break
    reached = sum(r.distance >= target.min_distance for r in results) >= target.seeds_needed
    if not reached:
        runs = ", ".join(f"{r.distance:.1f} m on seed {r.seed}" for r in results)
        _fail(f"the target is missed: a mean distance of {runs}; the target is {target.min_distance:g} m on "
              f"{target.seeds_needed} of them (the policy as handed over drove {results[0].untrained_distance:.1f} m)",
              TARGET_HINT, "target_missed")
    if not quiet:
        own = "" if (config == LANE_PG and target == PG_TARGET) else " (with other settings or target than the homework's)"
        print(f"✓ {EXERCISE}: target reached{own}: {target.describe(config)}")
    return PGResult(reached, target, results)


__all__ = ["LANE_PG", "PGResult", "PGSeedResult", "PGTarget", "PG_TARGET", "check_policy_gradient", "forbidden",
           "lane_pg_task"]
