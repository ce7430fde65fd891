"""CarWorld: a top-down car on a closed road, our stand-in for CARLA (paper Sec. 4.2).

The env composes small parts, each in its own module: the physics
(:class:`igrl_edu.envs.car_physics.Car`, pymunk), the map (:class:`igrl_edu.envs.road.Road`),
the observations (:mod:`igrl_edu.envs.observations`, cameras in :mod:`igrl_edu.envs.camera`),
the rewards (:mod:`igrl_edu.envs.rewards`) and the rendering (:mod:`igrl_edu.envs.render`).
CARLA is not available here: wherever results are compared with the paper's "Real CARLA"
figures, say that they come from this toy world.
"""
from __future__ import annotations

import math
import numbers

import gymnasium as gym

from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.camera import DashboardCameraConfig
from igrl_edu.envs.car_physics import Car, CarParams
from igrl_edu.envs.common import (
    check_and_clip_action,
    check_open,
    check_image_shape,
    check_state_dict,
    driving_action_space,
    rng_state,
    set_rng_state,
)
from igrl_edu.envs.observations import (
    CURVATURE_BOUND, IMAGE_SHAPE, OBSERVATION_MODES, SPEED_BOUND, CarState, make_observer,
)
from igrl_edu.envs.render import CarWorldRenderer
from igrl_edu.envs.rewards import lane_reward, paper_reward_with_terms
from igrl_edu.envs.road import TWO_PI, Road, default_road

REWARD_MODES = ("paper", "lane")
RENDER_MODES = ("human", "rgb_array")

#: Initial forward speed at reset is drawn uniformly from this range (m/s).
INITIAL_SPEED_RANGE = (0.0, 2.0)

__all__ = ["CarWorldEnv"]

#: Keys of :meth:`CarWorldEnv.get_state`'s dict (besides "env").
STATE_KEYS = ("car", "episode_steps", "distance", "road_index", "arc_length", "offset",
              "road_heading", "spawn_index", "reset_done", "np_random", "trail")


def progress(s_last: float, s: float, lap: float) -> float:
    """Metres driven along the road from arc length ``s_last`` to ``s`` on a lap of ``lap`` m,
    unwrapped across the start line (a step covers less than half a lap); negative backwards."""
    ds = s - s_last
    if ds > 0.5 * lap:
        ds -= lap
    elif ds < -0.5 * lap:
        ds += lap
    return ds


