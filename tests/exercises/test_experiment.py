"""check_target: the protocol of homework 6 is enforced, and the verdict follows the intervals."""
import dataclasses

import numpy as np
import pytest
import torch

from igrl_edu import exercises
from igrl_edu.exercises import ExerciseError, experiment
from igrl_edu.experiments import lane_comparison, lane_task


class Scores:
    """Stands in for a LaneEvaluation: fixed metric values."""

    def __init__(self, **metrics):
        self.metrics = metrics

    def metric(self, name):
        return self.metrics[name]


def comparison(clone, rri, preset=None, methods=("clone", "rri")):
    """A LaneComparison with the given per-seed distances (m) and no training."""
    preset = preset or exercises.target_preset(_small_rri(), exercises.LANE_TARGET.confirm_seeds[: len(clone)])
    values = {"clone": clone, "rri": rri}
    evaluations = {m: [Scores(success_rate=0.0, mean_distance=v, reward_per_step=0.0) for v in values[m]] for m in methods}
    return lane_comparison.LaneComparison(preset, methods, evaluations, {}, {}, Scores(mean_distance=159.0))


def _small_rri(**ppo_fields):
    """Lesson 05's RRI cut to 1 + 7 epochs of 1000 steps: the homework's starting point (8000 steps)."""
    return dataclasses.replace(lane_comparison.QUICK.rri, value_warmup_epochs=1,
                               ppo=dataclasses.replace(lane_comparison.QUICK.rri.ppo, **{"epochs": 7, **ppo_fields}))


def test_target_preset_keeps_the_fixed_parts_and_counts_the_budget():
    preset = exercises.target_preset(_small_rri(), (0, 1, 2))
    assert preset.demos == lane_task.NARROW_DEMOS and preset.imitation == lane_comparison.QUICK.imitation
    assert preset.eval_spawn_indices == lane_task.ALL_SPAWNS and preset.seeds == (0, 1, 2)
    assert preset.env_steps("rri") == 8000 == preset.env_steps("ppo") == exercises.LANE_TARGET.max_env_steps


def report(result):
    return experiment.describe_result(result)


def test_a_separated_confirmation_reaches_the_target():
    seeds = len(exercises.LANE_TARGET.confirm_seeds)
    result = experiment.verdict(comparison([40.0, 50.0, 45.0, 60.0, 55.0][:seeds], [140.0, 130.0, 150.0, 135.0, 145.0][:seeds]), 8000)
    assert result.reached and result.confirmation and result.env_steps == 8000
    assert "TARGET REACHED" in report(result) and "run and measured by the checker" in report(result)


def test_the_target_is_the_distance_driven_not_the_success_rate():
    # a policy that stands still never leaves the road: "success" would reward it
    assert exercises.LANE_TARGET.metric == "mean_distance" and "distance driven" in exercises.LANE_TARGET.describe()


def test_the_control_is_ppo_from_scratch_with_rris_settings_and_budget():
    rri = dataclasses.replace(_small_rri(lr=3e-3), init_log_std=-1.0)
    control = exercises.control_preset(rri, (0, 1))
    assert control.env_steps("ppo") == 8000 == control.env_steps("rri")
    assert control.ppo.lr == 3e-3 and control.ppo.anneal_lr == rri.ppo.anneal_lr and control.ppo.epochs == 8
    assert control.ppo.network.init_log_std == -1.0 and not control.ppo.network.obs_norm
    assert control.ppo.network.hidden == lane_comparison.QUICK.imitation.network.hidden  # the clone's architecture


@pytest.mark.parametrize("clone, rri, words", [
    ([40.0, 50.0, 45.0, 60.0, 55.0], [30.0, 150.0, 45.0, 90.0, 60.0], "the intervals overlap"),
    ([40.0, 50.0, 45.0, 60.0, 55.0], [10.0, 15.0, 20.0, 5.0, 12.0], "no better than the baseline"),
])
def test_overlap_or_worse_is_not_reached(clone, rri, words):
    result = experiment.verdict(comparison(clone, rri), 8000)
    assert not result.reached and words in report(result)


def test_a_development_run_cannot_reach_the_target():
    dev = comparison([40.0, 45.0, 50.0], [140.0, 150.0, 145.0], exercises.target_preset(_small_rri(), exercises.DEV_SEEDS))
    result = experiment.verdict(dev, 8000)
    assert not result.reached and not result.confirmation
    assert "development run" in report(result) and "the claim needs the confirmation seeds" in report(result)


@pytest.mark.parametrize("settings, seeds, words", [
    (lambda: comparison([40.0] * 5, [140.0] * 5), exercises.DEV_SEEDS, "it was given results; it runs the protocol itself"),
    (lambda: exercises.target_preset(_small_rri()), exercises.DEV_SEEDS, "not an RRIConfig"),
    (lambda: _small_rri(epochs=8), exercises.DEV_SEEDS, "9000 learner env steps per seed; the budget is 8000"),
    (lambda: _small_rri(), 3, "the seeds must be a tuple of integers"),
    (lambda: _small_rri(), (0.5, 1.5), "the seeds must be a tuple of integers"),
])
def test_what_the_protocol_refuses_is_named_before_anything_runs(settings, seeds, words):
    with pytest.raises(ExerciseError, match=words) as info:
        exercises.check_target(settings(), seeds)
    assert info.value.mistake == "protocol"


def test_a_subclass_of_the_settings_is_refused():
    @dataclasses.dataclass(frozen=True)
    class Cheaper(type(_small_rri())):
        pass

    with pytest.raises(ExerciseError, match="not an RRIConfig"):
        exercises.check_target(Cheaper(ppo=_small_rri().ppo, value_warmup_epochs=1))


def test_check_target_runs_and_measures_the_protocol_itself(one_thread, capsys):
    # the pieces fit together: settings -> target_preset -> compare_methods -> verdict (one seed, a tiny budget)
    tiny = dataclasses.replace(lane_comparison.QUICK.rri, value_warmup_epochs=0,
                               ppo=dataclasses.replace(lane_comparison.QUICK.rri.ppo, epochs=1, steps_per_epoch=200, minibatch_size=100))
    result = exercises.check_target(tiny, (0,))
    assert result.env_steps == 200 and not result.reached and not result.confirmation  # one seed: no claim
    assert np.isnan(result.method[1])
    ran = result.comparison
    assert ran.preset == exercises.target_preset(tiny, (0,)) and ran.methods == ("clone", "rri")
    assert [len(h) for h in ran.histories["rri"]] == [1] and ran.histories["rri"][0][-1]["env_steps"] == 200
    assert result.method[0] == ran.summary("rri", "mean_distance")[0]  # the verdict is on what the checker measured
    assert "run and measured by the checker" in capsys.readouterr().out
