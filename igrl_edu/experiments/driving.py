"""Driving the lane task and scoring a driver: trajectories, and the metrics of the lessons.

Every drive goes through the package's one loop (``igrl_edu.algorithms.runner.Runner``): one
car per start (a spawn point and a reset seed), stepped together in the native vector car
world, recorded by an ``EpisodeRecorder``.

Metrics of an evaluation (deterministic actions, one episode per start), the primary one first:

- ``route_completion``: per episode, the metres driven along the route before the episode ended
  (by leaving the road or at the time limit) over the metres the scripted expert drives from the
  same start (same spawn point, reset seed and horizon), capped at 1: the CARLA leaderboard's
  route completion; the mean over episodes. A parked car completes ~0;
- ``success_rate``: share of episodes that complete at least ``SUCCESS_COMPLETION`` (0.9) of the
  route without leaving the road;
- ``on_road_rate``: share of episodes that stayed on the road for the whole horizon, however far
  they got (a parked car stays on the road: a secondary column, never the score);
- ``mean_distance``: metres driven along the centreline before the episode ended;
- ``reward_per_step``: the episode's lane return divided by the horizon, so the steps after
  leaving the road count as 0 (the per-step mean over driven steps would reward crashing
  early out of a bad stretch);
- ``mean_abs_offset``: mean |lateral offset| (m) over the steps driven, averaged over the
  *moving* episodes only (route completion >= ``MOVING_COMPLETION``): a car parked on the
  centreline would otherwise have the best offset of all. NaN where no episode moved.

The starts of a run's evaluation come from its seed (``evaluation_starts``): the same for every
method of one seed (a paired comparison), others for another seed.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable, Iterable, List, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np

from igrl_edu.algorithms.runner import EpisodeRecorder, ExpertActor, PolicyActor, Runner
from igrl_edu.envs import CAR_WORLD_MAX_STEPS
from igrl_edu.envs.experts import LaneExpert, lane_experts
from igrl_edu.envs.wrappers import VectorFrameInInfo
from igrl_edu.experiments.lane_task import ALL_SPAWNS, LANE_ENV_KWARGS, one_env_per_start, road_curvature_at
from igrl_edu.policies import GaussianPolicy
from igrl_edu.seeding import reset_seeds

#: The evaluation metrics, with their units, in table order (the primary one first).
METRICS = {"route_completion": "", "success_rate": "", "on_road_rate": "", "mean_distance": "m",
           "reward_per_step": "", "mean_abs_offset": "m"}
#: The metrics that are shares (0..1): their intervals over seeds are clipped to [0, 1].
RATES = ("route_completion", "success_rate", "on_road_rate")
#: An episode succeeds when it completes at least this share of the expert's route without leaving the road.
SUCCESS_COMPLETION = 0.9
#: |offset| is averaged over the episodes that completed at least this share of the route (they moved).
MOVING_COMPLETION = 0.5

#: Something that drives: a policy (its deterministic mean action), the scripted expert, or a
#: function ``(obs, env) -> action`` (``env``: the car as its single env's ``unwrapped`` shows it,
#: a ``CarView`` of the native vector env).
Controller = Union[GaussianPolicy, LaneExpert, Callable[[np.ndarray, gym.Env], np.ndarray]]

#: What a drive records of the env's info after every step.
RECORDED_INFO = ("position", "offset", "on_road", "distance", "speed")


def controller_actor(controller: Controller, num_envs: int):
    """(actor, observation normaliser) that drive ``num_envs`` cars with ``controller``."""
    if isinstance(controller, GaussianPolicy):
        return PolicyActor(controller, deterministic=True), controller.obs_norm
    if isinstance(controller, LaneExpert):
        return ExpertActor(lane_experts(num_envs, controller)), None
    if callable(controller):
        return ExpertActor(controller), None
    raise TypeError(f"a controller is a GaussianPolicy, a LaneExpert or a function (obs, env) -> action; got {type(controller).__name__}")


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
    def stayed_on_road(self) -> bool:
        """On the road for the whole horizon (however far it got: a parked car stays on the road)."""
        return not self.left_road and self.steps == self.horizon

    @property
    def final_distance(self) -> float:
        return float(self.distance[-1]) if self.steps else 0.0

    @property
    def reward_per_step(self) -> float:
        """Return / horizon: steps after leaving the road count as 0."""
        return float(self.rewards.sum()) / self.horizon

    @property
    def mean_abs_offset(self) -> float:
        """Mean |lateral offset| over the steps driven (m)."""
        return float(np.abs(self.offsets).mean()) if self.steps else float("nan")

    @property
    def end_curvature(self) -> float:
        """Curvature of the road (1/m, > 0 = left bend) where the episode ended."""
        return road_curvature_at(self.spawn_index, self.final_distance)


class BothSinks:
    """Two sinks fed the same steps (``drive_many``'s recorder and its caller's sink)."""

    def __init__(self, first, second):
        self.first, self.second = first, second

    def add(self, *step) -> None:
        self.first.add(*step)
        self.second.add(*step)


def drive_many(
    controller: Controller,
    spawn_indices: Sequence[int],
    seeds: Sequence[int],
    env_kwargs: Optional[dict] = None,
    max_steps: Optional[int] = None,
    record_frames: bool = False,
    wrapper=None,
    sink=None,
) -> List[Trajectory]:
    """Drive one episode per (spawn point, seed) pair, all cars side by side; one ``Trajectory`` each.

    Args:
        controller: see :func:`drive`.
        spawn_indices, seeds: equal-length sequences: car i starts at ``spawn_indices[i]`` with reset
            seed ``seeds[i]`` (the seed draws the initial speed in [0, 2] m/s).
        env_kwargs: ``gym.make`` keyword arguments; None = the lane task's.
        max_steps: the horizon; None = the registered 200 steps (20 s).
        record_frames: also keep the ``rgb_array`` frames (300 x 300 x 3 uint8 each).
        wrapper: a function put around the cars' vector env, as in training (e.g. one that
            stacks camera frames, ``VectorCameraFrames``); None = the plain env.
        sink: a second sink (``runner.Sink``) that sees every step of these very episodes (e.g.
            one that keeps the camera frames the policy saw); its ``start(reset_info)``, where
            it has one, is called after the reset.
    """
    spawn_indices, seeds = [int(k) for k in spawn_indices], [int(s) for s in seeds]
    if len(spawn_indices) != len(seeds) or not spawn_indices:
        raise ValueError(f"drive_many needs one seed per spawn index; got {len(spawn_indices)} and {len(seeds)}")
    horizon = CAR_WORLD_MAX_STEPS if max_steps is None else int(max_steps)
    kwargs = dict(env_kwargs) if env_kwargs is not None else None
    keys = RECORDED_INFO
    if record_frames:
        kwargs = {**(kwargs if kwargs is not None else LANE_ENV_KWARGS), "render_mode": "rgb_array"}
        keys = keys + ("frame",)
    wrap = wrapper
    if record_frames:
        wrap = VectorFrameInInfo if wrapper is None else (lambda venv: VectorFrameInInfo(wrapper(venv)))
    venv = one_env_per_start(spawn_indices, kwargs, horizon, wrapper=wrap)
    actor, obs_norm = controller_actor(controller, len(spawn_indices))
    was_training = isinstance(controller, GaussianPolicy) and controller.training
    if isinstance(controller, GaussianPolicy):
        controller.eval()
        device = controller.device
    else:
        device = "cpu"
    try:
        runner = Runner(venv, obs_norm, device)
        runner.reset(seed=seeds)
        recorder = EpisodeRecorder(len(spawn_indices), keys, runner.reset_info)
        if sink is not None and hasattr(sink, "start"):
            sink.start(runner.reset_info)
        runner.run(actor, recorder if sink is None else BothSinks(recorder, sink), episodes_per_env=1,
                   max_steps=horizon + 1)
    finally:
        venv.close()
        if was_training:
            controller.train()
    trajectories = []
    for ep in sorted(recorder.episodes, key=lambda e: e.env_index):
        i, info = ep.env_index, ep.info
        trajectories.append(Trajectory(
            xy=np.asarray([ep.start["position"], *info["position"]], dtype=np.float64),
            offsets=info["offset"].astype(np.float64),
            rewards=ep.rewards,
            on_road=info["on_road"].astype(bool),
            distance=info["distance"].astype(np.float64),
            speeds=info["speed"].astype(np.float64),
            actions=ep.actions,
            left_road=ep.terminated,
            spawn_index=spawn_indices[i],
            seed=seeds[i],
            horizon=horizon,
            frames=[ep.start["frame"], *info["frame"]] if record_frames else None,
        ))
    return trajectories


def drive(
    env_kwargs: Optional[dict],
    controller: Controller,
    spawn_index: int = 0,
    seed: int = 0,
    max_steps: Optional[int] = None,
    record_frames: bool = False,
    wrapper=None,
) -> Trajectory:
    """Drive one episode of the lane task with ``controller`` from spawn point ``spawn_index``.

    Args:
        env_kwargs: ``gym.make`` keyword arguments; None = the lane task's (``LANE_ENV_KWARGS``).
        controller: a ``GaussianPolicy`` (driven by its mean action), a ``LaneExpert`` or a
            function ``(obs, env) -> action`` (``env``: the car's ``CarView``).
        spawn_index: the start (0..11).
        seed: the reset seed (it draws the initial speed in [0, 2] m/s).
        max_steps: the horizon; None = the registered 200 steps (20 s). Longer horizons test
            whether a driver keeps going beyond what the demonstrations covered.
        record_frames: also keep the ``rgb_array`` frames (300 x 300 x 3 uint8 each).
        wrapper: a function put around the vector env (see :func:`drive_many`).
    """
    return drive_many(controller, [spawn_index], [seed], env_kwargs, max_steps, record_frames, wrapper)[0]


# --------------------------------------------------------------------------- route completion
def route_completion(distance, route) -> np.ndarray:
    """min(1, distance / route) per episode, a negative distance (driven backwards) counted as 0.

    >>> route_completion([0.0, 80.0, 200.0, -3.0], [160.0, 160.0, 160.0, 160.0]).tolist()
    [0.0, 0.5, 1.0, 0.0]
    """
    distance, route = np.asarray(distance, dtype=np.float64), np.asarray(route, dtype=np.float64)
    return np.clip(distance / np.maximum(route, 1e-9), 0.0, 1.0)


def expert_routes(spawn_indices: Sequence[int], seeds: Sequence[int], max_steps: Optional[int] = None,
                  env_kwargs: Optional[dict] = None) -> np.ndarray:
    """(E,) metres the scripted ``LaneExpert`` drives along the road from each start in ``max_steps`` steps.

    The denominators of ``route_completion``: the route of start i is where the expert gets from
    spawn point ``spawn_indices[i]`` with reset seed ``seeds[i]`` (the initial speed) within the
    horizon. The expert reads the car's state, so it drives on lane observations whatever the
    policy reads (``env_kwargs``' observation and image settings are left out: they change what
    is seen, not how the car moves). Cached: each set of starts is driven once per process.
    """
    kwargs = {k: v for k, v in (LANE_ENV_KWARGS if env_kwargs is None else env_kwargs).items()
              if k not in ("observation", "image_shape", "camera_config", "render_mode")}
    horizon = CAR_WORLD_MAX_STEPS if max_steps is None else int(max_steps)
    key = tuple(sorted((k, repr(v)) for k, v in kwargs.items()))
    return _expert_routes(tuple(int(k) for k in spawn_indices), tuple(int(s) for s in seeds), horizon, key,
                          _Unhashed(kwargs))


class _Unhashed:
    """Carries the env kwargs past ``lru_cache`` (their ``repr`` is the cache key)."""

    def __init__(self, value):
        self.value = value

    def __hash__(self):
        return 0

    def __eq__(self, other):
        return isinstance(other, _Unhashed)


@functools.lru_cache(maxsize=64)
def _expert_routes(spawns: tuple, seeds: tuple, horizon: int, key: tuple, kwargs: _Unhashed) -> np.ndarray:
    trajectories = drive_many(LaneExpert(), spawns, seeds, {**kwargs.value, "observation": "lane"}, horizon)
    routes = np.asarray([t.final_distance for t in trajectories], dtype=np.float64)
    routes.setflags(write=False)
    return routes


def evaluation_starts(seed: int, spawn_indices: Sequence[int] = ALL_SPAWNS, repeats: int = 1) -> Tuple[list, list]:
    """The evaluation episodes of the run ``seed``: (spawn indices, reset seeds), one entry per episode.

    ``repeats`` episodes from every spawn point (spawn points in order, repeat after repeat),
    each with its own reset seed from the seed's ``"evaluation"`` stream (``igrl_edu.seeding``):
    every method of one seed is scored on the same starts, and no two seeds share one.
    """
    if isinstance(repeats, bool) or not isinstance(repeats, (int, np.integer)) or repeats < 1:
        raise ValueError(f"repeats must be an integer >= 1; got {repeats!r}")
    spawns = [int(k) for _ in range(int(repeats)) for k in spawn_indices]
    if not spawns:
        raise ValueError("evaluation_starts needs at least one spawn index")
    return spawns, reset_seeds(seed, "evaluation", len(spawns))


# --------------------------------------------------------------------------- evaluation
@dataclass
class LaneEvaluation:
    """Scores of a driver over episodes (one per start, deterministic actions).

    Attributes:
        route_completion: mean over episodes of min(1, distance / the expert's from the same start).
        success_rate: share of episodes that completed >= ``SUCCESS_COMPLETION`` without leaving the road.
        on_road_rate: share of episodes on the road for the whole horizon (however far they got).
        mean_distance: mean metres driven along the road before the episode ended.
        reward_per_step: mean over episodes of return / horizon (0 after leaving the road).
        mean_abs_offset: mean |lateral offset| (m) while driving, over the moving episodes
            (completion >= ``MOVING_COMPLETION``); NaN if none moved.
        spawn_indices, seeds: (E,) the start and reset seed of each episode.
        completion, success, on_road, distance, route, returns, steps, abs_offset: (E,) per
            episode (``route``: the expert's metres from the same start).
        horizon: the time limit (steps).
    """

    route_completion: float
    success_rate: float
    on_road_rate: float
    mean_distance: float
    reward_per_step: float
    mean_abs_offset: float
    spawn_indices: np.ndarray
    seeds: np.ndarray
    completion: np.ndarray
    success: np.ndarray
    on_road: np.ndarray
    distance: np.ndarray
    route: np.ndarray
    returns: np.ndarray
    steps: np.ndarray
    abs_offset: np.ndarray
    horizon: int

    @classmethod
    def of(cls, trajectories: Sequence[Trajectory], routes) -> "LaneEvaluation":
        """The scores of a list of trajectories (one horizon) against the expert's ``routes`` (m, one per trajectory)."""
        if not trajectories:
            raise ValueError("no trajectories to score")
        routes = np.asarray(routes, dtype=np.float64)
        if routes.shape != (len(trajectories),):
            raise ValueError(f"one route length per trajectory is needed; got {routes.shape} for {len(trajectories)}")
        col = lambda f: np.asarray([f(t) for t in trajectories])  # noqa: E731
        return cls._summarise(
            col(lambda t: t.spawn_index), col(lambda t: t.seed), col(lambda t: t.stayed_on_road).astype(bool),
            col(lambda t: t.final_distance).astype(np.float64), routes, col(lambda t: float(t.rewards.sum())),
            col(lambda t: t.steps), col(lambda t: t.mean_abs_offset), trajectories[0].horizon,
        )

    @classmethod
    def _summarise(cls, spawns, seeds, on_road, distance, route, returns, steps, abs_offset, horizon) -> "LaneEvaluation":
        on_road = np.asarray(on_road, dtype=bool)
        completion = route_completion(distance, route)
        success = on_road & (completion >= SUCCESS_COMPLETION)
        moving = completion >= MOVING_COMPLETION
        abs_offset = np.asarray(abs_offset, dtype=np.float64)
        return cls(
            route_completion=float(np.mean(completion)), success_rate=float(np.mean(success)),
            on_road_rate=float(np.mean(on_road)), mean_distance=float(np.mean(distance)),
            reward_per_step=float(np.mean(returns) / horizon),
            mean_abs_offset=float(np.mean(abs_offset[moving])) if moving.any() else float("nan"),
            spawn_indices=np.asarray(spawns), seeds=np.asarray(seeds), completion=completion, success=success,
            on_road=on_road, distance=np.asarray(distance, dtype=np.float64),
            route=np.asarray(route, dtype=np.float64), returns=np.asarray(returns, dtype=np.float64),
            steps=np.asarray(steps), abs_offset=abs_offset, horizon=int(horizon),
        )

    def metric(self, name: str) -> float:
        if name not in METRICS:
            raise ValueError(f"unknown metric {name!r}; expected one of {tuple(METRICS)}")
        return float(getattr(self, name))

    def subset(self, spawn_indices: Iterable[int]) -> "LaneEvaluation":
        """The same scores over the episodes that started at ``spawn_indices`` only."""
        keep = np.isin(self.spawn_indices, list(spawn_indices))
        if not keep.any():
            raise ValueError(f"no episode started at {list(spawn_indices)}")
        return self._summarise(
            self.spawn_indices[keep], self.seeds[keep], self.on_road[keep], self.distance[keep], self.route[keep],
            self.returns[keep], self.steps[keep], self.abs_offset[keep], self.horizon,
        )

    def as_dict(self) -> dict:
        return {name: self.metric(name) for name in METRICS}


def evaluate_starts(
    controller: Controller,
    spawn_indices: Sequence[int],
    seeds: Sequence[int],
    max_steps: Optional[int] = None,
    env_kwargs: Optional[dict] = None,
    wrapper=None,
    sink=None,
) -> LaneEvaluation:
    """Drive one episode from each start (``spawn_indices[i]``, reset seed ``seeds[i]``); score them.

    The expert's routes from the same starts are driven too (``expert_routes``, cached), for the
    route completion. ``controller`` as in :func:`drive`; ``wrapper`` and ``sink`` as in
    :func:`drive_many`.
    """
    trajectories = drive_many(controller, spawn_indices, seeds, env_kwargs, max_steps, wrapper=wrapper, sink=sink)
    return LaneEvaluation.of(trajectories, expert_routes(spawn_indices, seeds, max_steps, env_kwargs))


def evaluate_lane_policy(
    controller: Controller,
    spawn_indices: Sequence[int] = ALL_SPAWNS,
    seeds: Sequence[int] = (0,),
    max_steps: Optional[int] = None,
    env_kwargs: Optional[dict] = None,
    wrapper=None,
) -> LaneEvaluation:
    """Drive one episode from every spawn point in ``spawn_indices`` for every reset seed in ``seeds``; score them.

    ``controller`` as in :func:`drive` (a policy drives its deterministic mean action);
    ``wrapper`` as in :func:`drive_many`. An experiment over several seeds takes its starts
    from ``evaluation_starts(seed)`` and scores them with :func:`evaluate_starts`.
    """
    pairs = [(int(k), int(s)) for s in seeds for k in spawn_indices]
    if not pairs:
        raise ValueError("evaluate_lane_policy needs at least one spawn index and one seed")
    return evaluate_starts(controller, [k for k, _ in pairs], [s for _, s in pairs], max_steps, env_kwargs, wrapper)
