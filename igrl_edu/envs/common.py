"""Pieces both driving worlds share: the CARLA-style action box and its input checks."""
from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

#: Names of the action components, in the order eq. (8) indexes them.
ACTION_NAMES = ("steer", "brake", "throttle")
ACTION_LOW = np.array([-1.0, 0.0, 0.0], dtype=np.float32)
ACTION_HIGH = np.array([1.0, 1.0, 1.0], dtype=np.float32)


def driving_action_space() -> spaces.Box:
    """Box(low=[-1, 0, 0], high=[1, 1, 1]) over (steer, brake, throttle)."""
    return spaces.Box(low=ACTION_LOW.copy(), high=ACTION_HIGH.copy(), dtype=np.float32)


def check_and_clip_action(action) -> tuple:
    """Validate a (steer, brake, throttle) action and clip it to the box.

    Finite values outside the box are clipped (a Gaussian policy's samples leave it often);
    a wrong shape, NaN or inf raises ``ValueError`` naming what was expected.

    Returns:
        (steer, brake, throttle) as Python floats inside the box (plain floats: this runs on
        every env step, and the physics and eq. (8) want scalars).
    """
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"action must be 3 numbers (steer, brake, throttle); got {action!r}") from err
    if a.shape != (3,):
        raise ValueError(f"action must have shape (3,) ordered (steer, brake, throttle); got shape {a.shape}")
    steer, brake, throttle = a.tolist()
    if not (math.isfinite(steer) and math.isfinite(brake) and math.isfinite(throttle)):
        raise ValueError(f"action must be finite (no NaN or inf); got {[steer, brake, throttle]}")
    return (
        min(max(steer, -1.0), 1.0),
        min(max(brake, 0.0), 1.0),
        min(max(throttle, 0.0), 1.0),
    )
