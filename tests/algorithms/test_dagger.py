import gymnasium as gym
import numpy as np
import pytest
import torch

from igrl_edu.algorithms import dagger, imitation
from igrl_edu.algorithms.runner import PolicyActor, Runner
from igrl_edu.envs import CAR_WORLD_ID, FAKE_CARLA_ID
from igrl_edu.envs.experts import GaussianExpert, lane_experts
from igrl_edu.experiments.driving import evaluate_lane_policy
from igrl_edu.experiments.lane_task import LANE_ENV_KWARGS, expert_demonstrations, one_env_per_start
from igrl_edu.policies import make_policy
from igrl_edu.seeding import reset_seeds

from .conftest import TINY, mlp

HORIZON = 150  # steps: short episodes keep the lane tests to seconds
STARTS = (0, 3, 6, 9)  # four spawn points around the map


def steering_expert(obs, env):
    """A controller that reads only the lane observation: its label can be recomputed from a recorded state."""
    offset, heading_error = float(obs[0]), float(obs[1])
    return np.array([np.clip(0.3 * offset + 1.0 * heading_error, -1, 1), 0.0, 0.3], dtype=np.float32)


def steering_labels(obs: torch.Tensor) -> torch.Tensor:
    return torch.stack([torch.as_tensor(steering_expert(o.numpy(), None)) for o in obs])


class StateRecorder:
    """A sink that keeps the policy inputs x_t of every step, env after env (as DemonstrationRecorder orders them)."""

    def __init__(self):
        self.obs = []

    def add(self, t, x, step, rew, terminated, truncated, info, active):
        self.obs.append(x.numpy().copy())

    def states(self) -> torch.Tensor:
        obs = np.stack(self.obs, axis=1)  # (N, T, obs_dim)
        return torch.from_numpy(obs.reshape(-1, obs.shape[-1]))


def lane_policy(seed=0):
    env = gym.make(CAR_WORLD_ID, **LANE_ENV_KWARGS)
    torch.manual_seed(seed)
    return make_policy(env.observation_space, env.action_space, arch="mlp", hidden=(16,))


def test_beta_schedules_by_hand():
    assert [dagger.beta_schedule(i) for i in range(4)] == [1.0, 0.0, 0.0, 0.0]
    assert [dagger.beta_schedule(i, "geometric", 0.5) for i in range(4)] == [1.0, 0.5, 0.25, 0.125]
    assert [dagger.beta_schedule(i, "geometric", 0.0) for i in range(3)] == [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="schedule"):
        dagger.beta_schedule(1, "linear")


@pytest.mark.parametrize(
    "kwargs, match",
    [(dict(rounds=-1), "rounds"), (dict(steps_per_round=10, num_envs=4), "multiple"), (dict(beta="linear"), "beta"),
     (dict(beta_decay=1.5), "beta_decay"), (dict(warm_start=1), "warm_start"), (dict(imitation={}), "imitation"),
     (dict(exec_noise_std=-0.1), "exec_noise_std"), (dict(seed=-1), "seed")],
)
def test_invalid_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dagger.DAggerConfig(**kwargs)


