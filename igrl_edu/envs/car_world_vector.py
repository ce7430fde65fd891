"""CarWorld as a native vector env: N cars stepped together, as N ``CarWorldEnv`` would be.

``gym.make_vec("igrl_edu/CarWorld-v0", num_envs=N, vectorization_mode="vector_entry_point")``
returns a :class:`CarWorldVectorEnv`. Everything it returns (observations, rewards,
terminations, truncations, infos, ``final_obs`` and ``final_info``) is what gymnasium's
``SyncVectorEnv(..., autoreset_mode=AutoresetMode.SAME_STEP)`` of N ``gym.make`` envs returns
for the same seeds and actions, bit for bit (``tests/envs/test_car_world_vector.py`` steps the
two side by side). What is shared is the work around each car's arithmetic:

- physics: the cars are bodies of one pymunk Space (:class:`~igrl_edu.envs.car_fleet.CarFleet`),
  read and written for all cars in one call per substep and stepped once;
- images: the bird's-eye and dashboard cameras of all cars are one lookup in the road raster;
- the rest (where each car is on the road, the state and lane vectors, the rewards) is the single
  env's own functions, car by car in plain floats, and one array per quantity; no wrappers, no
  per-env info dicts to merge.

Why plain floats there, not numpy across cars: at 8 cars numpy costs as much for these as the
single env's functions car after car (``benchmarks/README.md``), and it would need Python's
``math`` inside anyway to keep every number the single env's (numpy's cosines and powers may
round differently).
"""
from __future__ import annotations

import math
import numbers

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from igrl_edu.envs import CAR_WORLD_ID, CAR_WORLD_MAX_STEPS
from igrl_edu.envs.camera import DashboardCameraConfig
from igrl_edu.envs.car_fleet import CarFleet
from igrl_edu.envs.car_view import CarView
from igrl_edu.envs.car_physics import CarParams
from igrl_edu.envs.car_world import INITIAL_SPEED_RANGE, STATE_KEYS, CarWorldEnv, progress
from igrl_edu.envs.common import ACTION_HIGH, ACTION_LOW, check_open, check_state_dict, generator_from_state, generator_state
from igrl_edu.envs.observations import CarState
from igrl_edu.envs.render import CarWorldRenderer
from igrl_edu.envs.rewards import lane_reward, paper_reward_with_terms
from igrl_edu.envs.road import TWO_PI, Road
from igrl_edu.envs.vector_info import merge_infos, objects

_LOW = ACTION_LOW.astype(np.float64)
_HIGH = ACTION_HIGH.astype(np.float64)


