"""DAgger, Dataset Aggregation (Ross, Gordon & Bagnell 2011), beside the paper's Algorithm 1.

Behaviour cloning trains on the states the *expert* visits; the clone then drives into states
the expert never showed it, errs more there, and drifts further (the compounding error of
lesson 02). DAgger asks the expert what it would have done in the states the *learner*
visits, adds those labels to the data, and clones again. Pseudocode (Ross et al. 2011,
Algorithm 3.1, with their iteration i = 1 .. N numbered 0 .. N here)::

    D <- {}
    for i = 0, 1, ..., N:
        pi_i <- beta_i pi* + (1 - beta_i) pi_hat_i      # beta_0 = 1: pi_0 is the expert itself
        run pi_i for T steps                             # per env and step: the expert's action
                                                          # with probability beta_i, else the learner's
        D_i <- {(s, pi*(s)) : s visited by pi_i}         # the label is always the EXPERT's action
        D <- D u D_i                                     # aggregate
        pi_hat_{i+1} <- Algorithm 1 (MSE, eq. 1) on D
    return pi_hat_{N+1}   (or the best pi_hat_i on a validation measure)

Round 0 (beta_0 = 1) is ordinary behaviour cloning: its data set is the expert's own. It can
also be handed in: ``initial=Demonstrations`` are D_0 (a clone is fitted on them first), and
``initial=GaussianPolicy`` is pi_hat_1 (D starts empty, round 0 collects nothing).

The beta schedule (``beta_schedule``). Ross et al. require only that the mean of beta_i over the
rounds go to 0. Their simplest, "parameter-free" choice is beta_i = 1 in the first round and 0
afterwards ("indicator", our default): from round 1 on the learner drives alone and the expert
only labels. Their other suggestion, beta_i = p^i ("geometric", p = ``beta_decay``), hands the
wheel over gradually: at beta = 0.5 half the steps are the expert's, which keeps the learner
from wandering off into states no one will meet.

What each round costs: ``steps_per_round`` env steps and as many expert labels (queries of
pi* at the learner's states). The history counts both, so that DAgger can be put on the same
axis as methods that use a fixed demonstration set plus reward (RRI, IBRL).

Symbols -> code:  N: ``rounds``;  T: ``steps_per_round``;  beta_i: ``beta_schedule(i, ...)``;
pi*: ``experts``;  pi_hat_i: ``result.policy`` after round i - 1;  D: the aggregated
``Demonstrations``.
"""
from __future__ import annotations

import copy
import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence, Union

import numpy as np

from igrl_edu.algorithms import imitation
from igrl_edu.algorithms.config import (
    check_bool,
    check_choice,
    check_config,
    check_instance,
    check_int,
    check_real,
    check_seed,
)
from igrl_edu.algorithms.env_adapters import EnvLike, check_box_spaces, check_policy_fits, make_vector_env
from igrl_edu.algorithms.imitation import DemonstrationRecorder, Demonstrations, ImitationConfig
from igrl_edu.algorithms.runner import ExpertActor, Runner
from igrl_edu.algorithms.training import TrainResult, keep_on_interrupt, progress
from igrl_edu.envs.experts import Expert
from igrl_edu.policies import GaussianPolicy
from igrl_edu.seeding import nested_seed, reset_seeds

__all__ = ["BETA_SCHEDULES", "DAggerConfig", "beta_schedule", "train"]

#: "indicator": beta_0 = 1, beta_i = 0 after (Ross et al.'s parameter-free choice);
#: "geometric": beta_i = p^i.
BETA_SCHEDULES = ("indicator", "geometric")

#: An evaluation hook: the policy after a round's re-fit -> metrics for that round's history row.
Evaluate = Callable[[GaussianPolicy], dict]


def beta_schedule(i: int, kind: str = "indicator", decay: float = 0.5) -> float:
    """beta_i, the probability that the expert's action (not the learner's) is sent in round i.

    >>> [beta_schedule(i) for i in range(3)]
    [1.0, 0.0, 0.0]
    >>> [beta_schedule(i, "geometric", 0.5) for i in range(4)]
    [1.0, 0.5, 0.25, 0.125]
    """
    if i < 0:
        raise ValueError(f"the round index must be >= 0; got {i}")
    if kind == "indicator":
        return 1.0 if i == 0 else 0.0
    if kind == "geometric":
        return float(decay) ** i
    raise ValueError(f"the beta schedule must be one of {BETA_SCHEDULES}; got {kind!r}")