def test_labels_are_the_experts_at_the_states_the_learner_visited():
    learner = lane_policy()
    venv = one_env_per_start(list(STARTS), max_steps=HORIZON)
    cfg = dagger.DAggerConfig(rounds=1, steps_per_round=4 * 50, num_envs=4, seed=3,
                              imitation=imitation.ImitationConfig(epochs=1, network=mlp(16)))
    seen = []
    original = imitation.train

    def spy(demos, config, policy=None, **kwargs):
        seen.append(demos)
        return original(demos, config, policy, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(imitation, "train", spy)
        result = dagger.train(venv, steering_expert, cfg, initial=learner, quiet=True)
    data = seen[-1]
    assert len(data) == 200 and result.history[1]["expert_share"] == 0.0
    # the states: those the learner visits driving alone from the round's resets (round 1's starts of seed 3)
    runner = Runner(venv)
    runner.reset(seed=reset_seeds(3, "env_resets", 4, 1))
    states = StateRecorder()
    runner.run(PolicyActor(learner, deterministic=True), states, n_steps=50)
    assert torch.allclose(data.obs, states.states())
    # the labels: the expert queried at those states, not the learner's actions
    assert torch.allclose(data.act, steering_labels(data.obs))
    assert not torch.allclose(data.act, learner.mean_action(data.obs), atol=1e-2)
    # label_gap: how far the expert's label is from the (clipped) action the learner sent, by hand
    space = venv.single_action_space
    sent = np.clip(learner.mean_action(data.obs).detach().numpy(), space.low, space.high)
    gap = np.abs(data.act.numpy().astype(np.float64) - sent).mean()
    assert result.history[1]["label_gap"] == pytest.approx(gap, rel=1e-4) and gap > 0.01
    assert np.isnan(result.history[0]["label_gap"])  # round 0 collected nothing: no learner step
    venv.close()


def test_the_data_set_aggregates_every_round():
    demos = expert_demonstrations(1, (0,), steps_per_episode=100)
    venv = one_env_per_start([0, 6], max_steps=HORIZON)
    cfg = dagger.DAggerConfig(rounds=3, steps_per_round=2 * 40, num_envs=2, warm_start=True,
                              imitation=imitation.ImitationConfig(epochs=2, network=mlp(16)))
    seen = []
    original = imitation.train
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(imitation, "train", lambda d, c, policy=None, **kw: seen.append(d) or original(d, c, policy, **kw))
        result = dagger.train(venv, lane_experts(2), cfg, initial=demos, quiet=True)
    venv.close()
    sizes = [len(d) for d in seen]
    assert sizes == [100, 180, 260, 340] == [row["dataset_size"] for row in result.history]
    assert [row["env_steps"] for row in result.history] == [0, 80, 160, 240]
    last = seen[-1]
    assert torch.equal(last.obs[:100], demos.obs) and torch.equal(last.act[:100], demos.act)  # D_0 kept
    for i, d in enumerate(seen[:-1]):  # each round's D is a prefix of the next: nothing dropped or relabelled
        assert torch.equal(last.obs[: len(d)], d.obs) and torch.equal(last.act[: len(d)], d.act)


def test_round_0_is_the_clone_that_algorithm_1_gives_with_the_runs_seed():
    # DAgger, RRI and IBRL of one seed start from the same pi_IL: round 0 is Algorithm 1 on D_0 with
    # the run's seed, bit for bit; the later re-fits have seeds of their own
    demos = expert_demonstrations(1, (0,), steps_per_episode=100)
    il = imitation.ImitationConfig(epochs=2, network=mlp(16), seed=7)
    venv = one_env_per_start([0, 6], max_steps=HORIZON)
    seeds, rounds = [], []
    original = imitation.train

    def keep(policy):
        rounds.append(torch.nn.utils.parameters_to_vector(policy.parameters()).detach().clone())
        return {}

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(imitation, "train", lambda d, c, policy=None, **kw: seeds.append(c.seed) or original(d, c, policy, **kw))
        dagger.train(venv, lane_experts(2), dagger.DAggerConfig(rounds=2, steps_per_round=80, num_envs=2, imitation=il,
                                                                seed=7), initial=demos, quiet=True, evaluate=keep)
    venv.close()
    pi_il = imitation.train(demos, il, quiet=True).policy
    assert torch.equal(rounds[0], torch.nn.utils.parameters_to_vector(pi_il.parameters()).detach())
    assert seeds[0] == 7 and len(set(seeds)) == 3


def test_the_beta_schedule_is_honoured():
    venv = one_env_per_start(list(STARTS), max_steps=HORIZON)
    cfg = dagger.DAggerConfig(rounds=3, steps_per_round=4 * 300, num_envs=4, beta="geometric", beta_decay=0.5,
                              imitation=imitation.ImitationConfig(epochs=1, network=mlp(16)))
    result = dagger.train(venv, lane_experts(4), cfg, quiet=True)
    venv.close()
    assert [row["beta"] for row in result.history] == [1.0, 0.5, 0.25, 0.125]
    share = [row["expert_share"] for row in result.history]
    assert share[0] == 1.0  # round 0: the expert's own data
    gaps = [row["label_gap"] for row in result.history]
    assert np.isnan(gaps[0]) and all(g > 0 for g in gaps[1:])  # measured only where the learner drove
    for beta, measured in zip((0.5, 0.25, 0.125), share[1:]):  # 1200 coin flips: binomial sd <= 0.015
        assert abs(measured - beta) < 0.05, share


def test_dagger_beats_cloning_where_cloning_drifts():
    # one clean expert episode from spawn point 0: the clone leaves the road from every start
    # (lesson 02's compounding error); two DAgger rounds of the learner's states labelled by the
    # expert bring it round the map
    evaluate = lambda p: evaluate_lane_policy(p, STARTS, (0,), max_steps=HORIZON).as_dict()  # noqa: E731
    demos = expert_demonstrations(1, (0,), steps_per_episode=HORIZON)
    fit = imitation.ImitationConfig(epochs=30, network=mlp(32, 32))
    clone = imitation.train(demos, fit, quiet=True).policy
    venv = one_env_per_start(list(STARTS), max_steps=HORIZON)
    cfg = dagger.DAggerConfig(rounds=2, steps_per_round=4 * HORIZON, num_envs=4, imitation=fit)
    result = dagger.train(venv, lane_experts(4), cfg, initial=demos, evaluate=evaluate, quiet=True)
    venv.close()
    bc = evaluate(clone)
    assert bc["success_rate"] <= 0.25 and result.history[0]["success_rate"] == bc["success_rate"]
    assert result.history[-1]["success_rate"] >= 0.75
    assert result.history[-1]["mean_distance"] > bc["mean_distance"] + 40.0
    assert result.history[-1]["expert_labels"] == HORIZON + 2 * 4 * HORIZON


def test_dagger_on_fake_carla_with_the_gaussian_expert():
    env = gym.make(FAKE_CARLA_ID, **TINY)
    expert = GaussianExpert(seed=0)
    cfg = dagger.DAggerConfig(rounds=2, steps_per_round=400, num_envs=1,
                              imitation=imitation.ImitationConfig(epochs=5, network=mlp(32, 32)))
    result = dagger.train(env, expert, cfg, quiet=True)
    assert [row["dataset_size"] for row in result.history] == [400, 800, 1200]
    mean = result.policy.mean_action(torch.rand(200, 1, 4, 5)).mean(0).numpy()
    assert np.abs(mean - expert.expected_clipped_mean()).max() < 0.08, mean


def test_select_metric_returns_the_best_round():
    env = gym.make(FAKE_CARLA_ID, **TINY)
    scores = iter([0.2, 0.9, 0.5])
    cfg = dagger.DAggerConfig(rounds=2, steps_per_round=100, num_envs=1, select_metric="score",
                              imitation=imitation.ImitationConfig(epochs=1, network=mlp(8)))
    policies = []

    def evaluate(policy):
        policies.append(policy)
        return {"score": next(scores)}

    result = dagger.train(env, GaussianExpert(), cfg, evaluate=evaluate, quiet=True)
    assert result.policy is policies[1]
    with pytest.raises(ValueError, match="evaluate hook"):
        dagger.train(env, GaussianExpert(), cfg, quiet=True)


def test_ctrl_c_keeps_the_finished_rounds():
    env = gym.make(FAKE_CARLA_ID, **TINY)
    cfg = dagger.DAggerConfig(rounds=3, steps_per_round=100, num_envs=1,
                              imitation=imitation.ImitationConfig(epochs=1, network=mlp(8)))
    policies = []

    def evaluate(policy):
        if len(policies) == 2:
            raise KeyboardInterrupt
        policies.append(policy)
        return {}

    with pytest.warns(UserWarning, match="interrupted"):
        result = dagger.train(env, GaussianExpert(), cfg, evaluate=evaluate, quiet=True)
    assert result.interrupted and len(result.history) == 2 and result.policy is policies[1]


def test_bad_arguments_are_clear_errors():
    env = gym.make(FAKE_CARLA_ID, **TINY)
    with pytest.raises(TypeError, match="DAggerConfig"):
        dagger.train(env, GaussianExpert(), imitation.ImitationConfig())
    with pytest.raises(TypeError, match="initial"):
        dagger.train(env, GaussianExpert(), dagger.DAggerConfig(num_envs=1), initial="demos.pt")
    with pytest.raises(ValueError, match="expects observations"):
        dagger.train(env, GaussianExpert(), dagger.DAggerConfig(num_envs=1), initial=lane_policy())


def test_docstring_examples():
    import doctest

    assert doctest.testmod(dagger).failed == 0
