"""CarWorld: a top-down car on a closed road, our stand-in for CARLA (paper Sec. 4.2).

The physics is :class:`igrl_edu.envs.car_physics.Car` (pymunk), the map is
:class:`igrl_edu.envs.road.Road`. CARLA is not available here: wherever results are compared
with the paper's "Real CARLA" figures, say that they come from this toy world.
"""
from __future__ import annotations

import math
import numbers

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from igrl_edu.envs.car_physics import Car, CarParams
from igrl_edu.envs.common import check_and_clip_action, driving_action_space
from igrl_edu.envs.rewards import paper_reward_terms
from igrl_edu.envs.road import TWO_PI, Road, default_road, wrap_angle

OBSERVATION_MODES = ("state", "lane", "image")
REWARD_MODES = ("paper", "lane")
RENDER_MODES = ("human", "rgb_array")

#: Entries of the ``observation="lane"`` vector, in order (units in the class docstring).
LANE_OBS_NAMES = (
    "offset",
    "heading_error",
    "speed",
    "lateral_velocity",
    "yaw_rate",
    "curvature_5m",
    "curvature_10m",
    "curvature_20m",
)
#: Look-ahead distances (m) of the three curvature entries of the lane observation.
LANE_LOOKAHEAD = (5.0, 10.0, 20.0)
#: Weights of the lane reward's terms; they sum to 1 so the reward lies in [0, 1].
LANE_REWARD_WEIGHTS = {"centring": 0.5, "speed": 0.3, "heading": 0.2}

#: Loose physical bounds of the observation boxes (not normalisation constants).
SPEED_BOUND = 50.0  # m/s; the default car's top speed is about 28 m/s
YAW_RATE_BOUND = 50.0  # rad/s; lane observations are clipped to it
OFFSET_BOUND = 50.0  # m; lane observations clip the offset to it (the road is 3.5 m each side)
CURVATURE_BOUND = 1.0  # 1/m, a bend of radius 1 m

#: Image observation: (channels, height, width), as the paper's CARLA camera (footnote 3).
IMAGE_SHAPE = (3, 88, 200)
IMAGE_METRES_PER_PIXEL = 0.25  # 200 px = 50 m across, 88 px = 22 m along the heading
IMAGE_CAR_ROW = 66  # the car's centre sits on this row: 16.5 m visible ahead, 5.5 m behind
CAR_RGB = (200, 30, 30)
CAR_FRONT_RGB = (255, 220, 220)  # windscreen, so that heading can be read off a frame

#: ``render_mode="rgb_array"``: a north-up (height, width) frame centred on the car.
RENDER_SHAPE = (300, 300)

#: Initial forward speed at reset is drawn uniformly from this range (m/s).
INITIAL_SPEED_RANGE = (0.0, 2.0)