class CarWorldVectorEnv(VectorEnv):
    """
    ## Description

    ``num_envs`` independent copies of :class:`~igrl_edu.envs.car_world.CarWorldEnv` (the car
    world of the paper's "Real CARLA" stand-in), stepped together: the same action box,
    observations, rewards, starting states, episode ends and info keys, documented there. The
    cars drive on the same map but never meet: each is a body of its own in one pymunk Space,
    without collision shapes.

    ## Action Space

    ``Box(low, high, (num_envs, 3), float32)``: one (steer, brake, throttle) per car, each row
    as the single env's action (clipped to the box; a wrong shape, NaN or inf raises
    ``ValueError`` naming the cars).

    ## Observation Space

    The single env's space, batched: ``(num_envs, *single_observation_space.shape)`` float32.

    ## Rewards

    A ``(num_envs,)`` float64 array of the single env's rewards (``reward="paper"``, eq. (8), or
    ``reward="lane"``).

    ## Starting State

    As the single env. ``reset(seed=s)`` seeds car ``i`` with ``s + i``, ``reset(seed=[s0, ...])``
    with one seed per car (gymnasium's convention): car ``i`` then draws its spawn points and
    initial speeds from the very stream a single env seeded ``s + i`` would. ``options`` are
    the single env's (``{"spawn_index": k}`` for every car, or a list of one index per car) and
    gymnasium's ``"reset_mask"`` (a bool array: reset only those cars).

    ## Episode End

    As the single env: truncation after ``max_episode_steps`` steps (200 as registered),
    termination only with ``reward="lane"`` when a car leaves the road. Autoreset is
    ``AutoresetMode.SAME_STEP``: a car whose episode ends is reset in the same ``step``, which
    returns its new first observation; the finished episode's last observation and info are in
    ``info["final_obs"]`` (an object array, ``None`` for the other cars) and
    ``info["final_info"]``. Every info key ``k`` comes with a bool mask ``info["_k"]`` of the cars
    it holds values for, exactly as gymnasium's ``SyncVectorEnv`` merges the single envs' infos.

    ## State snapshots

    ``get_state()`` returns a list with one snapshot per car, each a dict of plain Python values
    in the single env's format: a car's snapshot can be given to a ``CarWorldEnv`` made with the
    same arguments (``env.unwrapped.set_state``) and a ``CarWorldEnv``'s to a car
    (``set_state``, a list of one per car), and either continues bit for bit.

    ## Arguments

    ```python
    import gymnasium as gym
    import igrl_edu
    envs = gym.make_vec("igrl_edu/CarWorld-v0", num_envs=8, vectorization_mode="vector_entry_point",
                        observation="lane", reward="lane")
    ```

    - ``num_envs``: number of cars (>= 1).
    - ``max_episode_steps``: the time limit in steps (``gym.make_vec`` passes the registered 200).
    - ``render_mode``: ``None`` or ``"rgb_array"`` (``render()`` returns a tuple with one frame
      per car); the single env's ``"human"`` window is not offered for several cars.
    - ``spawn_points``: as for the single env (the same for every car), or one such sequence
      per car (``[(0,), (6,)]``: car 0 always starts at spawn point 0, car 1 at 6).
    - ``observation``, ``reward``, ``target_speed``, ``car_params``, ``road``, ``image_shape``,
      ``camera_config``: as for the single env, the same for every car and checked the same way.

    ## Each car as a single env

    ``cars`` holds one :class:`~igrl_edu.envs.car_view.CarView` per car: the attributes a
    ``CarWorldEnv``'s ``unwrapped`` offers to an expert (``car.position``, ``car.speed``,
    ``road_index``, ``episode_steps``, ...) and the car's snapshot, read from the fleet.

    ## Version History

    * v0: initial version, within ``igrl_edu/CarWorld-v0``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        observation: str = "state",
        reward: str = "paper",
        render_mode: str | None = None,
        spawn_points=None,
        target_speed: float = 8.0,
        car_params: CarParams | None = None,
        road: Road | None = None,
        image_shape=None,
        camera_config: DashboardCameraConfig | None = None,
        max_episode_steps: int = CAR_WORLD_MAX_STEPS,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1; got {num_envs!r}")
        if (isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, numbers.Integral)
                or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be an integer >= 1 (policy steps); got {max_episode_steps!r}")
        if render_mode == "human":
            raise ValueError("render_mode='human' (a window) is for one car; a vector env offers None or "
                             "'rgb_array' (render() returns one frame per car)")
        n = int(num_envs)
        per_car = _per_car(spawn_points)
        if per_car and len(spawn_points) != n:
            raise ValueError(f"spawn_points must be one set of spawn indices for every car, or one set per car "
                             f"({n}); got {len(spawn_points)} sets")
        # One single env checks every argument as gym.make's would, and lends its road, spaces,
        # observer and car parameters: the cars are its copies.
        single = CarWorldEnv(observation=observation, reward=reward, render_mode=render_mode,
                             spawn_points=None if per_car else spawn_points, target_speed=target_speed,
                             car_params=car_params, road=road, image_shape=image_shape, camera_config=camera_config)
        self.num_envs = n
        self.max_episode_steps = int(max_episode_steps)
        self.observation_mode, self.reward_mode = observation, reward
        self.render_mode = render_mode
        self.target_speed = single.target_speed
        self.road = single.road
        #: Per car, the spawn points its resets draw from (checked as the single env checks them).
        self.spawn_choices = ([single.road.check_spawn_points(p) for p in spawn_points] if per_car
                              else [single.spawn_choices] * n)
        self.metadata = {**self.metadata, "render_fps": single.metadata["render_fps"]}
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._observer = single.observer  # .many(cars): the observations of several cars
        self._renderer = CarWorldRenderer(self.road, single.car, self.metadata["render_fps"])

        self.fleet = CarFleet(n, single.car.params)
        self._lap = self.road.length
        self._half_width = self.road.half_width
        self._every = np.arange(n)
        # Per car, what the single env keeps under the same names (plain Python lists).
        self.spawn_index = [choices[0] for choices in self.spawn_choices]
        self.road_index = [self.road.spawn_indices[k] for k in self.spawn_index]
        self._s = [0.0] * n  # m, where each car was on the lap at its last step
        self.distance = [0.0] * n  # m since reset
        self._offset = [0.0] * n
        self._road_heading = [0.0] * n
        self._reset_done = [False] * n
        self._trails = [[] for _ in range(n)]
        self._generators = [None] * n  # each car's np_random, made at its first use
        self._seeds = [None] * n
        self.episode_steps = np.zeros(n, dtype=np.int64)
        self._obs = np.zeros(self.observation_space.shape, dtype=self.single_observation_space.dtype)
        self._final_poses = {}  # car -> (x, y, angle) where its episode ended at the last step
        #: One :class:`CarView` per car: each car as a single env shows it (for experts).
        self.cars = [CarView(self, i) for i in range(n)]

    # ------------------------------------------------------------------ randomness
    @property
    def np_randoms(self) -> list:
        """Each car's ``np_random`` generator (what a single env's ``np_random`` is)."""
        return [self._generator(i) for i in range(self.num_envs)]

    @property
    def np_random_seeds(self) -> list:
        """The seed each car's generator came from (``None`` before its first use)."""
        return list(self._seeds)

    def _generator(self, i: int) -> np.random.Generator:
        if self._generators[i] is None:  # as gym.Env.np_random: made on first use, seed from entropy
            self._generators[i], self._seeds[i] = seeding.np_random()
        return self._generators[i]

    # ------------------------------------------------------------------ API
    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every car (or those of ``options["reset_mask"]``): (obs, info), info with ``_`` masks."""
        check_open(self, "reset", self.closed)
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"If seeds are passed as a list the length must match num_envs={n} but got "
                                 f"length={len(seeds)}.")
        options = {} if options is None else dict(options)
        mask = self._reset_mask(options.pop("reset_mask", None))
        unknown = set(options) - {"spawn_index"}
        if unknown:
            raise ValueError(f"reset options may only contain 'spawn_index' and 'reset_mask'; got {sorted(unknown)}")
        spawn = [None] * n
        if "spawn_index" in options:
            k = options["spawn_index"]
            if isinstance(k, (list, tuple, np.ndarray)):
                if len(k) != n:
                    raise ValueError(f"options['spawn_index'] must be one index or a list of {n} (one per car); "
                                     f"got {len(k)}")
                spawn = [self.road.check_spawn_index(v, f"options['spawn_index'][{i}]") for i, v in enumerate(k)]
            else:
                spawn = [self.road.check_spawn_index(k, "options['spawn_index']")] * n
        cars = np.flatnonzero(mask)
        for i in cars.tolist():
            if seeds[i] is not None:
                self._generators[i], self._seeds[i] = seeding.np_random(seeds[i])
        obs, info = self._reset_cars(cars, [spawn[i] for i in cars.tolist()])
        self._obs[cars] = obs
        return self._obs.copy(), merge_infos(n, [(cars, info)])

    def _reset_mask(self, mask) -> np.ndarray:
        """Which cars to reset: all, or gymnasium's ``options["reset_mask"]`` (checked as it does)."""
        n = self.num_envs
        if mask is None:
            return np.ones(n, dtype=bool)
        if not isinstance(mask, np.ndarray):
            raise TypeError(f"`options['reset_mask']` must be a numpy array, got {type(mask)}")
        if mask.shape != (n,):
            raise ValueError(f"`options['reset_mask']` must have shape `({n},)`, got {mask.shape}")
        if mask.dtype != np.bool_:
            raise TypeError(f"`options['reset_mask']` must have `dtype=np.bool_`, got {mask.dtype}")
        if not mask.any():
            raise ValueError(f"`options['reset_mask']` must contain a boolean array with at least one True value, "
                             f"got reset_mask={mask}")
        return mask

    def step(self, actions):
        """One step of every car: (obs, rewards, terminations, truncations, info), SAME_STEP autoreset."""
        if not all(self._reset_done):  # (close() clears them: one check on the hot path)
            check_open(self, "step", self.closed)
            waiting = [i for i, done in enumerate(self._reset_done) if not done]
            raise RuntimeError(f"call reset() before step(): the episodes of cars {waiting} have not started")
        n, every = self.num_envs, self._every
        a = self._check_actions(actions)
        self.fleet.step(a)
        self.episode_steps += 1
        cars = self._locate(every)
        if self.reward_mode == "paper":  # eq. (8) on the clipped actions (tuples: the scalar path)
            scored = [paper_reward_with_terms(tuple(row)) for row in a.tolist()]
        else:
            hw, target = self._half_width, self.target_speed
            scored = [lane_reward(car.offset, car.speed, car.heading_error, hw, target) for car in cars]
        rewards = np.array([reward for reward, _ in scored])
        names = list(scored[0][1])
        terms = dict(zip(names, np.array([[t[name] for _, t in scored] for name in names])))
        info = self._info(every, cars)
        info["reward_terms"] = terms
        terminated = np.zeros(n, dtype=bool) if self.reward_mode == "paper" else ~info["on_road"]
        truncated = self.episode_steps >= self.max_episode_steps  # the registered TimeLimit
        obs = self._observer.many(cars)
        ended = terminated | truncated
        self._final_poses = {}
        if not ended.any():
            groups = [(every, info)]
        else:  # SAME_STEP autoreset: the finished episodes' last obs and info, then the new ones
            done, live = np.flatnonzero(ended), np.flatnonzero(~ended)
            self._final_poses = {i: (cars[i].x, cars[i].y, cars[i].yaw) for i in done.tolist()}
            finished = {"final_obs": objects([obs[i].copy() for i in done.tolist()]),
                        "final_info": _rows(info, done)}
            obs[done], reset_info = self._reset_cars(done, [None] * len(done))
            groups = [(live, _rows(info, live)), (done, finished), (done, reset_info)]
        self._obs = obs
        return obs.copy(), rewards, terminated, truncated, merge_infos(n, groups)

    def _check_actions(self, actions) -> np.ndarray:
        """(num_envs, 3) float64 actions clipped to the box; ``ValueError`` for a wrong shape, NaN or inf."""
        n = self.num_envs
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"actions must be {n} rows of 3 numbers (steer, brake, throttle); "
                             f"got {actions!r}") from err
        if a.shape != (n, 3):
            raise ValueError(f"actions must have shape ({n}, 3): one (steer, brake, throttle) per car; "
                             f"got shape {a.shape}")
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise ValueError(f"actions must be finite (no NaN or inf); got {a[bad].tolist()} for cars {bad.tolist()}")
        # Finite values outside the box: clipped, as the single env does (np.clip's arithmetic).
        return np.minimum(np.maximum(a, _LOW), _HIGH)

    # ------------------------------------------------------------------ the cars' bookkeeping
    def _reset_cars(self, cars: np.ndarray, spawn: list) -> tuple:
        """Start a new episode for each car of ``cars`` (at ``spawn[j]``, or a random spawn point).

        Returns:
            (obs, info): their first observations, and their reset infos as columns.
        """
        road = self.road
        for i, k in zip(cars.tolist(), spawn):
            rng = self._generator(i)
            if k is None:
                choices = self.spawn_choices[i]
                k = choices[int(rng.integers(len(choices)))]
            speed = float(rng.uniform(*INITIAL_SPEED_RANGE))
            x, y, yaw = road.spawn_points[k]
            self.fleet.reset(i, x, y, yaw, speed)
            self.spawn_index[i] = k
            self.road_index[i] = road.spawn_indices[k]
            self._s[i] = float(road.s[road.spawn_indices[k]])
            self.episode_steps[i] = 0
            self._trails[i] = [(x, y)]
        states = self._locate(cars)
        for i in cars.tolist():
            self.distance[i] = 0.0
            self._reset_done[i] = True
        info = self._info(cars, states)
        info["spawn_index"] = np.array([self.spawn_index[i] for i in cars.tolist()], dtype=np.int64)
        return self._observer.many(states), info

    def _locate(self, cars: np.ndarray) -> list:
        """Read the bodies, find each car of ``cars`` on the road, add its progress since last time.

        Returns:
            a :class:`CarState` per car, as the single env's ``_locate`` makes it.
        """
        rows = self.fleet.motion_rows()  # per car [angle, x, y, vx, vy, w]
        project, lap = self.road.project, self._lap
        states = []
        for i in cars.tolist():
            angle, x, y, vx, vy, w = rows[i]
            k, s, offset, road_heading = project(x, y, hint=self.road_index[i])
            self.distance[i] += progress(self._s[i], s, lap)
            self.road_index[i], self._s[i], self._offset[i], self._road_heading[i] = k, s, offset, road_heading
            states.append(CarState(x, y, angle, vx, vy, w, math.hypot(vx, vy), k, offset, road_heading))
        return states

    def _info(self, cars: np.ndarray, states: list) -> dict:
        """The single env's info of each car of ``cars`` (``states`` their CarStates), as columns."""
        offset, speed, distance, yaw = np.array([  # (4, len(cars)): one row per quantity
            [car.offset for car in states], [car.speed for car in states], [self.distance[i] for i in cars.tolist()],
            [math.remainder(car.yaw, TWO_PI) for car in states]]).reshape(4, len(states))
        return {"offset": offset, "speed": speed, "on_road": np.abs(offset) <= self._half_width,
                "distance": distance, "position": objects([(car.x, car.y) for car in states]), "yaw": yaw}

    # ------------------------------------------------------------------ snapshots
    def get_state(self) -> list:
        """One snapshot per car, each what ``CarWorldEnv.get_state()`` returns (plain Python values)."""
        return [self.car_state(i) for i in range(self.num_envs)]

    def set_state(self, states: list) -> None:
        """Continue exactly from :meth:`get_state` (or one ``CarWorldEnv.get_state()`` per car)."""
        n = self.num_envs
        if not isinstance(states, (list, tuple)) or len(states) != n:
            got = len(states) if isinstance(states, (list, tuple)) else type(states).__name__
            raise ValueError(f"states must be a list of {n} snapshots (one per car, from get_state()); got {got}")
        for state in states:
            check_state_dict(state, CAR_WORLD_ID, STATE_KEYS)
        for i, state in enumerate(states):
            self._restore(i, state)
        self._observe_restored(self._every)

    def car_state(self, i: int) -> dict:
        """Car ``i``'s snapshot, what ``CarWorldEnv.get_state()`` returns."""
        return {
            "env": CAR_WORLD_ID,
            "car": self.fleet.get_state(i),
            "episode_steps": int(self.episode_steps[i]),
            "distance": self.distance[i],  # m since reset
            "road_index": self.road_index[i],  # the hint of the next road.project
            "arc_length": self._s[i],  # m, where the car was on the lap at the last step
            "offset": self._offset[i],
            "road_heading": self._road_heading[i],
            "spawn_index": self.spawn_index[i],
            "reset_done": self._reset_done[i],
            "np_random": generator_state(self._generator(i), self._seeds[i]),
            "trail": [list(p) for p in self._trails[i]],
        }

    def set_car_state(self, i: int, state: dict) -> None:
        """Continue car ``i`` from :meth:`car_state` (or a ``CarWorldEnv.get_state()``); the others go on as they were."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.num_envs:
            raise ValueError(f"car must be an index in 0..{self.num_envs - 1}; got {i!r}")
        check_state_dict(state, CAR_WORLD_ID, STATE_KEYS)
        self._restore(int(i), state)
        self._observe_restored(np.array([int(i)]))

    def _restore(self, i: int, state: dict) -> None:
        self.fleet.set_state(i, state["car"])
        self.episode_steps[i] = int(state["episode_steps"])
        self.distance[i] = float(state["distance"])
        self.road_index[i] = int(state["road_index"])
        self._s[i] = float(state["arc_length"])
        self._offset[i] = float(state["offset"])
        self._road_heading[i] = float(state["road_heading"])
        self.spawn_index[i] = int(state["spawn_index"])
        self._reset_done[i] = bool(state["reset_done"])
        self._generators[i], self._seeds[i] = generator_from_state(state["np_random"])
        self._trails[i] = [tuple(p) for p in state["trail"]]

    def _observe_restored(self, cars: np.ndarray) -> None:
        """The observations of restored cars (a later reset with a mask returns them for the cars it
        leaves alone): what the last step returned, from the same numbers."""
        rows = self.fleet.motion_rows()
        self._obs[cars] = self._observer.many([
            CarState(x, y, angle, vx, vy, w, math.hypot(vx, vy), self.road_index[i], self._offset[i],
                     self._road_heading[i]) for i in cars.tolist() for angle, x, y, vx, vy, w in (rows[i],)])

    # ------------------------------------------------------------------ rendering
    def render(self):
        """A tuple of one ``rgb_array`` frame per car (None without a render mode, as gymnasium)."""
        check_open(self, "render", self.closed)
        if self.render_mode is None:
            return None
        frame = self._renderer.frame_at
        return tuple(frame(x, y, angle) for angle, x, y, *_ in self.fleet.motion_rows())

    def final_frames(self) -> dict:
        """The ``rgb_array`` frames of the cars whose episodes ended at the last step, as they were
        before their autoreset (what a single env's ``render()`` gave after that step): {car: frame}."""
        if self.render_mode is None:
            return {}
        frame = self._renderer.frame_at
        return {i: frame(x, y, angle) for i, (x, y, angle) in self._final_poses.items()}

    def close_extras(self, **kwargs) -> None:
        """What ``close()`` releases; afterwards reset, step and render refuse (``self.closed``)."""
        self._reset_done = [False] * self.num_envs
        self._renderer.close()


def _per_car(spawn_points) -> bool:
    """Whether ``spawn_points`` holds one set of spawn indices per car (a sequence of sequences)."""
    return (isinstance(spawn_points, (list, tuple)) and len(spawn_points) > 0
            and all(isinstance(p, (list, tuple, np.ndarray)) for p in spawn_points))


def _rows(columns: dict, rows: np.ndarray) -> dict:
    """The entries ``rows`` of every column (nested dicts too)."""
    return {key: _rows(value, rows) if isinstance(value, dict) else value[rows] for key, value in columns.items()}
