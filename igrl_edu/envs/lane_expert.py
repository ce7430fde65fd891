"""A scripted lane-keeping driver for CarWorld: pure pursuit on the centreline + PI speed control.

It reads the privileged state of the env (the car's pose and speed, the road geometry), which a
learned policy does not see; it is the "expert" whose demonstrations the lessons clone.

Steering, pure pursuit (Coulter 1992): pick the centreline point ``L_d`` metres ahead of the
car, and steer the front wheels so that the rear axle would drive the circular arc through it:

    delta = atan(2 * wheelbase * sin(alpha) / L_d),   steer = -delta / max_steer_angle

with ``alpha`` the angle of the target point seen from the rear axle, relative to the heading
(positive = to the left; steer +1 is a right turn, hence the minus sign). ``L_d`` grows with
speed.

Speed: a reference ``v_ref = min(target_speed, sqrt(a_lat_max / |kappa|_max))`` slows down
before bends (``kappa`` over the next ``preview`` metres), tracked by feed-forward throttle
(the throttle that holds ``v_ref`` on a straight) plus a PI correction; a negative command is
sent to the brake.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LaneExpertConfig:
    """Gains of the scripted driver."""

    lookahead_min: float = 4.0  # m, pure-pursuit look-ahead at standstill
    lookahead_time: float = 0.6  # s, look-ahead grows as lookahead_min + this * speed
    lateral_accel_max: float = 4.0  # m/s^2, bends are taken at most this hard
    preview: float = 20.0  # m, how far ahead the curvature limits the speed
    kp: float = 0.15  # throttle per (m/s) of speed error
    ki: float = 0.05  # throttle per (m/s * s) of integrated speed error
    integral_limit: float = 5.0  # m, anti-windup bound on the integrated speed error
    brake_gain: float = 0.5  # brake per unit of negative command

    def __post_init__(self):
        for name in ("lookahead_min", "lateral_accel_max", "preview", "brake_gain"):
            if not getattr(self, name) > 0:
                raise ValueError(f"LaneExpertConfig.{name} must be > 0; got {getattr(self, name)}")
        for name in ("lookahead_time", "kp", "ki", "integral_limit"):
            if getattr(self, name) < 0:
                raise ValueError(f"LaneExpertConfig.{name} must be >= 0; got {getattr(self, name)}")


class LaneExpert:
    """Pure pursuit + PI speed control on a :class:`~igrl_edu.envs.car_world.CarWorldEnv`.

    >>> import gymnasium as gym, igrl_edu
    >>> env = gym.make("igrl_edu/CarWorld-v0", observation="lane", reward="lane")
    >>> expert = LaneExpert()
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(expert.act(env))

    Args:
        target_speed: m/s; None uses the env's ``target_speed``.
        config: gains (:class:`LaneExpertConfig`).
    """

    def __init__(self, target_speed: float | None = None, config: LaneExpertConfig | None = None):
        self.target_speed = target_speed
        self.config = LaneExpertConfig() if config is None else config
        self._integral = 0.0
        self._episode_marker = None

    def reset(self) -> None:
        """Forget the integrated speed error (done automatically at each new episode)."""
        self._integral = 0.0

    def act(self, env) -> np.ndarray:
        """The expert's action (steer, brake, throttle), float32 shape (3,), for the env's state."""
        world = env.unwrapped
        car, road, cfg = world.car, world.road, self.config
        params = car.params
        marker = (id(world), id(car.space))  # the Space is rebuilt at every reset
        if marker != self._episode_marker or world.episode_steps == 0:
            self._episode_marker = marker
            self.reset()

        x, y = car.position
        yaw = car.body.angle
        speed = car.speed
        index, _, _, _ = road.project(x, y, hint=world.road_index)

        # Pure pursuit from the rear axle.
        c, s = math.cos(yaw), math.sin(yaw)
        rear_x = x - params.cg_to_rear * c
        rear_y = y - params.cg_to_rear * s
        lookahead = cfg.lookahead_min + cfg.lookahead_time * speed
        tx, ty = road.point(road.index_ahead(index, lookahead))
        dx, dy = tx - rear_x, ty - rear_y
        ahead = dx * c + dy * s
        left = -dx * s + dy * c
        alpha = math.atan2(left, ahead)
        distance = max(math.hypot(dx, dy), 1e-6)
        delta = math.atan(2.0 * params.wheelbase * math.sin(alpha) / distance)
        steer = float(np.clip(-delta / params.max_steer_angle, -1.0, 1.0))

        # Speed reference, slower before bends; PI on the speed error with feed-forward.
        target = world.target_speed if self.target_speed is None else self.target_speed
        step = road.spacing
        window = road.curvature[(index + np.arange(0, int(cfg.preview / step) + 1)) % road.n_points]
        kappa = float(np.abs(window).max())
        v_ref = target if kappa == 0 else min(target, math.sqrt(cfg.lateral_accel_max / kappa))
        error = v_ref - speed
        dt = params.policy_dt
        self._integral = float(np.clip(self._integral + error * dt,
                                       -cfg.integral_limit, cfg.integral_limit))
        command = params.throttle_for_speed(v_ref) + cfg.kp * error + cfg.ki * self._integral
        if command >= 0:
            throttle, brake = min(command, 1.0), 0.0
        else:
            throttle, brake = 0.0, min(-cfg.brake_gain * command, 1.0)
        return np.array((steer, brake, throttle), dtype=np.float32)