class TopDownCamera:
    """Nearest-neighbour views of a road raster, rotated and translated with numpy only.

    The pixel grid's offsets from the camera anchor are computed once; each frame only rotates
    them (two multiply-adds per pixel), clips to the raster and gathers raster pixels.

    Args:
        road: the map whose ``raster`` is sampled.
        height, width: output size in pixels.
        anchor_row, anchor_col: output pixel (may be fractional) where the anchor point lies.
        metres_per_pixel: output resolution.
    """

    def __init__(self, road: Road, height: int, width: int, anchor_row: float,
                 anchor_col: float, metres_per_pixel: float):
        self.height, self.width = int(height), int(width)
        self.metres_per_pixel = float(metres_per_pixel)
        self._road = road
        scale = metres_per_pixel / road.raster_resolution  # raster pixels per output pixel
        rows, cols = np.mgrid[0:height, 0:width]
        # Offsets of each output pixel centre from the anchor, in raster pixels:
        # "ahead" along the view direction, "right" perpendicular to it.
        self.ahead = ((anchor_row - rows) * scale).ravel().astype(np.float32)
        self.right = ((cols - anchor_col) * scale).ravel().astype(np.float32)
        raster = road.raster
        self._raster_h, self._raster_w = raster.shape[:2]
        self._rgb_flat = np.ascontiguousarray(raster.reshape(-1, 3))  # (H*W, 3) uint8
        self._planes = np.ascontiguousarray(self._rgb_flat.T, dtype=np.float32) / np.float32(255)
        n = self.ahead.size
        self._col = np.empty(n, np.float32)
        self._row = np.empty(n, np.float32)
        self._tmp = np.empty(n, np.float32)

    def _flat_index(self, x: float, y: float, angle: float) -> np.ndarray:
        """Raster index of every output pixel for a view at (x, y) looking along ``angle``."""
        road = self._road
        c, s = np.float32(math.cos(angle)), np.float32(math.sin(angle))
        cx = np.float32((x - road.raster_x0) / road.raster_resolution)
        cy = np.float32((road.raster_y0 - y) / road.raster_resolution)
        col, row, tmp = self._col, self._row, self._tmp
        # World offset = ahead * (c, s) + right * (s, -c); raster rows grow downwards (-y).
        np.multiply(self.ahead, c, out=col)
        np.multiply(self.right, s, out=tmp)
        col += tmp
        col += cx
        np.multiply(self.right, c, out=row)
        np.multiply(self.ahead, s, out=tmp)
        row -= tmp
        row += cy
        # Off the map: use the border pixel (the raster's margin is all grass).
        np.clip(col, 0.0, self._raster_w - 1, out=col)
        np.clip(row, 0.0, self._raster_h - 1, out=row)
        np.floor(row, out=row)
        np.floor(col, out=col)
        row *= np.float32(self._raster_w)
        row += col  # exact in float32: the raster has far fewer than 2**24 pixels
        return row.astype(np.intp)

    def sample_float(self, x: float, y: float, angle: float) -> np.ndarray:
        """(3, height, width) float32 in [0, 1], channels first."""
        idx = self._flat_index(x, y, angle)
        return self._planes.take(idx, axis=1).reshape(3, self.height, self.width)

    def sample_rgb(self, x: float, y: float, angle: float) -> np.ndarray:
        """(height, width, 3) uint8."""
        idx = self._flat_index(x, y, angle)
        return self._rgb_flat.take(idx, axis=0).reshape(self.height, self.width, 3)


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

    **observation="image"**: a bird's-eye view centred on the car and turned with it (the car
    points up), the shape of the paper's CARLA camera images: 0.25 m per pixel, so 50 m across
    and 22 m along the heading, 16.5 m of it ahead of the car.

    | Shape        | Min | Max | Unit                                       |
    |--------------|-----|-----|--------------------------------------------|
    | (3, 88, 200) | 0.0 | 1.0 | RGB intensity, channels first (C, H, W)    |

    ## Rewards

    Chosen with ``reward=``; ``info["reward_terms"]`` holds the named terms every step.

    - ``"paper"`` (default), eq. (8) with erratum 1 corrected, on the clipped action ``a``
      (state-agnostic, :func:`igrl_edu.envs.rewards.paper_reward_terms`):

          reward = 0.5 * [(1 - |steer|) + (1 - |brake|) - (0.25 - throttle)^2]

      in [-9/32, 1]; terms ``steer`` = 1 - |steer|, ``brake`` = 1 - |brake|,
      ``throttle`` = -(0.25 - throttle)^2.

    - ``"lane"``: keep to the centreline at ``target_speed``, each term in [0, 1]:

          centring = max(0, 1 - (offset / half_width)^2)
          speed    = max(0, 1 - ((speed - target_speed) / target_speed)^2)
          heading  = max(0, cos(heading_error))
          reward   = 0.5 * centring + 0.3 * speed + 0.2 * heading

      (weights in ``LANE_REWARD_WEIGHTS``), so the reward lies in [0, 1]. Note that a car
      standing still on the centreline, facing along the road, still earns 0.5 + 0.2 = 0.7 per
      step: a local optimum that PPO from scratch can find (lesson 05 shows it).

    ## Starting State

    The car starts on the centreline at one of the road's 12 spawn points, facing along the
    road, moving forward at a speed uniform in [0, 2] m/s. The spawn point is uniform over the
    allowed ones (``spawn_points``), or ``reset(options={"spawn_index": k})`` picks one.

    ## Episode End

    - Truncation: 200 steps (20 s), from the registration (``max_episode_steps``).
    - Termination: only with ``reward="lane"``, when the car leaves the road
      (|offset| > half_width = 3.5 m). With the paper reward the car may drive anywhere.

    Every step's ``info`` has ``reward_terms``, ``offset`` (m), ``speed`` (m/s), ``on_road``
    (bool) and ``distance`` (m, progress along the centreline since reset, negative backwards).

    ## Arguments

    ```python
    import gymnasium as gym
    import igrl_edu
    env = gym.make("igrl_edu/CarWorld-v0", observation="lane", reward="lane")
    ```

    - ``observation``: ``"state"`` (default), ``"lane"`` or ``"image"``.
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

    * v0: initial version (igrl_edu 0.1.0).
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

        n_spawn = len(self.road.spawn_points)
        if spawn_points is None:
            self.spawn_choices = tuple(range(n_spawn))
        else:
            try:
                choices = tuple(int(k) for k in spawn_points)
                ok = all(int(k) == k for k in spawn_points)
            except (TypeError, ValueError):
                ok, choices = False, ()
            if not ok or not choices or any(k < 0 or k >= n_spawn for k in choices):
                raise ValueError(
                    f"spawn_points must be None or a non-empty list of indices in "
                    f"0..{n_spawn - 1} (the road has {n_spawn} spawn points); got {spawn_points!r}"
                )
            self.spawn_choices = choices

        self.action_space = driving_action_space()
        if observation == "state":
            high = np.array([SPEED_BOUND, SPEED_BOUND, math.pi], dtype=np.float32)
            self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        elif observation == "lane":
            d, b, w, k = OFFSET_BOUND, SPEED_BOUND, YAW_RATE_BOUND, CURVATURE_BOUND
            low = np.array([-d, -math.pi, 0.0, -b, -w, -k, -k, -k], dtype=np.float32)
            high = np.array([d, math.pi, b, b, w, k, k, k], dtype=np.float32)
            self.observation_space = spaces.Box(low, high, dtype=np.float32)
        else:
            self.observation_space = spaces.Box(0.0, 1.0, shape=IMAGE_SHAPE, dtype=np.float32)
            _, h, w = IMAGE_SHAPE
            self._camera = TopDownCamera(self.road, h, w, IMAGE_CAR_ROW, (w - 1) / 2.0,
                                         IMAGE_METRES_PER_PIXEL)
            # The car always sits at the same pixels of its own view: find them once.
            ahead_m = self._camera.ahead * self.road.raster_resolution
            right_m = self._camera.right * self.road.raster_resolution
            body = (np.abs(ahead_m) <= params.length / 2) & (np.abs(right_m) <= params.width / 2)
            front = body & (ahead_m > params.length / 2 - 1.2) & (ahead_m < params.length / 2 - 0.5)
            self._car_pixels = np.flatnonzero(body & ~front)
            self._car_front_pixels = np.flatnonzero(front)
            self._car_rgb = (np.array(CAR_RGB, np.float32) / 255)[:, None]
            self._car_front_rgb = (np.array(CAR_FRONT_RGB, np.float32) / 255)[:, None]

        self._render_camera = None
        self._figure = None
        self._trail = []
        # Precomputed for step().
        self._lap = self.road.length
        self._half_width = self.road.half_width
        self.road_index = self.road.spawn_indices[self.spawn_choices[0]]
        self._s = 0.0
        self.distance = 0.0
        self.episode_steps = 0
        self.spawn_index = self.spawn_choices[0]
        self._offset = 0.0
        self._road_heading = 0.0

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = set(options) - {"spawn_index"}
        if unknown:
            raise ValueError(f"reset options may only contain 'spawn_index'; got {sorted(unknown)}")
        n_spawn = len(self.road.spawn_points)
        if "spawn_index" in options:
            k = options["spawn_index"]
            if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) \
                    or not 0 <= k < n_spawn:
                raise ValueError(
                    f"options['spawn_index'] must be an int in 0..{n_spawn - 1}; got {k!r}"
                )
            k = int(k)
        else:
            k = self.spawn_choices[int(self.np_random.integers(len(self.spawn_choices)))]
        speed = float(self.np_random.uniform(*INITIAL_SPEED_RANGE))
        x, y, yaw = self.road.spawn_points[k]
        self.car.reset(x, y, yaw, speed)
        self.spawn_index = k
        self.road_index, self._s, self._offset, self._road_heading = self.road.project(
            x, y, hint=self.road.spawn_indices[k]
        )
        self.distance = 0.0
        self.episode_steps = 0
        self._trail = [(x, y)]
        info = {
            "spawn_index": k,
            "offset": self._offset,
            "speed": speed,
            "on_road": abs(self._offset) <= self._half_width,
            "distance": 0.0,
        }
        if self.render_mode == "human":
            self.render()
        return self._observe(), info

    def step(self, action):
        steer, brake, throttle = a = check_and_clip_action(action)
        self.car.step(steer, brake, throttle)
        self.episode_steps += 1

        # Read the body once; everything below works on plain floats.
        body = self.car.body
        x, y = body.position
        vx, vy = body.velocity
        angle = body.angle
        k, s, offset, road_heading = self.road.project(x, y, hint=self.road_index)
        ds = s - self._s  # progress along the road, unwrapped across the start line
        lap = self._lap
        if ds > 0.5 * lap:
            ds -= lap
        elif ds < -0.5 * lap:
            ds += lap
        self.distance += ds
        self.road_index, self._s, self._offset, self._road_heading = k, s, offset, road_heading
        speed = math.hypot(vx, vy)
        on_road = abs(offset) <= self._half_width

        if self._paper_reward:
            # eq. (8) on the clipped action:
            terms = paper_reward_terms(a)
            reward = 0.5 * (terms["steer"] + terms["brake"] + terms["throttle"])
            terminated = False
        else:
            heading_error = math.remainder(angle - road_heading, TWO_PI)
            centring = max(0.0, 1.0 - (offset / self._half_width) ** 2)
            speed_term = max(0.0, 1.0 - ((speed - self.target_speed) / self.target_speed) ** 2)
            heading_term = max(0.0, math.cos(heading_error))
            w = LANE_REWARD_WEIGHTS
            # reward = 0.5 * centring + 0.3 * speed + 0.2 * heading  (LANE_REWARD_WEIGHTS)
            reward = (w["centring"] * centring + w["speed"] * speed_term
                      + w["heading"] * heading_term)
            terms = {"centring": centring, "speed": speed_term, "heading": heading_term}
            terminated = not on_road

        mode = self.observation_mode
        if mode == "state":
            obs = np.array((vx, vy, math.remainder(angle, TWO_PI)), dtype=np.float32)
        elif mode == "lane":
            heading_error = math.remainder(angle - road_heading, TWO_PI)
            obs = self._lane_obs(vx, vy, angle, heading_error, speed)
        else:
            obs = self._image_obs(x, y, angle)
        info = {
            "reward_terms": terms,
            "offset": offset,
            "speed": speed,
            "on_road": on_road,
            "distance": self.distance,
        }
        if self.render_mode == "human":
            self._trail.append((x, y))
            self.render()
        return obs, float(reward), terminated, False, info

    def _observe(self) -> np.ndarray:
        """The observation of the current state (used by reset; step inlines the same)."""
        body = self.car.body
        p, v, angle = body.position, body.velocity, body.angle
        if self.observation_mode == "state":
            return np.array((v.x, v.y, wrap_angle(angle)), dtype=np.float32)
        if self.observation_mode == "lane":
            heading_error = wrap_angle(angle - self._road_heading)
            return self._lane_obs(v.x, v.y, angle, heading_error, math.hypot(v.x, v.y))
        return self._image_obs(p.x, p.y, angle)

    def _lane_obs(self, vx, vy, angle, heading_error, speed) -> np.ndarray:
        lateral = -vx * math.sin(angle) + vy * math.cos(angle)
        k5, k10, k20 = self.road.curvature_ahead(self.road_index, LANE_LOOKAHEAD)
        offset = min(OFFSET_BOUND, max(-OFFSET_BOUND, self._offset))
        yaw_rate = min(YAW_RATE_BOUND, max(-YAW_RATE_BOUND, self.car.body.angular_velocity))
        return np.array(
            (offset, heading_error, speed, lateral, yaw_rate, k5, k10, k20), dtype=np.float32
        )

    def _image_obs(self, x, y, angle) -> np.ndarray:
        img = self._camera.sample_float(x, y, angle)
        flat = img.reshape(3, -1)
        flat[:, self._car_pixels] = self._car_rgb
        flat[:, self._car_front_pixels] = self._car_front_rgb
        return img

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "render() was called without a render_mode; make the env with "
                'render_mode="rgb_array" or "human".'
            )
            return None
        if self.render_mode == "rgb_array":
            return self._render_frame()
        return self._render_human()

    def _render_frame(self) -> np.ndarray:
        """(300, 300, 3) uint8, north up, 0.25 m per pixel, the car at the centre."""
        h, w = RENDER_SHAPE
        if self._render_camera is None:
            self._render_camera = TopDownCamera(self.road, h, w, (h - 1) / 2.0, (w - 1) / 2.0,
                                                self.road.raster_resolution)
            # Metric offsets (east, north) of the pixels near the centre, for drawing the car.
            reach = int(math.ceil(self.car.params.length / self.road.raster_resolution))
            r0, c0 = h // 2 - reach, w // 2 - reach
            self._car_window = (slice(r0, r0 + 2 * reach), slice(c0, c0 + 2 * reach))
            rows, cols = np.mgrid[self._car_window]
            res = self.road.raster_resolution
            self._car_east = (cols - (w - 1) / 2.0) * res
            self._car_north = ((h - 1) / 2.0 - rows) * res
        x, y = self.car.position
        frame = self._render_camera.sample_rgb(x, y, math.pi / 2)  # look north
        yaw = self.car.body.angle
        c, s = math.cos(yaw), math.sin(yaw)
        along = self._car_east * c + self._car_north * s
        across = -self._car_east * s + self._car_north * c
        p = self.car.params
        body = (np.abs(along) <= p.length / 2) & (np.abs(across) <= p.width / 2)
        front = body & (along > p.length / 2 - 1.2) & (along < p.length / 2 - 0.5)
        patch = frame[self._car_window]
        patch[body] = CAR_RGB
        patch[front] = CAR_FRONT_RGB
        return frame

    def _render_human(self):
        import matplotlib
        import matplotlib.pyplot as plt
        from matplotlib.patches import Polygon

        from igrl_edu.envs.render import plot_road

        if self._figure is None or not plt.fignum_exists(self._figure.number):
            self._figure, ax = plt.subplots(figsize=(6, 6))
            plot_road(ax, self.road)
            car_colour = np.array(CAR_RGB) / 255
            self._car_patch = Polygon(self.car.corners(), closed=True, color=car_colour)
            ax.add_patch(self._car_patch)
            (self._trail_line,) = ax.plot([], [], color="tab:blue", lw=1.5)
            ax.set_title("CarWorld")
        self._car_patch.set_xy(self.car.corners())
        trail = np.asarray(self._trail, dtype=float).reshape(-1, 2)  # empty before reset
        self._trail_line.set_data(trail[:, 0], trail[:, 1])
        self._figure.canvas.draw_idle()
        if _interactive_backend(matplotlib.get_backend()):
            plt.pause(1.0 / self.metadata["render_fps"])
        return None

    def close(self):
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None


def _interactive_backend(name: str) -> bool:
    """Whether a matplotlib backend opens windows (plt.pause only makes sense then)."""
    try:
        from matplotlib.backends import BackendFilter, backend_registry

        return name.lower() in backend_registry.list_builtin(BackendFilter.INTERACTIVE)
    except ImportError:  # matplotlib < 3.9
        return name.lower() not in ("agg", "pdf", "ps", "svg", "cairo", "template")
