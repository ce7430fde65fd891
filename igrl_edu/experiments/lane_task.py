"""The lane task of the car world: its settings, where the road goes, and the expert's demonstrations.

The task: ``igrl_edu/CarWorld-v0`` with the lane reward (stay near the centreline, at the target
speed, heading along the road; leaving the road ends the episode). The learner reads the lane
observation (offset, heading error, speed, curvature ahead, ...) or, in the from-pixels study,
camera frames; the scripted ``LaneExpert`` reads the car's privileged state.

"narrow" demonstrations: few expert episodes from one spawn point, no noise; "wide": every
spawn point with DART-style execution noise (the clean action is the label, a noisy one is
driven), which shows the clone how to come back from small mistakes.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv

from igrl_edu.algorithms import imitation
from igrl_edu.algorithms.imitation import Demonstrations, ImitationConfig
from igrl_edu.envs import CAR_WORLD_ID, CAR_WORLD_MAX_STEPS
from igrl_edu.envs.experts import LaneExpert, lane_experts
from igrl_edu.envs.road import default_road
from igrl_edu.policies import GaussianPolicy

#: Keyword arguments of ``gym.make`` for the lane task: lane observation, lane reward.
LANE_ENV_KWARGS = {"observation": "lane", "reward": "lane"}
#: Every spawn point of the default map (0..11).
ALL_SPAWNS = tuple(range(len(default_road().spawn_points)))


def lane_env_kwargs(spawn_points: Optional[Sequence[int]] = None, **extra) -> dict:
    """``gym.make`` keyword arguments of the lane task, starting from ``spawn_points`` (None = all)."""
    kwargs = dict(LANE_ENV_KWARGS)
    if spawn_points is not None:
        kwargs["spawn_points"] = tuple(int(k) for k in spawn_points)
    kwargs.update(extra)
    return kwargs


def one_env_per_start(starts: Sequence[int], env_kwargs: Optional[dict] = None, max_steps: Optional[int] = None,
                      wrapper=None) -> VectorEnv:
    """A vector env whose car i always starts at spawn point ``starts[i]`` (resets included).

    The native vector car world (``CarWorldVectorEnv``, one spawn point per car): the same
    numbers as N single envs made with ``spawn_points=(starts[i],)``, stepped together.

    Args:
        starts: a spawn index (0..11) per car.
        env_kwargs: ``gym.make`` keyword arguments (``LANE_ENV_KWARGS`` if None; its
            ``spawn_points`` is replaced).
        max_steps: the time limit (steps); None = the registered 200.
        wrapper: a function put around the vector env (``VectorEnv -> VectorEnv``), e.g.
            ``lambda venv: VectorCameraFrames(venv, 2)`` to stack camera frames.
    """
    if not starts:
        raise ValueError("one_env_per_start needs at least one spawn index")
    kwargs = dict(LANE_ENV_KWARGS if env_kwargs is None else env_kwargs)
    kwargs["spawn_points"] = [(int(k),) for k in starts]
    kwargs["max_episode_steps"] = CAR_WORLD_MAX_STEPS if max_steps is None else int(max_steps)
    venv = gym.make_vec(CAR_WORLD_ID, len(starts), vectorization_mode="vector_entry_point", **kwargs)
    return wrapper(venv) if wrapper is not None else venv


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
    env_kwargs: Optional[dict] = None,
    wrapper=None,
) -> Demonstrations:
    """(s, a) pairs of the scripted ``LaneExpert`` on the lane task.

    Episode ``i`` starts at ``spawn_points[i % len(spawn_points)]`` (so every listed spawn point
    is used in turn) with the reset seed ``seeding.reset_seeds(seed, "demonstrations", n)[i]``
    (its initial speed); the execution noise comes from the seed's ``"execution_noise"`` stream.
    No two seeds share an episode, and the first k episodes of a seed are the same for any
    ``n_episodes`` >= k (the data sets of one seed are nested). The episodes run side by side,
    one car each.

    Args:
        n_episodes: number of expert episodes; each gives ``steps_per_episode`` pairs.
        spawn_points: where the episodes start (indices 0..11 of the map's spawn points).
        seed: the run's seed (its streams, ``igrl_edu.seeding``).
        exec_noise_std: std of Gaussian noise added to the EXECUTED action only (DART-style);
            the label stays the expert's clean action. 0 = plain demonstrations.
        steps_per_episode: pairs per episode (an episode that leaves the road restarts at
            the same spawn point until the count is reached).
        expert: the driver's settings; ``LaneExpert()`` if None (each car gets its own copy).
        env_kwargs: ``gym.make`` keyword arguments (``LANE_ENV_KWARGS`` if None), e.g. camera
            observations for the from-pixels study; the expert reads the car's state either way.
        wrapper: a function put around the cars' vector env (e.g. one that stacks camera
            frames, ``VectorCameraFrames``); the demonstrations record what it returns.

    Returns:
        ``Demonstrations`` with ``n_episodes * steps_per_episode`` pairs, episode after episode.
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"n_episodes must be an integer >= 1; got {n_episodes!r}")
    spawn_points = tuple(int(k) for k in spawn_points)
    if not spawn_points:
        raise ValueError("spawn_points must name at least one spawn point")
    starts = [spawn_points[i % len(spawn_points)] for i in range(n_episodes)]
    venv = one_env_per_start(starts, env_kwargs, max_steps=steps_per_episode, wrapper=wrapper)
    try:
        demos = imitation.collect_demonstrations(
            venv, lane_experts(n_episodes, expert), n_episodes * steps_per_episode,
            seed=seed, exec_noise_std=exec_noise_std, num_envs=n_episodes,
        )
    finally:
        venv.close()
    demos.source.update(expert="LaneExpert", spawn_points=list(spawn_points), episodes=int(n_episodes),
                        seed=int(seed), steps_per_episode=int(steps_per_episode))
    return demos


def clone(demos: Demonstrations, config: ImitationConfig = ImitationConfig(), quiet: bool = True) -> GaussianPolicy:
    """Algorithm 1 on ``demos``: the cloned policy pi_IL (its std fitted to the residuals)."""
    return imitation.train(demos, config, quiet=quiet, desc="Cloning").policy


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

    @property
    def pairs(self) -> int:
        """Expert labels in the data set (200 per episode)."""
        return self.n_episodes * CAR_WORLD_MAX_STEPS

    def collect(self, seed: int = 0, env_kwargs: Optional[dict] = None, wrapper=None) -> Demonstrations:
        return expert_demonstrations(self.n_episodes, self.spawn_points, seed, self.exec_noise_std, env_kwargs=env_kwargs,
                                     wrapper=wrapper)


#: Two expert episodes from spawn point 0, no noise: a straight, the 40 m left bend and the next
#: straight. The data never shows the chicane's tight bends (one to the right) nor a recovery.
NARROW_DEMOS = DemoSpec(n_episodes=2, spawn_points=(0,), exec_noise_std=0.0)
#: Narrow, but with a little execution noise: the clone learns to recover, not the chicane.
NARROW_NOISY_DEMOS = DemoSpec(n_episodes=2, spawn_points=(0,), exec_noise_std=0.1)
#: One episode from every spawn point with DART noise (std 0.3 on each action component).
WIDE_DEMOS = DemoSpec(n_episodes=12, spawn_points=ALL_SPAWNS, exec_noise_std=0.3)