@dataclass(frozen=True)
class DAggerConfig:
    """DAgger's hyperparameters. Defaults: Ross et al.'s parameter-free beta, a new fit per round."""

    rounds: int = 5  # N: rounds after round 0 (the expert's own data set)
    steps_per_round: int = 1000  # T: env steps (= expert labels) collected per round, all envs together
    num_envs: int = 4  # environments stepped in lockstep; T is split between them
    beta: str = "indicator"  # the beta_i schedule: "indicator" (1, 0, 0, ...) or "geometric" (p^i)
    beta_decay: float = 0.5  # p of the geometric schedule
    warm_start: bool = False  # re-fit from the last policy (True) or a new network per round (Ross et al.)
    exec_noise_std: float = 0.0  # Gaussian noise on the expert's executed action (DART); labels stay clean
    imitation: ImitationConfig = field(default_factory=ImitationConfig)  # Algorithm 1 for every re-fit
    select_metric: Optional[str] = None  # None: return the last policy; a key of the evaluate hook's
    # metrics: return the round whose value is highest (Ross et al.'s "best on validation")
    seed: int = 0  # the run's one seed: each round's resets, beta coin flips and re-fit come from its streams

    def __post_init__(self):
        check_int(self, "rounds", 0)
        check_int(self, "steps_per_round", 1)
        check_int(self, "num_envs", 1)
        if self.steps_per_round % self.num_envs:
            raise ValueError(f"DAggerConfig.steps_per_round ({self.steps_per_round}) must be a multiple of "
                             f"num_envs ({self.num_envs})")
        check_choice(self, "beta", BETA_SCHEDULES)
        check_real(self, "beta_decay", 0.0, 1.0)
        check_bool(self, "warm_start")
        check_real(self, "exec_noise_std", 0.0)
        check_instance(self, "imitation", ImitationConfig)
        if self.select_metric is not None and not isinstance(self.select_metric, str):
            raise ValueError(f"DAggerConfig.select_metric must be None or a metric name; got {self.select_metric!r}")
        check_seed(self)


def train(
    env: EnvLike,
    experts: Union[Expert, Sequence[Expert]],
    config: DAggerConfig = DAggerConfig(),
    initial: Union[None, Demonstrations, GaussianPolicy] = None,
    env_kwargs: Optional[dict] = None,
    evaluate: Optional[Evaluate] = None,
    quiet: bool = False,
    desc: str = "DAgger",
) -> TrainResult:
    """DAgger: roll out the learner (mixed with the expert by beta_i), relabel, aggregate, re-fit.

    Args:
        env: an id, an env or a SAME_STEP ``SyncVectorEnv`` of ``config.num_envs`` envs (the
            experts read each sub-env's state); a given env is not closed.
        experts: ``expert(obs, env.unwrapped) -> action``, one per sub-env (for CarWorld:
            ``envs.experts.lane_experts(num_envs)``), or one shared by all.
        config: ``DAggerConfig``.
        initial: None (round 0 collects ``steps_per_round`` expert steps), the expert's
            ``Demonstrations`` (D_0: round 0 only fits them) or a ``GaussianPolicy``
            (pi_hat_1: round 0 fits nothing and D starts empty). Neither is changed.
        env_kwargs: ``gym.make`` keyword arguments (ids only).
        evaluate: called with the policy after each round; its dict joins the round's row.
        quiet: no progress bar.

    Returns:
        ``TrainResult`` with one ``history`` row per round: round, beta, new_pairs,
        dataset_size, expert_labels (labels in D so far), env_steps (steps this trainer drove so
        far), expert_share (measured share of steps where the expert's action was sent),
        label_gap (mean |expert label - action sent| at the steps the learner drove: how much the
        expert corrects the learner at its own states; NaN where the expert drove throughout),
        episodes and episode_length (whole episodes of the round's rollouts, NaN if none),
        train_loss and val_loss (the re-fit's last epoch), wall_time, and the ``evaluate``
        metrics. ``result.policy`` is the last (or the ``select_metric``-best) policy. Ctrl-C
        keeps the finished rounds and the policy after the last of them.
    """
    check_config(config, DAggerConfig, "dagger.train")
    if config.select_metric is not None and evaluate is None:
        raise ValueError("DAggerConfig.select_metric needs an evaluate hook to measure each round")
    if initial is not None and not isinstance(initial, (Demonstrations, GaussianPolicy)):
        raise TypeError(f"initial must be None, Demonstrations or a GaussianPolicy; got {type(initial).__name__}")
    venv = make_vector_env(env, config.num_envs, env_kwargs)
    try:
        check_box_spaces(venv)
        if isinstance(initial, GaussianPolicy):
            check_policy_fits(initial, venv, "the initial policy")
        return _rounds(venv, experts, config, initial, evaluate, quiet, desc)
    finally:
        if isinstance(env, str):  # close only what we opened
            venv.close()


