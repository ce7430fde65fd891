"""One car of the native vector car world, seen as a single CarWorld env: what experts read.

An expert such as :class:`~igrl_edu.envs.experts.LaneExpert` drives from the privileged state of
the env it is given (``expert(obs, env)``): the car's pose and speed, where it is on the road,
the step of its episode. :attr:`CarWorldVectorEnv.cars
<igrl_edu.envs.car_world_vector.CarWorldVectorEnv.cars>` holds one :class:`CarView` per car,
with those attributes under the single env's names, read from the fleet:

===========================  ========================================================
``view.car``                 a :class:`FleetCar`: ``position``, ``yaw``, ``speed``, ``velocity``,
                             ``body`` (the car's pymunk body), ``params``, ...: what
                             :class:`~igrl_edu.envs.car_physics.Car` has, read-only
``view.road``                the map
``view.road_index``          the car's index on the centreline (the hint of its next projection)
``view.episode_steps``       steps of its episode so far
``view.distance``            m along the road since its reset
``view.spawn_index``         where its episode started
``view.target_speed``        m/s, of the lane reward
``view.get_state()``         its snapshot, in ``CarWorldEnv.get_state()``'s format
``view.set_state(state)``    continue it from such a snapshot
===========================  ========================================================

so that what is written for ``env.unwrapped`` of a :class:`~igrl_edu.envs.car_world.CarWorldEnv`
reads the same numbers from a car of the vector env (``view.unwrapped`` is the view itself).
"""
from __future__ import annotations

from igrl_edu.envs.car_physics import Car


class FleetCar:
    """Car ``i`` of a :class:`~igrl_edu.envs.car_fleet.CarFleet`, with a ``Car``'s read-only attributes.

    The properties are ``Car``'s own (they read ``self.body``), so they compute what a single
    car's would, from the same body values.
    """

    position = Car.position  # (x, y), m
    yaw = Car.yaw  # rad, wrapped to [-pi, pi]
    velocity = Car.velocity  # (vx, vy), m/s, world frame
    speed = Car.speed  # m/s
    forward_velocity = Car.forward_velocity  # m/s, along the heading
    lateral_velocity = Car.lateral_velocity  # m/s, to the left of the heading
    yaw_rate = Car.yaw_rate  # rad/s
    corners = Car.corners  # the body's four corners (m), for drawing

    def __init__(self, fleet, i: int):
        self._fleet, self.index = fleet, i
        self.body = fleet.bodies[i]  # the same Body object for the life of the fleet
        self.params = fleet.params
        self.space = fleet.space  # shared by every car of the fleet

    @property
    def time(self) -> float:
        """s since the car's reset."""
        return float(self._fleet.time[self.index])

    @property
    def steer(self) -> float:
        """The last steer command."""
        return float(self._fleet.steer[self.index])

    @property
    def wheel_angle(self) -> float:
        """rad, the front wheels relative to the body."""
        return float(self._fleet.wheel_angle[self.index])


class CarView:
    """Car ``i`` of a :class:`~igrl_edu.envs.car_world_vector.CarWorldVectorEnv` as a single env shows it."""

    def __init__(self, env, i: int):
        self._env, self.index = env, i
        self.car = FleetCar(env.fleet, i)
        self.road = env.road
        self.target_speed = env.target_speed
        self.observation_mode, self.reward_mode = env.observation_mode, env.reward_mode

    @property
    def unwrapped(self) -> "CarView":
        return self

    @property
    def road_index(self) -> int:
        return self._env.road_index[self.index]

    @property
    def episode_steps(self) -> int:
        return int(self._env.episode_steps[self.index])

    @property
    def distance(self) -> float:
        return self._env.distance[self.index]

    @property
    def spawn_index(self) -> int:
        return self._env.spawn_index[self.index]

    @property
    def spawn_choices(self) -> tuple:
        """The spawn points its resets draw from."""
        return self._env.spawn_choices[self.index]

    def get_state(self) -> dict:
        """The car's snapshot (``CarWorldEnv.get_state()``'s format)."""
        return self._env.car_state(self.index)

    def set_state(self, state: dict) -> None:
        """Continue the car from a snapshot of it, or of a ``CarWorldEnv`` made with the same arguments."""
        self._env.set_car_state(self.index, state)

    def __repr__(self) -> str:
        return f"CarView(car {self.index} of {self._env.num_envs})"
