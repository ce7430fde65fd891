"""Exercise 7: an experiment with a target to reach, run under a fixed protocol (the lane task).

The target (``LANE_TARGET``): on the car world's lane task, RRI (PPO from the narrow clone's
weights, lesson 05) drives further along the road than the clone it started from (the mean
distance before an episode ended), with 95% confidence intervals over seeds that do not overlap,
within a budget of learner env steps per seed (RRI's value warm-up included).

Why distance and not the success rate: a policy that barely moves never leaves the road, so it
"succeeds". PPO from scratch on this budget does exactly that (success rates of 0.6 to 1 at
distances of a few metres, measured with ``control_preset``); distance counts only the road
actually driven. The student chooses RRI's settings; the rest is fixed:

- the clone to repair: ``lane_task.NARROW_DEMOS`` cloned with ``lane_comparison.QUICK.imitation``;
- the evaluation: one deterministic 20 s episode from each of the 12 spawn points;
- the seeds. Settings are tried on the development seeds (``DEV_SEEDS``), as often as one
  likes; the claim is made once, on the confirmation seeds (``Target.confirm_seeds``), which
  the tuning never saw. The more settings are tried, the more likely one of them separates on
  the development seeds by chance: the confirmation run is what keeps the claim honest.

``target_preset`` builds the ``LanePreset`` for given RRI settings, ``lane_comparison.compare_methods``
runs it (``methods=("clone", "rri")``), and ``check_target`` checks the protocol (an
``ExerciseError`` names what was changed that may not be) and says whether the target is
reached. Not reaching it is a result, not an error: the write-up reports it either way.
``control_preset`` runs the control a claim about the clone's weights needs: PPO from scratch
with RRI's own settings and budget (``methods=("ppo",)``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

from igrl_edu.algorithms.rri import RRIConfig
from igrl_edu.exercises.engine import ExerciseError, format_hint
from igrl_edu.experiments import lane_comparison, lane_task
from igrl_edu.experiments.stats import format_ci, intervals_separate

EXERCISE = "check_target"
#: Where settings are tried (as often as one likes).
DEV_SEEDS = (0, 1, 2)


@dataclass(frozen=True)
class Target:
    """What must be reached, and under which protocol."""

    method: str = "rri"  # the method whose result is claimed
    baseline: str = "clone"  # what it must beat
    metric: str = "mean_distance"  # a key of lane_comparison.TABLE_METRICS: m along the road before the episode ended
    max_env_steps: int = 8000  # learner env steps per seed for `method`, value warm-up included
    confirm_seeds: tuple = (100, 101, 102, 103, 104)  # the claim's seeds, never used while tuning

    def describe(self) -> str:
        labels = lane_comparison.METHOD_LABELS
        metric = "distance driven" if self.metric == "mean_distance" else self.metric.replace("_", " ")
        return (f"{labels[self.method]}'s {metric} above {labels[self.baseline]}'s, with 95% "
                f"intervals over seeds that do not overlap, in at most {self.max_env_steps} learner env steps per "
                f"seed, confirmed on seeds {self.confirm_seeds}")


#: The homework's target: RRI repairs the narrow clone on a budget of 8 epochs of 1000 steps.
LANE_TARGET = Target()


def target_preset(rri: RRIConfig, seeds: Sequence[int] = DEV_SEEDS, name: str = "homework") -> lane_comparison.LanePreset:
    """``lane_comparison.QUICK`` with these RRI settings and seeds (PPO from scratch gets the same budget, unrun here)."""
    base = lane_comparison.QUICK.ppo
    ppo = dataclasses.replace(base, epochs=rri.ppo.epochs + rri.value_warmup_epochs,
                              steps_per_epoch=rri.ppo.steps_per_epoch, num_envs=rri.ppo.num_envs,
                              minibatch_size=min(base.minibatch_size, rri.ppo.steps_per_epoch))
    return dataclasses.replace(lane_comparison.QUICK, name=name, seeds=tuple(seeds), rri=rri, ppo=ppo)


def control_preset(rri: RRIConfig, seeds: Sequence[int] = DEV_SEEDS, name: str = "control") -> lane_comparison.LanePreset:
    """``target_preset`` whose PPO from scratch has RRI's own settings: the same PPO fields, RRI's initial
    sigma, no observation normalisation (RRI keeps the clone's raw inputs), and the warm-up's steps as
    RL epochs (the same budget). Run it with ``methods=("ppo",)``: what RRI gets without the clone."""
    network = dataclasses.replace(lane_comparison.QUICK.imitation.network, obs_norm=False,
                                  **({} if rri.init_log_std is None else {"init_log_std": rri.init_log_std}))
    ppo = dataclasses.replace(rri.ppo, epochs=rri.ppo.epochs + rri.value_warmup_epochs, network=network)
    return dataclasses.replace(target_preset(rri, seeds, name), ppo=ppo)


@dataclass(frozen=True)
class TargetResult:
    """What ``check_target`` found."""

    reached: bool  # method above baseline, intervals apart, within budget, on the confirmation seeds
    confirmation: bool  # the run used the confirmation seeds (False: a development run)
    method: tuple  # (mean, 95% half-width) of the metric for the method
    baseline: tuple  # the same for the baseline
    env_steps: int  # learner env steps per seed of the method
    seeds: tuple


def _refuse(what: str, hint: str) -> None:
    raise ExerciseError(f"{EXERCISE}: {what}\n" + format_hint(hint), EXERCISE, "protocol", "protocol")


def check_target(comparison: lane_comparison.LaneComparison, target: Target = LANE_TARGET, quiet: bool = False) -> TargetResult:
    """Check a comparison's protocol against ``target`` and say whether the target is reached.

    A run on other seeds than ``target.confirm_seeds`` is a development run: it is checked and
    reported, but it cannot reach the target.

    Raises:
        ExerciseError: the comparison breaks the protocol (another clone, another evaluation, a
            budget above the target's, a method missing).
    """
    if not isinstance(comparison, lane_comparison.LaneComparison):
        raise TypeError(f"{EXERCISE} needs the result of lane_comparison.compare_methods; got {type(comparison).__name__}")
    preset = comparison.preset
    for method in (target.method, target.baseline):
        if method not in comparison.methods:
            _refuse(f"the comparison has no {method!r} (it ran {comparison.methods}).",
                    f"Run lane_comparison.compare_methods(preset, methods=({target.baseline!r}, {target.method!r})).")
    if preset.demos != lane_comparison.QUICK.demos or preset.imitation != lane_comparison.QUICK.imitation:
        _refuse("the clone is not the course's narrow clone (the demonstrations or Algorithm 1's settings were changed).",
                "The target is about repairing THIS clone with RL: keep preset.demos = lane_task.NARROW_DEMOS and "
                "preset.imitation = lane_comparison.QUICK.imitation (target_preset does).")
    if (tuple(preset.eval_spawn_indices), preset.eval_repeats, preset.eval_max_steps) != (
            tuple(lane_task.ALL_SPAWNS), lane_comparison.QUICK.eval_repeats, lane_comparison.QUICK.eval_max_steps):
        _refuse("the evaluation was changed.",
                "Every method is scored on the same episodes: one from each of the 12 spawn points, 200 steps, "
                "their initial speeds drawn from each seed's evaluation stream.")
    steps = preset.env_steps(target.method)
    if steps > target.max_env_steps:
        _refuse(f"{target.method} takes {steps} learner env steps per seed; the budget is {target.max_env_steps}.",
                "Count (value_warmup_epochs + epochs) x steps_per_epoch; spend the budget where it helps most.")
    confirmation = tuple(preset.seeds) == tuple(target.confirm_seeds)
    mine, base = comparison.summary(target.method, target.metric), comparison.summary(target.baseline, target.metric)
    apart = mine[0] > base[0] and intervals_separate(mine, base)
    result = TargetResult(apart and confirmation, confirmation, mine, base, steps, tuple(preset.seeds))
    if not quiet:
        kind = "confirmation run" if confirmation else f"development run (seeds {tuple(preset.seeds)}: not a claim)"
        labels = lane_comparison.METHOD_LABELS
        if result.reached:
            verdict = "TARGET REACHED"
        elif apart:
            verdict = "intervals apart on these seeds; the claim needs the confirmation seeds"
        elif mine[0] > base[0]:
            verdict = "not reached: the intervals overlap"
        else:
            verdict = "not reached: no better than the baseline"
        digits = 1 if target.metric == "mean_distance" else 2
        print(f"{kind}, {steps} learner env steps per seed\n"
              f"  {labels[target.baseline]:<16} {target.metric} {format_ci(*base, digits=digits)}\n"
              f"  {labels[target.method]:<16} {target.metric} {format_ci(*mine, digits=digits)}\n"
              f"  -> {verdict}")
    return result


__all__ = ["DEV_SEEDS", "LANE_TARGET", "Target", "TargetResult", "check_target", "control_preset", "target_preset"]