class CarWorldEnv(gym.Env):
    """
    ## Description

    A car drives on a closed road seen from above: a pymunk rigid body pushed by a throttle
    force along its heading, slowed by a brake, drag and rolling resistance, and held on its
    path by per-axle tyre friction that can saturate (the car can skid). The map
    (:func:`igrl_edu.envs.road.default_road`) is a 438 m lap, 7 m wide, with bends of radius
    15 to 40 m in both directions. It stands in for CARLA in the paper's "Real CARLA"
    experiment (Sec. 4.2, 5.2): the same action box, the paper's (vx, vy, yaw) state and the
    eq. (8) reward, plus a lane-keeping reward and richer observations for the lessons.

    One step is 0.1 s of driving (10 Hz policy), made of 5 physics steps of 0.02 s.
    World frame: x right, y up, yaw counter-clockwise from +x.

    ## Action Space

    An ndarray of shape (3,), ordered as eq. (8) indexes it. Finite values outside the box
    are clipped to it (a Gaussian policy's samples often leave it); the reward sees the
    clipped action. A wrong shape, NaN or inf raises ``ValueError``.

    | Num | Action   | Min  | Max | Unit                                                      |
    |-----|----------|------|-----|-----------------------------------------------------------|
    | 0   | steer    | -1.0 | 1.0 | fraction of full lock (0.5 rad wheel angle); +1 = right    |
    | 1   | brake    | 0.0  | 1.0 | fraction of the maximum brake force (10 kN)                |
    | 2   | throttle | 0.0  | 1.0 | fraction of the maximum drive force (6 kN)                 |

    ## Observation Space

    Chosen with ``observation=``; all are float32.

    **observation="state"**: the paper's state (Sec. 4.2).

    | Num | Observation | Min   | Max  | Unit                                  |
    |-----|-------------|-------|------|---------------------------------------|
    | 0   | vx          | -50.0 | 50.0 | m/s, world-frame velocity along x     |
    | 1   | vy          | -50.0 | 50.0 | m/s, world-frame velocity along y     |
    | 2   | yaw         | -pi   | pi   | rad, heading, counter-clockwise from x |

    **observation="lane"**: what a lane-keeping policy needs (names in ``LANE_OBS_NAMES``).

    | Num | Observation      | Min   | Max  | Unit                                        |
    |-----|------------------|-------|------|---------------------------------------------|
    | 0   | offset           | -50.0 | 50.0 | m, from the centreline, + = left (clipped)  |
    | 1   | heading_error    | -pi   | pi   | rad, yaw minus road heading                 |
    | 2   | speed            | 0.0   | 50.0 | m/s                                         |
    | 3   | lateral_velocity | -50.0 | 50.0 | m/s, body frame, + = left                   |
    | 4   | yaw_rate         | -50.0 | 50.0 | rad/s, + = counter-clockwise (clipped)      |
    | 5   | curvature_5m     | -1.0  | 1.0  | 1/m, road curvature 5 m ahead, + = left bend |
    | 6   | curvature_10m    | -1.0  | 1.0  | 1/m, 10 m ahead                             |
    | 7   | curvature_20m    | -1.0  | 1.0  | 1/m, 20 m ahead                             |

    **observation="image"**: a bird's-eye view centred on the car and turned with it (the car,
    drawn red with a pale windscreen, points up), by default the shape of the paper's CARLA
    camera images: 50 m across whatever the width (0.25 m per pixel at 200 px), the car's
    centre 3/4 of the way down (22 m along the heading at 88 px, 16.5 m of it ahead). Smaller
    ``image_shape`` sample a box-filtered copy of the map, so thin lines do not flicker.

    | Shape        | Min | Max | Unit                                       |
    |--------------|-----|-----|--------------------------------------------|
    | (3, 88, 200) | 0.0 | 1.0 | RGB intensity, channels first (C, H, W)    |

    **observation="camera"**: a forward-looking dashboard camera fixed to the car, like the
    CARLA RGB sensor that the CIL network of refs. [4], [6] reads: the road surface, lane
    markings, road edges and grass in perspective up to the horizon, sky above. A pinhole
    camera 1.4 m above the road, 2.0 m ahead of the car's centre (above the front bumper, so
    the car itself is out of view), tilted 15 degrees down, with a horizontal field of view of
    100 degrees (square pixels). At 88 x 200 the horizon lies at row 21.5: rows 0 to 21 are sky
    (a gradient down to the haze colour), the bottom row sees the road 1.5 m ahead of the lens.
    The ground fades linearly into haze between 20 m and 40 m ahead (farther ground texture
    would only alias) and distant rows sample a box-filtered map. Parameters:
    :class:`igrl_edu.envs.camera.DashboardCameraConfig`; geometry:
    :class:`igrl_edu.envs.camera.DashboardCamera`.

    | Shape        | Min | Max | Unit                                       |
    |--------------|-----|-----|--------------------------------------------|
    | (3, 88, 200) | 0.0 | 1.0 | RGB intensity, channels first (C, H, W)    |

    ## Rewards

    Chosen with ``reward=``; ``info["reward_terms"]`` holds the named terms every step.

    - ``"paper"`` (default), eq. (8) with erratum 1 corrected, on the clipped action ``a``
      (state-agnostic, :func:`igrl_edu.envs.rewards.paper_reward_with_terms`):

          reward = 0.5 * [(1 - |steer|) + (1 - |brake|) - (0.25 - throttle)^2]

      in [-9/32, 1]; terms ``steer`` = 1 - |steer|, ``brake`` = 1 - |brake|,
      ``throttle`` = -(0.25 - throttle)^2.

    - ``"lane"``: keep to the centreline at ``target_speed``, each term in [0, 1]:

          centring = max(0, 1 - (offset / half_width)^2)
          speed    = max(0, 1 - ((speed - target_speed) / target_speed)^2)
          heading  = max(0, cos(heading_error))
          reward   = 0.5 * centring + 0.3 * speed + 0.2 * heading

      (:func:`igrl_edu.envs.rewards.lane_reward`, weights in ``LANE_REWARD_WEIGHTS``), so the
      reward lies in [0, 1]. Note that a car standing still on the centreline, facing along
      the road, still earns 0.5 + 0.2 = 0.7 per step: a local optimum that PPO from scratch
      can find (lesson 05 shows it).

    ## Starting State

    The car starts on the centreline at one of the road's 12 spawn points, facing along the
    road, moving forward at a speed uniform in [0, 2] m/s. The spawn point is uniform over the
    allowed ones (``spawn_points``), or ``reset(options={"spawn_index": k})`` picks one.

    ## Episode End

    - Truncation: 200 steps (20 s), from the registration (``max_episode_steps``).
    - Termination: only with ``reward="lane"``, when the car leaves the road
      (|offset| > half_width = 3.5 m). With the paper reward the car may drive anywhere.

    Every step's ``info`` has ``reward_terms``, ``offset`` (m), ``speed`` (m/s), ``on_road``
    (bool), ``distance`` (m, progress along the centreline since reset, negative backwards),
    ``position`` ((x, y), a tuple of floats, m, world frame) and ``yaw`` (rad, in [-pi, pi]).
    The reset ``info`` has the same keys but ``reward_terms``, plus ``spawn_index``. With a
    vector env in same-step autoreset mode, the last step's ``info`` of an episode (its final
    position, say) is in ``info["final_info"]``. ``gym.make_vec("igrl_edu/CarWorld-v0", N,
    vectorization_mode="vector_entry_point", ...)`` steps N cars together
    (:class:`~igrl_edu.envs.car_world_vector.CarWorldVectorEnv`), with the very numbers of N of
    these envs in gymnasium's ``SyncVectorEnv``.

    ``step()`` before ``reset()`` raises ``RuntimeError``.

    ## State snapshots

    ``state = env.unwrapped.get_state()`` returns plain Python values (dicts, lists, floats,
    ints, str, bool; no arrays), so it can be saved with ``json`` or ``torch.save`` and loaded
    with ``torch.load(..., weights_only=True)``. ``env.unwrapped.set_state(state)`` on an env
    made with the same arguments continues bit for bit as the original would have: the car's
    body, the episode counters and progress, the road position and the ``np_random``
    generator. The ``TimeLimit`` wrapper's step count is the wrapper's (``episode_steps`` here
    holds the same number).

    ## Arguments

    ```python
    import gymnasium as gym
    import igrl_edu
    env = gym.make("igrl_edu/CarWorld-v0", observation="lane", reward="lane")
    ```

    - ``observation``: ``"state"`` (default), ``"lane"``, ``"image"`` or ``"camera"``.
    - ``image_shape``: (3, height, width) of ``"image"`` and ``"camera"``, three positive
      integers (a JSON list is fine); default (3, 88, 200). Small images such as (3, 32, 64)
      suit a small CNN on a CPU. Refused for the other observations.
    - ``camera_config``: a :class:`igrl_edu.envs.camera.DashboardCameraConfig` for
      ``"camera"`` (default None: the geometry above).
    - ``reward``: ``"paper"`` (default) or ``"lane"``.
    - ``render_mode``: ``None``, ``"rgb_array"`` (a 300 x 300 north-up frame around the car,
      uint8) or ``"human"`` (a matplotlib window of the whole map).
    - ``spawn_points``: indices into ``road.spawn_points`` that reset samples from; ``None`` =
      all. A narrow set gives the "narrow demonstrations" of the lessons.
    - ``target_speed``: m/s, for the lane reward (default 8.0).
    - ``car_params``: a :class:`igrl_edu.envs.car_physics.CarParams` (default parameters if None).
    - ``road``: a :class:`igrl_edu.envs.road.Road` (the default map if None).

    Unknown option strings, bad spawn indices and bad values raise ``ValueError``.

    ## Version History

    * v0: initial version (igrl_edu 0.1.0). Added within v0, defaults unchanged: the
      ``"camera"`` observation, ``image_shape``, ``camera_config``, ``info["position"]`` and
      ``info["yaw"]``, ``get_state()`` / ``set_state()``, the native vector env.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(
        self,
        observation: str = "state",
        reward: str = "paper",
        render_mode: str | None = None,
        spawn_points=None,
        target_speed: float = 8.0,
        car_params: CarParams | None = None,
        road: Road | None = None,
        image_shape=None,
        camera_config: DashboardCameraConfig | None = None,
    ):
        if observation not in OBSERVATION_MODES:
            raise ValueError(f"observation must be one of {OBSERVATION_MODES}; got {observation!r}")
        if reward not in REWARD_MODES:
            raise ValueError(f"reward must be one of {REWARD_MODES}; got {reward!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be None or one of {RENDER_MODES}; got {render_mode!r}"
            )
        if (isinstance(target_speed, bool) or not isinstance(target_speed, numbers.Real)
                or not math.isfinite(target_speed) or target_speed <= 0):
            raise ValueError(f"target_speed must be a positive number (m/s); got {target_speed!r}")
        if car_params is not None and not isinstance(car_params, CarParams):
            raise ValueError(f"car_params must be a CarParams or None; got {car_params!r}")
        if road is not None and not isinstance(road, Road):
            raise ValueError(f"road must be a Road or None; got {road!r}")
        if image_shape is None:
            image_shape = IMAGE_SHAPE
        elif observation in ("image", "camera"):
            image_shape = check_image_shape(image_shape, channels=3)
        else:
            raise ValueError(f"image_shape is only for observation='image' or 'camera'; got "
                             f"observation={observation!r}")
        if camera_config is not None and (observation != "camera"
                                          or not isinstance(camera_config, DashboardCameraConfig)):
            raise ValueError(f"camera_config must be None or, for observation='camera', a "
                             f"DashboardCameraConfig; got {camera_config!r}")

        self.observation_mode = observation
        self.reward_mode = reward
        self._paper_reward = reward == "paper"
        self.render_mode = render_mode
        self.target_speed = float(target_speed)
        self.road = default_road() if road is None else road
        self.car = Car(car_params)
        params = self.car.params
        if params.top_speed >= SPEED_BOUND:
            raise ValueError(
                f"the car's top speed ({params.top_speed:.1f} m/s) must stay below the "
                f"observation bound SPEED_BOUND = {SPEED_BOUND} m/s"
            )
        if self.road.max_curvature > CURVATURE_BOUND:
            raise ValueError(f"road bends tighter than 1/CURVATURE_BOUND = {1 / CURVATURE_BOUND} m")
        self.metadata = {**self.metadata, "render_fps": round(1.0 / params.policy_dt)}
        self.spawn_choices = self.road.check_spawn_points(spawn_points)

        self.action_space = driving_action_space()
        observer = make_observer(observation, self.road, params, image_shape, camera_config)
        self.observation_space = observer.space
        self.observer = observer  # obs = observer(car_state); observer.many(car_states) for several cars
        self._observe = observer.__call__  # obs = self._observe(car_state), in reset and step
        self._renderer = CarWorldRenderer(self.road, self.car, self.metadata["render_fps"])

        self._lap = self.road.length
        self._half_width = self.road.half_width
        self.spawn_index = self.spawn_choices[0]
        self.road_index = self.road.spawn_indices[self.spawn_index]
        self._s = 0.0
        self.distance = 0.0
        self.episode_steps = 0
        self._offset = 0.0
        self._road_heading = 0.0
        self._reset_done = False
        self._closed = False  # close() was called: reset, step and render refuse

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        check_open(self, "reset", self._closed)
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = set(options) - {"spawn_index"}
        if unknown:
            raise ValueError(f"reset options may only contain 'spawn_index'; got {sorted(unknown)}")
        if "spawn_index" in options:
            k = self.road.check_spawn_index(options["spawn_index"], "options['spawn_index']")
        else:
            k = self.spawn_choices[int(self.np_random.integers(len(self.spawn_choices)))]
        speed = float(self.np_random.uniform(*INITIAL_SPEED_RANGE))
        x, y, yaw = self.road.spawn_points[k]
        self.car.reset(x, y, yaw, speed)
        self.spawn_index = k
        self.road_index = self.road.spawn_indices[k]
        self._s = self.road.s[self.road_index]
        self.episode_steps = 0
        car = self._locate()
        self.distance = 0.0
        self._reset_done = True
        self._renderer.trail = [(x, y)]
        info = self._info(car, abs(car.offset) <= self._half_width)
        info["spawn_index"] = k
        if self.render_mode == "human":
            self.render()
        return self._observe(car), info

    def step(self, action):
        if not self._reset_done:  # (close() clears it: one check on the hot path)
            check_open(self, "step", self._closed)
            raise RuntimeError("call reset() before step(): the episode has not started")
        steer, brake, throttle = a = check_and_clip_action(action)
        self.car.step(steer, brake, throttle)
        self.episode_steps += 1
        car = self._locate()
        on_road = abs(car.offset) <= self._half_width
        if self._paper_reward:
            reward, terms = paper_reward_with_terms(a)  # eq. (8) on the clipped action
            terminated = False
        else:
            reward, terms = lane_reward(car.offset, car.speed, car.heading_error,
                                        self._half_width, self.target_speed)
            terminated = not on_road
        info = self._info(car, on_road)
        info["reward_terms"] = terms
        if self.render_mode == "human":
            self._renderer.trail.append((car.x, car.y))
            self.render()
        return self._observe(car), reward, terminated, False, info  # reward: a float

    def _locate(self) -> CarState:
        """Read the body once, find the car on the road, add the progress since last time."""
        body = self.car.body
        x, y = body.position
        vx, vy = body.velocity
        k, s, offset, road_heading = self.road.project(x, y, hint=self.road_index)
        self.distance += progress(self._s, s, self._lap)
        self.road_index, self._s, self._offset, self._road_heading = k, s, offset, road_heading
        return CarState(x, y, body.angle, vx, vy, body.angular_velocity, math.hypot(vx, vy),
                        k, offset, road_heading)

    def _info(self, car: CarState, on_road: bool) -> dict:
        return {
            "offset": car.offset,
            "speed": car.speed,
            "on_road": on_road,
            "distance": self.distance,
            "position": (car.x, car.y),
            "yaw": math.remainder(car.yaw, TWO_PI),
        }

    # ------------------------------------------------------------------ snapshots
    def get_state(self) -> dict:
        """A snapshot of everything ``step`` and ``reset`` use, as plain Python values."""
        return {
            "env": CAR_WORLD_ID,
            "car": self.car.get_state(),
            "episode_steps": self.episode_steps,
            "distance": self.distance,  # m since reset
            "road_index": self.road_index,  # the hint of the next road.project
            "arc_length": self._s,  # m, where the car was on the lap at the last step
            "offset": self._offset,
            "road_heading": self._road_heading,
            "spawn_index": self.spawn_index,
            "reset_done": self._reset_done,
            "np_random": rng_state(self),
            "trail": [list(p) for p in self._renderer.trail],
        }

    def set_state(self, state: dict) -> None:
        """Continue exactly from a :meth:`get_state` snapshot of an env with the same arguments."""
        check_state_dict(state, CAR_WORLD_ID, STATE_KEYS)
        self.car.set_state(state["car"])
        self.episode_steps = int(state["episode_steps"])
        self.distance = float(state["distance"])
        self.road_index = int(state["road_index"])
        self._s = float(state["arc_length"])
        self._offset = float(state["offset"])
        self._road_heading = float(state["road_heading"])
        self.spawn_index = int(state["spawn_index"])
        self._reset_done = bool(state["reset_done"])
        set_rng_state(self, state["np_random"])
        self._renderer.trail = [tuple(p) for p in state["trail"]]

    # ------------------------------------------------------------------ rendering
    def render(self):
        check_open(self, "render", self._closed)
        if self.render_mode is None:
            gym.logger.warn(
                "render() was called without a render_mode; make the env with "
                'render_mode="rgb_array" or "human".'
            )
            return None
        if self.render_mode == "rgb_array":
            return self._renderer.frame()
        self._renderer.show()
        return None

    def close(self):
        self._renderer.close()
        self._closed, self._reset_done = True, False