def _rounds(venv, experts, config: DAggerConfig, initial, evaluate, quiet: bool, desc: str) -> TrainResult:
    data: Optional[Demonstrations] = initial if isinstance(initial, Demonstrations) else None
    policy: Optional[GaussianPolicy] = copy.deepcopy(initial) if isinstance(initial, GaussianPolicy) else None
    result = TrainResult(policy=policy, config=config)
    runner = Runner(venv)  # the recorder keeps raw observations; each fit normalises them itself
    env_steps, start = 0, time.perf_counter()
    candidates = []  # (metric, round, policy) when the best round is returned

    with keep_on_interrupt(result, stage="collection"):
        for i in progress(config.rounds + 1, desc, quiet):
            beta = beta_schedule(i, config.beta, config.beta_decay)
            row = {"round": i, "beta": beta, "new_pairs": 0, "expert_share": float("nan"),
                   "label_gap": float("nan"), "episodes": 0, "episode_length": float("nan")}
            collect = not (i == 0 and initial is not None)  # round 0's data may be given
            if collect:
                # pi_i = beta_i pi* + (1 - beta_i) pi_hat_i, run for T steps
                result.stage = "collection"
                learner = policy if beta < 1.0 else None
                # the coin, the noise and the starts of round i: streams of the run's seed, indexed by i
                actor = ExpertActor(experts, config.exec_noise_std, learner=learner, beta=beta, seed=config.seed,
                                    index=(i,))
                runner.reset(seed=reset_seeds(config.seed, "env_resets", venv.num_envs, i))
                recorder = DemonstrationRecorder()
                episodes = runner.run(actor, recorder, n_steps=config.steps_per_round // venv.num_envs)
                # D_i = {(s, pi*(s))}: the states pi_i visited, labelled by the expert
                new = recorder.demonstrations(venv, source={"dagger_round": i, "beta": beta})
                data = new if data is None else data + new  # D <- D u D_i
                env_steps += len(new)
                row.update(new_pairs=len(new), expert_share=float(np.mean(recorder.expert_acted)),
                           label_gap=recorder.label_gap(),  # |a* - a| where the learner drove
                           episodes=len(episodes),
                           episode_length=float(np.mean(episodes.lengths)) if len(episodes) else float("nan"))
            fit_losses = {"train_loss": float("nan"), "val_loss": float("nan")}
            if data is not None:
                # pi_hat_{i+1} <- Algorithm 1 (eq. 1) on the aggregate D
                result.stage = "refit"
                # round 0 is Algorithm 1 on D_0 with the run's own seed: pi_IL itself, the clone that the
                # other methods of this seed start from; each later re-fit has a seed of its own
                fit_seed = config.seed if i == 0 else nested_seed(config.seed, "refits", i)
                fit_config = dataclasses.replace(config.imitation, seed=fit_seed)
                start_from = policy if (config.warm_start and policy is not None) else None
                fit = imitation.train(data, fit_config, policy=start_from, quiet=True)
                if fit.interrupted:  # Ctrl-C inside the fit: keep the last finished round's policy
                    result.interrupted = True
                    break
                policy = fit.policy
                fit_losses = {k: fit.history[-1][k] for k in fit_losses}
            row.update(dataset_size=0 if data is None else len(data),
                       expert_labels=0 if data is None else len(data), env_steps=env_steps, **fit_losses)
            if evaluate is not None:
                metrics = evaluate(policy)
                clash = set(metrics) & set(row)
                if clash:
                    raise ValueError(f"the evaluate hook's metrics {sorted(clash)} clash with DAgger's history fields")
                if config.select_metric is not None and config.select_metric not in metrics:
                    raise ValueError(f"select_metric {config.select_metric!r} is not among the evaluate "
                                     f"hook's metrics {sorted(metrics)}")
                row.update(metrics)
            row["wall_time"] = time.perf_counter() - start
            result.history.append(row)  # the round is finished: its row and its policy together
            result.policy = policy
            if config.select_metric is not None:
                candidates.append((float(row[config.select_metric]), i, policy))
        else:
            result.stage = None
    if candidates:  # the best round (the later one on a tie)
        best = max(candidates, key=lambda c: (c[0], c[1]))
        result.policy = best[2]
    if result.policy is None:  # only after Ctrl-C in round 0: there is nothing to keep
        raise KeyboardInterrupt("DAgger was interrupted before its first policy was fitted")
    return result
