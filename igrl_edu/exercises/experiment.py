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

``check_target(settings, seeds)`` runs the protocol itself: from the student's RRI settings it
builds the ``LanePreset`` (``target_preset``), runs ``lane_comparison.compare_methods`` on it
(``methods=("clone", "rri")``), measures both methods itself and says whether the target is
reached. It takes settings, not results: a comparison computed elsewhere could carry any label
(a 23,000-step run presented as the 8,000-step preset, the clone's distances set to 0), so none
is accepted. Not reaching the target is a result, not an error: the write-up reports it either
way. ``control_preset`` runs the control a claim about the clone's weights needs: PPO from
scratch with RRI's own settings and budget (``methods=("ppo",)``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.ppo import PPOConfig
from igrl_edu.algorithms.rri import RRIConfig
from igrl_edu.exercises.engine import ExerciseError, format_hint, require_intact
from igrl_edu.experiments import lane_comparison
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
    comparison: lane_comparison.LaneComparison = None  # what the checker ran and measured (curves, per-seed values)


def _refuse(what: str, hint: str) -> None:
    raise ExerciseError(f"{EXERCISE}: {what}\n" + format_hint(hint), EXERCISE, "protocol", "protocol")


def _check_settings(settings, seeds, target: Target) -> tuple:
    """The settings and seeds as the protocol allows them, or an ``ExerciseError`` that says why not."""
    if isinstance(settings, lane_comparison.LaneComparison):
        _refuse("it was given results; it runs the protocol itself, from your settings.",
                "Pass your RRI settings (the RRIConfig you would give target_preset) and the seeds: "
                "exercises.check_target(MY_RRI, seeds). A comparison computed elsewhere could carry any label, "
                "so check_target runs and measures the clone and RRI itself.")
    if type(settings) is not RRIConfig or type(settings.ppo) is not PPOConfig or type(settings.ppo.network) is not NetworkConfig:
        _refuse(f"the settings are a {type(settings).__name__}, not an RRIConfig (with a PPOConfig and a NetworkConfig).",
                "Build them from lane_comparison.QUICK.rri with dataclasses.replace (the notebook's rri_settings does).")
    if isinstance(seeds, int) or not all(isinstance(s, int) and not isinstance(s, bool) for s in tuple(seeds)) or not tuple(seeds):
        _refuse(f"the seeds must be a tuple of integers; got {seeds!r}.",
                f"Use exercises.DEV_SEEDS while tuning and target.confirm_seeds = {target.confirm_seeds} for the claim.")
    steps = (settings.ppo.epochs + settings.value_warmup_epochs) * settings.ppo.steps_per_epoch
    if steps > target.max_env_steps:
        _refuse(f"{target.method} takes {steps} learner env steps per seed; the budget is {target.max_env_steps}.",
                "Count (value_warmup_epochs + epochs) x steps_per_epoch; spend the budget where it helps most.")
    return tuple(seeds), steps


def check_target(settings: RRIConfig, seeds: Sequence[int] = DEV_SEEDS, target: Target = LANE_TARGET,
                 quiet: bool = False) -> TargetResult:
    """Run the protocol with the student's RRI settings on ``seeds``, measure it, and say whether the target is reached.

    Per seed: the course's narrow clone, RRI from it with ``settings``, and the fixed evaluation of
    both (``target_preset`` -> ``lane_comparison.compare_methods``), all run here; the verdict comes
    from what was measured here. A run on other seeds than ``target.confirm_seeds`` is a
    development run: it is reported, but it cannot reach the target.

    Args:
        settings: an ``RRIConfig`` within the budget (every field is the student's choice).
        seeds: the seeds to run (``DEV_SEEDS`` while tuning; ``target.confirm_seeds`` once, for the claim).
        target: the target and its protocol.
        quiet: print nothing.

    Returns:
        ``TargetResult``, with ``comparison`` the run itself (curves, per-seed values, policies).

    Raises:
        ExerciseError: results instead of settings, settings of another type, a budget above the
            target's, seeds that are not integers.
    """
    require_intact(EXERCISE)
    seeds, steps = _check_settings(settings, seeds, target)
    comparison = lane_comparison.compare_methods(target_preset(settings, seeds), methods=(target.baseline, target.method),
                                                 quiet=True)
    result = verdict(comparison, steps, target)
    if not quiet:
        print(describe_result(result, target))
    return result


def verdict(comparison: lane_comparison.LaneComparison, env_steps: int, target: Target = LANE_TARGET) -> TargetResult:
    """The target's verdict on a comparison that ``check_target`` ran: separated intervals on the confirmation seeds."""
    seeds = tuple(comparison.preset.seeds)
    confirmation = seeds == tuple(target.confirm_seeds)
    mine, base = comparison.summary(target.method, target.metric), comparison.summary(target.baseline, target.metric)
    apart = mine[0] > base[0] and intervals_separate(mine, base)
    return TargetResult(apart and confirmation, confirmation, mine, base, env_steps, seeds, comparison)


def describe_result(result: TargetResult, target: Target = LANE_TARGET) -> str:
    """What ``check_target`` prints: the kind of run, both methods' mean and 95% CI, the verdict."""
    kind = "confirmation run" if result.confirmation else f"development run (seeds {result.seeds}: not a claim)"
    labels = lane_comparison.METHOD_LABELS
    apart = result.method[0] > result.baseline[0] and intervals_separate(result.method, result.baseline)
    if result.reached:
        words = "TARGET REACHED"
    elif apart:
        words = "intervals apart on these seeds; the claim needs the confirmation seeds"
    elif result.method[0] > result.baseline[0]:
        words = "not reached: the intervals overlap"
    else:
        words = "not reached: no better than the baseline"
    digits = 1 if target.metric == "mean_distance" else 2
    return (f"{kind}, {result.env_steps} learner env steps per seed, run and measured by the checker\n"
            f"  {labels[target.baseline]:<16} {target.metric} {format_ci(*result.baseline, digits=digits)}\n"
            f"  {labels[target.method]:<16} {target.metric} {format_ci(*result.method, digits=digits)}\n"
            f"  -> {words}")


__all__ = ["DEV_SEEDS", "LANE_TARGET", "Target", "TargetResult", "check_target", "control_preset", "describe_result",
           "target_preset", "verdict"]
