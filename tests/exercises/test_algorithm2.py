"""check_policy_gradient: Algorithm 2 written end to end must learn to drive; the library's may not be borrowed.

Two tests train for real (40,000 car-steps each, about 20 s of CPU): a right implementation reaches
the target, one whose step descends misses it.
"""
import dataclasses

import gymnasium as gym
import pytest
import torch

from igrl_edu import exercises
from igrl_edu.algorithms import core
from igrl_edu.algorithms import policy_gradient as library_pg
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.exercises import ExerciseError, ReferenceUsedError
from igrl_edu.experiments.lane_task import lane_env_kwargs
from tests.exercises.answers import reward_to_go

#: A budget of 80 car-steps (10 steps of 8 cars), for the tests that stop or refuse a run.
TINY = dataclasses.replace(exercises.LANE_PG, epochs=1, steps_per_epoch=80)


def algorithm_2(env, policy, value_fn, config, ascend=True):
    """A student's Algorithm 2 with a baseline (``ascend=False``: the classic sign slip)."""
    steps = config.steps_per_epoch // env.num_envs
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.lr)
    vf_optimizer = torch.optim.Adam(value_fn.parameters(), lr=config.vf_lr)
    history = []
    for k in range(config.epochs):
        obs, _ = env.reset(seed=config.seed if k == 0 else None)
        xs, acts, rews, dones = [], [], [], []
        for _ in range(steps):
            s = torch.as_tensor(obs, dtype=torch.float32)
            policy.obs_norm.update(s)
            x = policy.normalize(s)
            env_action, raw, _, _ = policy.sample(x)
            obs, rew, terminated, truncated, _ = env.step(env_action)
            xs.append(x)
            acts.append(raw)
            rews.append(torch.as_tensor(rew, dtype=torch.float32))
            dones.append(torch.as_tensor(terminated | truncated))
        x, act = torch.stack(xs).flatten(0, 1), torch.stack(acts).flatten(0, 1)
        rew, done = torch.stack(rews), torch.stack(dones)
        done[-1] = True
        ret = reward_to_go(rew, config.gamma, done).flatten()
        with torch.no_grad():
            psi = ret - value_fn(x)
        loss = (-1.0 if ascend else 1.0) * (psi * policy.log_prob(x, act)).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        for _ in range(config.vf_iters):
            v_loss = ((value_fn(x) - ret) ** 2).mean()
            vf_optimizer.zero_grad()
            v_loss.backward()
            vf_optimizer.step()
        history.append({"epoch": k, "reward_per_step": float(rew.mean())})
    return policy, history


def test_a_right_algorithm_2_reaches_the_target(one_thread, capsys):
    result = exercises.check_policy_gradient(algorithm_2)
    run = result.seeds[0]
    assert result.reached and run.distance >= exercises.PG_TARGET.min_distance
    assert run.env_steps == exercises.LANE_PG.epochs * exercises.LANE_PG.steps_per_epoch  # counted while it ran
    assert run.untrained_distance < 10.0  # the policy as handed over stands nearly still
    assert len(result.column("reward_per_step")) == exercises.LANE_PG.epochs
    assert "✓ check_policy_gradient: target reached" in capsys.readouterr().out


def test_a_step_that_descends_misses_the_target(one_thread):
    with pytest.raises(ExerciseError, match="the target is missed") as info:
        exercises.check_policy_gradient(lambda env, policy, value_fn, config: algorithm_2(env, policy, value_fn, config,
                                                                                          ascend=False))
    assert info.value.mistake == "target_missed" and "the step ascends J" in str(info.value)


# --------------------------------------------------------------------------------------------
# What is refused before anything is learned
# --------------------------------------------------------------------------------------------


def test_the_librarys_algorithm_2_is_refused():
    def student(env, policy, value_fn, config):
        result = library_pg.train(env, config, policy=policy, quiet=True)
        return result.policy, result.history

    with pytest.raises(ReferenceUsedError, match="policy_gradient.train"):
        exercises.check_policy_gradient(student, TINY)


def test_the_librarys_sums_are_refused():
    def student(env, policy, value_fn, config):
        rew, done = torch.zeros(10, 8), torch.zeros(10, 8, dtype=torch.bool)
        core.discounted_returns(rew, config.gamma, done)
        return policy, []

    with pytest.raises(ReferenceUsedError, match="core.discounted_returns"):
        exercises.check_policy_gradient(student, TINY)


def test_the_rollout_machinery_reached_at_run_time_is_stopped(one_thread):
    def student(env, policy, value_fn, config):
        runner_module = __import__("igrl_edu.algorithms.runner", fromlist=["x"])
        getattr(runner_module, "Run" + "ner")(env, policy.obs_norm)
        return policy, []

    with pytest.raises(ReferenceUsedError, match="Runner .it called it while being checked."):
        exercises.check_policy_gradient(student, TINY)


def drive(env, policy, steps):
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        obs = env.step(policy.sample(policy.normalize(torch.as_tensor(obs, dtype=torch.float32)))[0])[0]


def test_steps_past_the_budget_are_stopped(one_thread):
    def student(env, policy, value_fn, config):
        drive(env, policy, 11)  # 88 car-steps; the budget is 80
        return policy, []

    with pytest.raises(ReferenceUsedError, match="past its limit .80 x car-steps."):
        exercises.check_policy_gradient(student, TINY)


def test_steps_of_another_car_world_count_too(one_thread):
    def student(env, policy, value_fn, config):
        drive(env, policy, 5)  # 40 car-steps on the env handed over ...
        own = gym.make(CAR_WORLD_ID, **lane_env_kwargs())  # ... and 41 on one of its own
        obs, _ = own.reset(seed=1)
        for _ in range(41):
            obs = own.step(policy.act(obs)[0][0])[0]
        return policy, []

    with pytest.raises(ReferenceUsedError, match="past its limit"):
        exercises.check_policy_gradient(student, TINY)


def test_a_policy_returned_unchanged_is_refused(one_thread):
    def student(env, policy, value_fn, config):
        drive(env, policy, 10)
        return policy, [{"reward_per_step": 0.7}]

    with pytest.raises(ExerciseError, match="nothing was learned") as info:
        exercises.check_policy_gradient(student, TINY)
    assert info.value.mistake == "no_update"


@pytest.mark.parametrize("returned, words", [
    (lambda policy: None, "returned a NoneType; expected .policy, history."),
    (lambda policy: (torch.nn.Linear(2, 2), []), "the policy returned is a Linear"),
    (lambda policy: (policy, [1.0]), "not a list of dicts"),
])
def test_what_is_returned_is_checked(one_thread, returned, words):
    with pytest.raises(ExerciseError, match=words) as info:
        exercises.check_policy_gradient(lambda env, policy, value_fn, config: returned(policy), TINY)
    assert info.value.mistake == "bad_return"


def test_the_settings_must_be_algorithm_2_with_a_baseline():
    with pytest.raises(ExerciseError, match="psi='baseline'"):
        exercises.check_policy_gradient(algorithm_2, dataclasses.replace(TINY, psi="total"))
