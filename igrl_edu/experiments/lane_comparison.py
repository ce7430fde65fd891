"""The lane-keeping comparison of the lessons: brittle cloning, PPO from scratch and RRI (paper Sec. 3.2, 6.1).

The paper did not test the Reward-Reinforced Imitator (RRI: PPO started from the cloned
weights) because it expected cloning to solve Fake CARLA already (lessons 02 and 07 show that
it leaves a little to improve there). On the car world's lane task cloning is brittle, which
leaves RL much more to fix. The lessons (02, 05) build it from three modules::

    demos  = lane_task.expert_demonstrations(n_episodes, spawn_points, seed, exec_noise_std)  # LaneExpert
    pi_IL  = lane_task.clone(demos, ImitationConfig(...))                                    # Algorithm 1
    traj   = driving.drive(env_kwargs, pi_IL, spawn_index, seed)                              # one episode
    scores = driving.evaluate_lane_policy(pi_IL, spawn_indices, seeds)                       # many episodes
    table  = lane_comparison.compare_methods(QUICK).format_table()  # clone / PPO / RRI / RRI frozen, over seeds

The task and its demonstrations live in ``lane_task``, driving and the metrics in ``driving``;
this module holds the presets and the comparison.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np

from igrl_edu.algorithms import ppo, rri
from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.imitation import ImitationConfig
from igrl_edu.algorithms.ppo import PPOConfig
from igrl_edu.algorithms.rri import RRIConfig
from igrl_edu.algorithms.training import tqdm  # a widget in notebooks with ipywidgets, text elsewhere
from igrl_edu.envs import CAR_WORLD_ID, CAR_WORLD_MAX_STEPS
from igrl_edu.envs.experts import LaneExpert
from igrl_edu.experiments.driving import RATES, LaneEvaluation, evaluate_starts, evaluation_starts
from igrl_edu.experiments.lane_task import ALL_SPAWNS, NARROW_DEMOS, DemoSpec, clone, lane_env_kwargs
from igrl_edu.experiments.stats import format_ci, format_rate, intervals_separate, mean_ci, rate_ci

#: The methods that ``compare_methods`` can run, in table order.
METHODS = ("clone", "ppo", "rri", "rri_frozen")
METHOD_LABELS = {
    "expert": "expert (LaneExpert)",
    "clone": "cloning alone",
    "ppo": "PPO from scratch",
    "rri": "RRI",
    "rri_frozen": "RRI, frozen layers",
}
#: The metrics of the comparison's table: route completion first (the score), then success (completion
#: >= 0.9 on the road), staying on the road, distance, |offset| over the moving episodes, reward.
TABLE_METRICS = ("route_completion", "success_rate", "on_road_rate", "mean_distance", "mean_abs_offset",
                 "reward_per_step")
#: Column headings of ``format_table``.
HEADINGS = {"route_completion": "completion", "success_rate": "success", "on_road_rate": "stayed on road",
            "mean_distance": "distance (m)", "mean_abs_offset": "|offset| (m)", "reward_per_step": "reward/step"}


@dataclass(frozen=True)
class LanePreset:
    """Everything ``compare_methods`` runs: the data, each learner's settings, the evaluation.

    The RL learners train on the lane task from every spawn point (the task the clone is
    scored on); PPO from scratch gets as many env steps as RRI's warm-up plus training.
    """

    name: str  # printed in tables
    seeds: tuple  # one full pipeline (demos, clone, PPO, RRI, RRI frozen) per seed
    demos: DemoSpec  # the demonstrations cloned (narrow: cloning is brittle)
    imitation: ImitationConfig  # Algorithm 1
    ppo: PPOConfig  # PPO from scratch (the better of the two settings we tried for it)
    rri: RRIConfig  # RRI = PPO from the cloned weights (Sec. 3.2)
    freeze: tuple  # layers kept at their cloned weights in "rri_frozen" (Sec. 6.1)
    train_spawn_points: Optional[tuple] = None  # where RL episodes start; None = all 12
    eval_spawn_indices: tuple = ALL_SPAWNS  # evaluation episodes start at each of these spawn points ...
    eval_repeats: int = 1  # ... this many times, each start's initial speed from the seed's evaluation stream
    eval_max_steps: int = CAR_WORLD_MAX_STEPS  # evaluation horizon, steps of 0.1 s

    def __post_init__(self):
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "freeze", tuple(self.freeze))
        if not self.seeds:
            raise ValueError("LanePreset.seeds must hold at least one seed")
        ppo_steps = self.ppo.epochs * self.ppo.steps_per_epoch
        rri_steps = (self.rri.ppo.epochs + self.rri.value_warmup_epochs) * self.rri.ppo.steps_per_epoch
        if ppo_steps != rri_steps:
            raise ValueError(f"PPO from scratch ({ppo_steps} env steps) and RRI ({rri_steps}) must get the same budget")

    @property
    def train_env_kwargs(self) -> dict:
        return lane_env_kwargs(self.train_spawn_points)

    def env_steps(self, method: str) -> int:
        """Env steps the learner itself takes (the expert's demonstration steps not included)."""
        if method == "clone":
            return 0
        if method == "ppo":
            return self.ppo.epochs * self.ppo.steps_per_epoch
        return (self.rri.ppo.epochs + self.rri.value_warmup_epochs) * self.rri.ppo.steps_per_epoch


_RL_COMMON = dict(
    steps_per_epoch=1000,  # T: the paper's batch of 1000 steps
    num_envs=8,  # 8 cars in lockstep: 125 steps each per epoch
    minibatch_size=250,  # 4 minibatches per pass
    update_epochs=10,  # passes over the batch per epoch
    gamma=0.99,  # horizon of ~100 steps (10 s)
    gae_lambda=0.95,
    clip_eps=0.2,
    anneal_lr=True,  # decay lr to 0: the last policy is the one evaluated
)

#: The notebook's comparison: 3 seeds, 23,000 learner steps per method, ~2 minutes on 2 cores.
QUICK = LanePreset(
    name="quick",
    seeds=(0, 1, 2),
    demos=NARROW_DEMOS,
    imitation=ImitationConfig(epochs=50, batch_size=64, lr=1e-3),
    ppo=PPOConfig(
        epochs=23,  # = RRI's 3 warm-up + 20 training epochs
        lr=1e-3,
        # running observation normalisation for PPO from scratch (RRI keeps the clone's raw
        # inputs: normalising them would change the function that was cloned)
        network=NetworkConfig(obs_norm=True, init_log_std=-0.5),  # sigma ~ 0.6: explore broadly
        **_RL_COMMON,
    ),
    rri=RRIConfig(
        ppo=PPOConfig(
            epochs=20,  # K after the warm-up
            lr=1e-3,  # with anneal_lr; 3e-4 moved the clone less and was less consistent over seeds
            **_RL_COMMON,
        ),
        value_warmup_epochs=3,  # train V on the clone's rollouts before the policy moves
        init_log_std=-1.5,  # sigma ~ 0.22: the fitted sigma (~0.005 on steer) would not explore
    ),
    freeze=("body.net.0", "body.net.2"),  # the first two hidden layers (of 3, + head): RL only
    # changes the last hidden layer, the mean head and log sigma
)
#: A larger run for the record: 5 seeds, 43,000 steps per method, ~6 minutes on 2 shared cores.
STANDARD = dataclasses.replace(
    QUICK,
    name="standard",
    seeds=(0, 1, 2, 3, 4),
    ppo=dataclasses.replace(QUICK.ppo, epochs=43),
    rri=dataclasses.replace(QUICK.rri, ppo=dataclasses.replace(QUICK.rri.ppo, epochs=40)),
)
PRESETS = {"quick": QUICK, "standard": STANDARD}


# --------------------------------------------------------------------------- comparison
@dataclass
class LaneComparison:
    """What ``compare_methods`` measured.

    Attributes:
        preset: the settings.
        methods: the methods run, in order.
        evaluations: method -> one ``LaneEvaluation`` per seed.
        histories: method -> one training history (list of per-epoch dicts) per seed (RL only).
        policies: method -> one final policy per seed.
        expert: the ``LaneExpert``'s evaluation on each seed's episodes (its route completion is 1
            by construction: its routes are the yardstick).
        wall_time: method -> seconds, all seeds together.
    """

    preset: LanePreset
    methods: tuple
    evaluations: Dict[str, List[LaneEvaluation]]
    histories: Dict[str, list]
    policies: Dict[str, list]
    expert: List[LaneEvaluation]
    wall_time: Dict[str, float] = field(default_factory=dict)

    def values(self, method: str, metric: str) -> np.ndarray:
        """(n_seeds,) one metric of one method, one value per seed (the expert too: on each seed's starts)."""
        evaluations = self.expert if method == "expert" else self.evaluations[method]
        return np.asarray([ev.metric(metric) for ev in evaluations])

    def summary(self, method: str, metric: str) -> tuple:
        """(mean, half-width of the t-based 95% CI) of ``metric`` over seeds (NaN seeds left out:
        |offset| where no episode moved)."""
        values = self.values(method, metric)
        values = values[np.isfinite(values)]
        return mean_ci(values) if values.size else (float("nan"), float("nan"))

    def interval(self, method: str, metric: str) -> tuple:
        """(mean, low, high): the 95% interval over seeds, clipped to [0, 1] for a rate (``stats.rate_ci``)."""
        mean, half = self.summary(method, metric)
        if metric in RATES:
            return rate_ci(self.values(method, metric))
        return mean, mean - half, mean + half

    def table(self) -> list:
        """One row per method: ``{"method", "env_steps", metric: (mean, half-width), ...}``."""
        rows = []
        for method in ("expert", *self.methods):
            rows.append({
                "method": method,
                "env_steps": 0 if method == "expert" else self.preset.env_steps(method),
                **{m: self.summary(method, m) for m in TABLE_METRICS},
            })
        return rows

    def format_table(self) -> str:
        """The table as text: mean and 95% interval over seeds; rates as ``0.42 [0.00, 0.95]`` (the interval
        clipped to [0, 1]), the others as mean ± half-width; |offset| over the moving episodes only."""
        widths = {m: 18 if m in RATES else 14 for m in TABLE_METRICS}
        head = f"{'method':<22}{'env steps':>10}  " + "".join(f"{HEADINGS[m]:<{widths[m]}}" for m in TABLE_METRICS)
        lines = [f"{self.preset.name} preset, {len(self.preset.seeds)} seeds, mean and 95% interval over seeds "
                 f"(route completion: of the expert's route from the same start)", head, "-" * len(head)]
        for row in self.table():
            method, cells = row["method"], []
            for m in TABLE_METRICS:
                if m in RATES:
                    cells.append(format_rate(*self.interval(method, m)))
                else:
                    cells.append(format_ci(*row[m], digits=1 if m == "mean_distance" else 2))
            lines.append(f"{METHOD_LABELS[method]:<22}{row['env_steps']:>10}  "
                         + "".join(f"{c:<{widths[m]}}" for c, m in zip(cells, TABLE_METRICS)))
        return "\n".join(lines)

    def best(self, metric: str = "route_completion") -> str:
        """The method with the highest mean ``metric``."""
        return max(self.methods, key=lambda m: self.summary(m, metric)[0])

    def separated(self, a: str, b: str, metric: str) -> bool:
        """True when the 95% intervals of methods ``a`` and ``b`` do not overlap."""
        return intervals_separate(self.summary(a, metric), self.summary(b, metric))

    def curves(self, method: str, key: str = "episode_return") -> tuple:
        """Learning curve of an RL method: (env_steps (K,), values (n_seeds, K)).

        ``key="episode_return"`` is divided by the horizon (200): the training episodes' return
        per step of the horizon, the training-time twin of ``reward_per_step`` (NaN in an epoch
        where no episode finished). RRI's rows include its value warm-up (its env steps count).
        """
        histories = self.histories.get(method)
        if not histories:
            raise ValueError(f"no training history for {method!r}; RL methods run: {sorted(self.histories)}")
        steps = np.asarray([row["env_steps"] for row in histories[0]])
        values = np.asarray([[row[key] for row in h] for h in histories], dtype=np.float64)
        if key == "episode_return":
            values = values / CAR_WORLD_MAX_STEPS
        return steps, values


def compare_methods(
    preset: LanePreset = QUICK,
    methods: Sequence[str] = METHODS,
    quiet: bool = False,
) -> LaneComparison:
    """Cloning alone, PPO from scratch, RRI and RRI with frozen layers, once per seed.

    Per seed ``s``: collect ``preset.demos`` (seed s), clone them (Algorithm 1, seed s), run
    PPO from scratch and RRI from the clone on the lane task (seed s), and evaluate every
    final policy, and the expert, on seed s's evaluation starts (``driving.evaluation_starts``:
    the same for every method of a seed, others for another seed). A progress bar counts the
    runs unless ``quiet``.
    """
    methods = tuple(methods)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ValueError(f"methods must be a non-empty subset of {METHODS}; got {methods}")
    needs_clone = any(m in ("clone", "rri", "rri_frozen") for m in methods)
    evaluations = {m: [] for m in methods}
    histories = {m: [] for m in methods if m != "clone"}
    policies = {m: [] for m in methods}
    wall = {m: 0.0 for m in methods}
    env_kwargs = preset.train_env_kwargs
    expert = []

    bar = tqdm(total=len(preset.seeds) * len(methods), desc="Comparing", disable=quiet, dynamic_ncols=True)
    for seed in preset.seeds:
        starts = evaluation_starts(seed, preset.eval_spawn_indices, preset.eval_repeats)
        evaluate = lambda c: evaluate_starts(c, *starts, preset.eval_max_steps)  # noqa: E731
        expert.append(evaluate(LaneExpert()))
        pi_il, clone_time = None, 0.0
        if needs_clone:
            start = time.perf_counter()
            pi_il = clone(preset.demos.collect(seed), dataclasses.replace(preset.imitation, seed=seed))
            clone_time = time.perf_counter() - start
        for method in methods:
            bar.set_postfix_str(f"seed {seed}, {method}")
            start = time.perf_counter()
            if method == "clone":
                policy, history = pi_il, None
            elif method == "ppo":
                res = ppo.train(CAR_WORLD_ID, dataclasses.replace(preset.ppo, seed=seed), env_kwargs=env_kwargs, quiet=True)
                policy, history = res.policy, res.history
            else:  # RRI: PPO from the clone's weights, all layers free or some frozen
                freeze = preset.freeze if method == "rri_frozen" else ()
                cfg = dataclasses.replace(preset.rri, ppo=dataclasses.replace(preset.rri.ppo, seed=seed), freeze=freeze)
                res = rri.train(CAR_WORLD_ID, pi_il, cfg, env_kwargs=env_kwargs, quiet=True)
                policy, history = res.policy, res.history
            evaluations[method].append(evaluate(policy))
            policies[method].append(policy)
            if history is not None:
                histories[method].append(history)
            wall[method] += time.perf_counter() - start + (clone_time if method == "clone" else 0.0)
            bar.update()
    bar.close()
    return LaneComparison(preset, methods, evaluations, histories, policies, expert, wall)
