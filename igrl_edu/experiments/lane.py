"""The lane-keeping experiments of the lessons: brittle cloning, and RRI (paper Sec. 3.2, 6.1).

The paper did not test the Reward-Reinforced Imitator (RRI: PPO started from the cloned
weights) because it expected cloning to solve Fake CARLA already (lessons 02 and 07 show that
it leaves a little to improve there). On the car world's lane task cloning is brittle, which
leaves RL much more to fix. This module holds the pieces that
notebooks 02 and 05 call, so that the lessons only choose settings and plot:

    demos  = expert_demonstrations(n_episodes, spawn_points, seed, exec_noise_std)  # LaneExpert
    pi_IL  = clone(demos, ImitationConfig(...))                                    # Algorithm 1
    traj   = drive(env_kwargs, pi_IL, spawn_index, seed)                            # one episode
    scores = evaluate_lane_policy(pi_IL, spawn_indices, seeds)                     # many episodes
    table  = compare_methods(QUICK).format_table()     # clone / PPO / RRI / RRI frozen, over seeds

Metrics of an evaluation (deterministic actions, one episode per spawn point and seed):

- ``success_rate``: share of episodes that stay on the road for the whole horizon;
- ``mean_distance``: metres driven along the centreline before the episode ended (by leaving
  the road or at the time limit); a car that stands still "succeeds" but scores ~0 here;
- ``reward_per_step``: the episode's lane return divided by the horizon, so the steps after
  leaving the road count as 0 (the per-step mean over driven steps would reward crashing
  early out of a bad stretch).

"narrow" demonstrations: few expert episodes from one spawn point, no noise; "wide": every
spawn point with DART-style execution noise (the clean action is the label, a noisy one is
driven), which shows the clone how to come back from small mistakes.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, Iterable, List, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from igrl_edu.algorithms import imitation, ppo, rri
from igrl_edu.algorithms.imitation import Demonstrations, ImitationConfig
from igrl_edu.algorithms.ppo import PPOConfig
from igrl_edu.algorithms.rri import RRIConfig
from igrl_edu.envs import CAR_WORLD_ID, CAR_WORLD_MAX_STEPS
from igrl_edu.envs.lane_expert import LaneExpert
from igrl_edu.envs.road import default_road
from igrl_edu.experiments.stats import format_ci, intervals_separate, mean_ci
from igrl_edu.policies import GaussianPolicy

#: Keyword arguments of ``gym.make`` for the lane task: lane observation, lane reward.
LANE_ENV_KWARGS = {"observation": "lane", "reward": "lane"}
#: Every spawn point of the default map (0..11).
ALL_SPAWNS = tuple(range(len(default_road().spawn_points)))
#: The methods that ``compare_methods`` can run, in table order.
METHODS = ("clone", "ppo", "rri", "rri_frozen")
METHOD_LABELS = {
    "expert": "expert (LaneExpert)",
    "clone": "cloning alone",
    "ppo": "PPO from scratch",
    "rri": "RRI",
    "rri_frozen": "RRI, frozen layers",
}
#: The evaluation metrics, with their units, in table order.
METRICS = {"success_rate": "", "mean_distance": "m", "reward_per_step": ""}

#: Something that drives: a policy (its deterministic mean action), the scripted expert, or a
#: function ``(obs, env_unwrapped) -> action``.
Controller = Union[GaussianPolicy, LaneExpert, Callable[[np.ndarray, gym.Env], np.ndarray]]


def lane_env_kwargs(spawn_points: Optional[Sequence[int]] = None, **extra) -> dict:
    """``gym.make`` keyword arguments of the lane task, starting from ``spawn_points`` (None = all)."""
    kwargs = dict(LANE_ENV_KWARGS)
    if spawn_points is not None:
        kwargs["spawn_points"] = tuple(int(k) for k in spawn_points)
    kwargs.update(extra)
    return kwargs


def as_controller(controller: Controller) -> Callable[[np.ndarray, gym.Env], np.ndarray]:
    """The ``(obs, env) -> action`` function of a policy, a ``LaneExpert`` or such a function."""
    if isinstance(controller, GaussianPolicy):
        controller.eval()
        return lambda obs, env: controller.act(obs, deterministic=True).env_action[0]
    if isinstance(controller, LaneExpert):
        return lambda obs, env: controller.act(env)
    if callable(controller):
        return controller
    raise TypeError(f"a controller is a GaussianPolicy, a LaneExpert or a function (obs, env) -> action; got {type(controller).__name__}")


def spawns_covered(spawn_points: Sequence[int], length: float) -> tuple:
    """Spawn points lying on the road driven from ``spawn_points`` over the next ``length`` metres.

    With the demonstrations' spawn points and the distance the expert covers in an episode,
    these are the starts whose stretch of road the data has seen; the rest are "unseen".
    """
    road = default_road()
    s = road.s[list(road.spawn_indices)]  # arc length of each spawn point, m
    covered = set()
    for k in spawn_points:
        ahead = (s - s[int(k)]) % road.length  # metres from spawn k to each spawn point, forwards
        covered.update(int(j) for j in np.flatnonzero(ahead <= length))
    return tuple(sorted(covered))


def road_curvature_at(spawn_index: int, distance: float) -> float:
    """Road curvature (1/m, > 0 on a left bend) ``distance`` metres along the road from a spawn point."""
    road = default_road()
    s = road.s[road.spawn_indices[int(spawn_index)]] + distance
    return float(road.curvature[int(round(s / road.spacing)) % road.n_points])


# --------------------------------------------------------------------------- demonstrations
def expert_demonstrations(
    n_episodes: int,
    spawn_points: Sequence[int] = (0,),
    seed: int = 0,
    exec_noise_std: float = 0.0,
    steps_per_episode: int = CAR_WORLD_MAX_STEPS,
    expert: Optional[LaneExpert] = None,
) -> Demonstrations:
    """(s, a) pairs of the scripted ``LaneExpert`` on the lane task.

    Episode ``i`` starts at ``spawn_points[i % len(spawn_points)]`` (so every listed spawn point
    is used in turn) and is seeded with ``seed + i`` (the initial speed; the execution noise).

    Args:
        n_episodes: number of expert episodes; each gives ``steps_per_episode`` pairs.
        spawn_points: where the episodes start (indices 0..11 of the map's spawn points).
        seed: base seed.
        exec_noise_std: std of Gaussian noise added to the EXECUTED action only (DART-style);
            the label stays the expert's clean action. 0 = plain demonstrations.
        steps_per_episode: pairs per episode (an episode that leaves the road restarts at
            the same spawn point until the count is reached).
        expert: the driver; a fresh ``LaneExpert()`` if None.

    Returns:
        ``Demonstrations`` with ``n_episodes * steps_per_episode`` pairs, lane observations
        (``LANE_OBS_NAMES``) and actions (steer, brake, throttle).
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1; got {n_episodes}")
    spawn_points = tuple(int(k) for k in spawn_points)
    if not spawn_points:
        raise ValueError("spawn_points must name at least one spawn point")
    expert = LaneExpert() if expert is None else expert
    env = gym.make(CAR_WORLD_ID, **lane_env_kwargs(spawn_points))
    parts = []
    for i in range(n_episodes):
        expert.reset()
        parts.append(imitation.collect_demonstrations(
            env, lambda obs, world: expert.act(world), steps_per_episode, seed=seed + i,
            exec_noise_std=exec_noise_std, reset_options={"spawn_index": spawn_points[i % len(spawn_points)]},
        ))
    env.close()
    return Demonstrations(
        torch.cat([p.obs for p in parts]), torch.cat([p.act for p in parts]),
        parts[0].observation_space, parts[0].action_space,
    )


def clone(demos: Demonstrations, config: ImitationConfig = ImitationConfig(), quiet: bool = True) -> GaussianPolicy:
    """Algorithm 1 on ``demos``: the cloned policy pi_IL (its std fitted to the residuals)."""
    return imitation.train(demos, config, quiet=quiet, desc="Cloning").policy


# --------------------------------------------------------------------------- driving
@dataclass
class Trajectory:
    """One episode on the lane task.

    Attributes:
        xy: (T + 1, 2) car positions in metres, world frame, the start included.
        offsets: (T,) signed distance from the centreline after each step, m (+ = left).
        rewards: (T,) lane rewards.
        on_road: (T,) bool, |offset| <= 3.5 m after each step.
        distance: (T,) progress along the centreline since the start, m.
        speeds: (T,) m/s.
        actions: (T, 3) actions sent to the env (steer, brake, throttle).
        left_road: True when the episode ended by leaving the road.
        spawn_index, seed, horizon: where it started, its reset seed, its time limit (steps).
        frames: ``render()`` frames (start included) when asked for, else None.
    """

    xy: np.ndarray
    offsets: np.ndarray
    rewards: np.ndarray
    on_road: np.ndarray
    distance: np.ndarray
    speeds: np.ndarray
    actions: np.ndarray
    left_road: bool
    spawn_index: int
    seed: int
    horizon: int
    frames: Optional[list] = None

    @property
    def steps(self) -> int:
        return len(self.rewards)

    @property
    def success(self) -> bool:
        """On the road for the whole horizon."""
        return not self.left_road and self.steps == self.horizon

    @property
    def final_distance(self) -> float:
        return float(self.distance[-1]) if self.steps else 0.0

    @property
    def reward_per_step(self) -> float:
        """Return / horizon: steps after leaving the road count as 0."""
        return float(self.rewards.sum()) / self.horizon

    @property
    def end_curvature(self) -> float:
        """Curvature of the road (1/m, > 0 = left bend) where the episode ended."""
        return road_curvature_at(self.spawn_index, self.final_distance)


def drive(
    env_kwargs: Optional[dict],
    controller: Controller,
    spawn_index: int = 0,
    seed: int = 0,
    max_steps: Optional[int] = None,
    record_frames: bool = False,
) -> Trajectory:
    """Drive one episode of the lane task with ``controller`` from spawn point ``spawn_index``.

    Args:
        env_kwargs: ``gym.make`` keyword arguments; None = ``LANE_ENV_KWARGS``.
        controller: a ``GaussianPolicy`` (driven by its mean action), a ``LaneExpert`` or a
            function ``(obs, env_unwrapped) -> action``.
        spawn_index: the start (0..11).
        seed: the reset seed (it draws the initial speed in [0, 2] m/s).
        max_steps: the horizon; None = the registered 200 steps (20 s). Longer horizons test
            whether a driver keeps going beyond what the demonstrations covered.
        record_frames: also keep the ``rgb_array`` frames (300 x 300 x 3 uint8 each).
    """
    kwargs = dict(LANE_ENV_KWARGS if env_kwargs is None else env_kwargs)
    horizon = CAR_WORLD_MAX_STEPS if max_steps is None else int(max_steps)
    if record_frames:
        kwargs["render_mode"] = "rgb_array"
    env = gym.make(CAR_WORLD_ID, max_episode_steps=horizon, **kwargs)
    act = as_controller(controller)
    obs, _ = env.reset(seed=seed, options={"spawn_index": spawn_index})
    world = env.unwrapped
    xy = [tuple(world.car.position)]
    frames = [env.render()] if record_frames else None
    rows = []  # (offset, reward, on_road, distance, speed)
    actions = []
    terminated = truncated = False
    with torch.no_grad():
        while not (terminated or truncated):
            action = np.asarray(act(obs, world), dtype=np.float32)
            obs, reward, terminated, truncated, info = env.step(action)
            xy.append(tuple(world.car.position))
            actions.append(np.clip(action, env.action_space.low, env.action_space.high))
            rows.append((info["offset"], reward, info["on_road"], info["distance"], info["speed"]))
            if record_frames:
                frames.append(env.render())
    env.close()
    cols = list(zip(*rows))
    return Trajectory(
        xy=np.asarray(xy, dtype=np.float64),
        offsets=np.asarray(cols[0], dtype=np.float64),
        rewards=np.asarray(cols[1], dtype=np.float64),
        on_road=np.asarray(cols[2], dtype=bool),
        distance=np.asarray(cols[3], dtype=np.float64),
        speeds=np.asarray(cols[4], dtype=np.float64),
        actions=np.asarray(actions, dtype=np.float32),
        left_road=bool(terminated),
        spawn_index=int(spawn_index),
        seed=int(seed),
        horizon=horizon,
        frames=frames,
    )


# --------------------------------------------------------------------------- evaluation
@dataclass
class LaneEvaluation:
    """Scores of a driver over episodes (one per spawn point and seed, deterministic actions).

    Attributes:
        success_rate: share of episodes on the road for the whole horizon.
        mean_distance: mean metres driven along the road before the episode ended.
        reward_per_step: mean over episodes of return / horizon (0 after leaving the road).
        spawn_indices, seeds: (E,) the start and reset seed of each episode.
        success, distance, returns, steps: (E,) per-episode values.
        horizon: the time limit (steps).
    """

    success_rate: float
    mean_distance: float
    reward_per_step: float
    spawn_indices: np.ndarray
    seeds: np.ndarray
    success: np.ndarray
    distance: np.ndarray
    returns: np.ndarray
    steps: np.ndarray
    horizon: int

    def metric(self, name: str) -> float:
        if name not in METRICS:
            raise ValueError(f"unknown metric {name!r}; expected one of {tuple(METRICS)}")
        return float(getattr(self, name))

    def subset(self, spawn_indices: Iterable[int]) -> "LaneEvaluation":
        """The same scores over the episodes that started at ``spawn_indices`` only."""
        keep = np.isin(self.spawn_indices, list(spawn_indices))
        if not keep.any():
            raise ValueError(f"no episode started at {list(spawn_indices)}")
        return _summarise(
            self.spawn_indices[keep], self.seeds[keep], self.success[keep], self.distance[keep],
            self.returns[keep], self.steps[keep], self.horizon,
        )

    def as_dict(self) -> dict:
        return {name: self.metric(name) for name in METRICS}


def _summarise(spawns, seeds, success, distance, returns, steps, horizon) -> LaneEvaluation:
    return LaneEvaluation(
        success_rate=float(np.mean(success)),
        mean_distance=float(np.mean(distance)),
        reward_per_step=float(np.mean(returns) / horizon),
        spawn_indices=np.asarray(spawns), seeds=np.asarray(seeds), success=np.asarray(success, dtype=bool),
        distance=np.asarray(distance, dtype=np.float64), returns=np.asarray(returns, dtype=np.float64),
        steps=np.asarray(steps), horizon=int(horizon),
    )


def evaluate_lane_policy(
    controller: Controller,
    spawn_indices: Sequence[int] = ALL_SPAWNS,
    seeds: Sequence[int] = (0,),
    max_steps: Optional[int] = None,
    env_kwargs: Optional[dict] = None,
) -> LaneEvaluation:
    """Drive one episode from every spawn point in ``spawn_indices`` for every seed; score them.

    ``controller`` as in :func:`drive` (a policy drives its deterministic mean action).
    """
    spawns, seed_col, success, distance, returns, steps = [], [], [], [], [], []
    horizon = CAR_WORLD_MAX_STEPS if max_steps is None else int(max_steps)
    for seed in seeds:
        for k in spawn_indices:
            traj = drive(env_kwargs, controller, int(k), int(seed), horizon)
            spawns.append(int(k))
            seed_col.append(int(seed))
            success.append(traj.success)
            distance.append(traj.final_distance)
            returns.append(float(traj.rewards.sum()))
            steps.append(traj.steps)
    if not spawns:
        raise ValueError("evaluate_lane_policy needs at least one spawn index and one seed")
    return _summarise(spawns, seed_col, success, distance, returns, steps, horizon)


# --------------------------------------------------------------------------- presets
@dataclass(frozen=True)
class DemoSpec:
    """Which expert demonstrations to clone (arguments of ``expert_demonstrations``)."""

    n_episodes: int  # expert episodes of 200 steps (20 s) each
    spawn_points: tuple  # where they start, used in turn
    exec_noise_std: float = 0.0  # DART noise on the executed action (labels stay clean)

    def __post_init__(self):
        object.__setattr__(self, "spawn_points", tuple(int(k) for k in self.spawn_points))
        if self.n_episodes < 1 or not self.spawn_points or self.exec_noise_std < 0:
            raise ValueError(f"DemoSpec needs n_episodes >= 1, a spawn point and exec_noise_std >= 0; got {self}")

    def collect(self, seed: int = 0) -> Demonstrations:
        return expert_demonstrations(self.n_episodes, self.spawn_points, seed, self.exec_noise_std)


#: Two expert episodes from spawn point 0, no noise: a straight, the 40 m left bend and the next
#: straight. The data never shows the chicane's tight bends (one to the right) nor a recovery.
NARROW_DEMOS = DemoSpec(n_episodes=2, spawn_points=(0,), exec_noise_std=0.0)
#: Narrow, but with a little execution noise: the clone learns to recover, not the chicane.
NARROW_NOISY_DEMOS = DemoSpec(n_episodes=2, spawn_points=(0,), exec_noise_std=0.1)
#: One episode from every spawn point with DART noise (std 0.3 on each action component).
WIDE_DEMOS = DemoSpec(n_episodes=12, spawn_points=ALL_SPAWNS, exec_noise_std=0.3)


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
    eval_spawn_indices: tuple = ALL_SPAWNS  # one evaluation episode per spawn point ...
    eval_seeds: tuple = (0,)  # ... and per seed (the seed draws the initial speed)
    eval_max_steps: int = CAR_WORLD_MAX_STEPS  # evaluation horizon, steps of 0.1 s

    def __post_init__(self):
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        object.__setattr__(self, "freeze", tuple(self.freeze))
        if not self.seeds:
            raise ValueError("LanePreset.seeds must hold at least one seed")
        ppo_steps = self.ppo.epochs * self.ppo.steps_per_epoch
        rri_steps = (self.rri.epochs + self.rri.value_warmup_epochs) * self.rri.steps_per_epoch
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
        return (self.rri.epochs + self.rri.value_warmup_epochs) * self.rri.steps_per_epoch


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
        obs_norm=True,  # running normalisation helped PPO from scratch (RRI cannot use it:
        # it would change the clone's inputs)
        init_log_std=-0.5,  # sigma ~ 0.6: explore broadly
        **_RL_COMMON,
    ),
    rri=RRIConfig(
        epochs=20,  # K after the warm-up
        value_warmup_epochs=3,  # train V on the clone's rollouts before the policy moves
        lr=1e-3,  # with anneal_lr; 3e-4 moved the clone less and was less consistent over seeds
        init_log_std=-1.5,  # sigma ~ 0.22: the fitted sigma (~0.005 on steer) would not explore
        **_RL_COMMON,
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
    rri=dataclasses.replace(QUICK.rri, epochs=40),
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
        expert: the ``LaneExpert``'s evaluation on the same episodes.
        wall_time: method -> seconds, all seeds together.
    """

    preset: LanePreset
    methods: tuple
    evaluations: Dict[str, List[LaneEvaluation]]
    histories: Dict[str, list]
    policies: Dict[str, list]
    expert: LaneEvaluation
    wall_time: Dict[str, float] = field(default_factory=dict)

    def values(self, method: str, metric: str) -> np.ndarray:
        """(n_seeds,) one metric of one method, one value per seed."""
        if method == "expert":
            return np.asarray([self.expert.metric(metric)])
        return np.asarray([ev.metric(metric) for ev in self.evaluations[method]])

    def summary(self, method: str, metric: str) -> tuple:
        """(mean, half-width of the t-based 95% CI) of ``metric`` over seeds."""
        return mean_ci(self.values(method, metric))

    def table(self) -> list:
        """One row per method: ``{"method", "env_steps", metric: (mean, half-width), ...}``."""
        rows = [{"method": "expert", "env_steps": 0, **{m: (self.expert.metric(m), float("nan")) for m in METRICS}}]
        for method in self.methods:
            rows.append({
                "method": method,
                "env_steps": self.preset.env_steps(method),
                **{m: self.summary(method, m) for m in METRICS},
            })
        return rows

    def format_table(self, digits: int = 2) -> str:
        """The table as text: mean ± 95% CI over seeds (the expert is deterministic: no CI)."""
        head = f"{'method':<22}{'env steps':>10}  {'success rate':<16}{'distance (m)':<18}{'reward/step':<16}"
        lines = [f"{self.preset.name} preset, {len(self.preset.seeds)} seeds, mean ± 95% CI", head, "-" * len(head)]
        for row in self.table():
            cells = [format_ci(*row[m], digits=1 if m == "mean_distance" else digits) for m in METRICS]
            lines.append(f"{METHOD_LABELS[row['method']]:<22}{row['env_steps']:>10}  {cells[0]:<16}{cells[1]:<18}{cells[2]:<16}")
        return "\n".join(lines)

    def best(self, metric: str) -> str:
        """The method with the highest mean ``metric``."""
        return max(self.methods, key=lambda m: self.summary(m, metric)[0])

    def separated(self, a: str, b: str, metric: str) -> bool:
        """True when the 95% intervals of methods ``a`` and ``b`` do not overlap."""
        return intervals_separate(self.summary(a, metric), self.summary(b, metric))

    def curves(self, method: str, key: str = "episode_return") -> tuple:
        """Learning curve of an RL method: (env_steps (K,), values (n_seeds, K)).

        ``key="episode_return"`` is divided by the horizon (200): the training episodes' return
        per step of the horizon, the training-time twin of ``reward_per_step`` (NaN in an epoch
        where no episode finished). RRI's steps start after its value warm-up.
        """
        histories = self.histories.get(method)
        if not histories:
            raise ValueError(f"no training history for {method!r}; RL methods run: {sorted(self.histories)}")
        offset = self.preset.rri.value_warmup_epochs * self.preset.rri.steps_per_epoch if method.startswith("rri") else 0
        steps = np.asarray([row["env_steps"] for row in histories[0]]) + offset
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
    final policy on the same episodes (``evaluate_lane_policy``). A progress bar counts the
    runs unless ``quiet``.
    """
    methods = tuple(methods)
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise ValueError(f"methods must be a non-empty subset of {METHODS}; got {methods}")
    needs_clone = any(m in ("clone", "rri", "rri_frozen") for m in methods)
    evaluate = lambda c: evaluate_lane_policy(  # noqa: E731
        c, preset.eval_spawn_indices, preset.eval_seeds, preset.eval_max_steps)
    evaluations = {m: [] for m in methods}
    histories = {m: [] for m in methods if m != "clone"}
    policies = {m: [] for m in methods}
    wall = {m: 0.0 for m in methods}
    env_kwargs = preset.train_env_kwargs
    expert = evaluate(LaneExpert())

    bar = tqdm(total=len(preset.seeds) * len(methods), desc="Comparing", disable=quiet, dynamic_ncols=True)
    for seed in preset.seeds:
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
                cfg = dataclasses.replace(preset.rri, seed=seed, freeze=freeze)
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
