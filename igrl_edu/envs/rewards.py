"""Reward functions of the driving worlds: the paper's eq. (8) and CarWorld's lane reward.

The paper's reward (eq. 8) is state-agnostic: it scores the action alone, so it can be used
on random images (Fake CARLA) and in the car world alike. Both worlds call
:func:`paper_reward_with_terms`; the formula itself is written once, in
:func:`paper_reward_from_terms`.

    r(a) = 1/2 * [ (1 - |a[0]|) + (1 - |a[1]|) - (0.25 - a[2])^2 ]          (eq. 8, corrected)

with a = (steer, brake, throttle). Its maximiser is a* = (0, 0, 0.25) (eq. 9) and r(a*) = 1.

Errata (see the lessons and the README):

1. The paper prints ``(1 - a[0])``. Taken literally, that term rewards steering hard left: the
   maximum would be r(-1, 0, 0.25) = 1.5, not r(a*) = 1. The intended term is ``1 - |a[0]|``
   (the brake term is already written ``1 - sqrt(a[1]^2) = 1 - |a[1]|``). With it, the
   Section 5.2 action (0.28, 0.003, 0.42) scores 0.844, the paper's "approximately 0.84".
2. The paper states the range [-9/16, 1]. Over the action box
   steer in [-1, 1], brake in [0, 1], throttle in [0, 1] the corrected reward lies in
   [-9/32, 1]: the worst action (+-1, 1, 1) gives 1/2 * (0 + 0 - 0.5625) = -9/32. The paper
   forgot the factor 1/2.
3. The order of the action components differs between sections (Str x Brk x Thr in Sec. 4,
   Str x Thr x Brk in the MDP of Sec. 4.1). Eq. 8 indexes (steer, brake, throttle), and so does
   this package everywhere.
"""
from __future__ import annotations

import math
import sys
from typing import Union

import numpy as np

# torch is not imported here: the worlds (and ``import igrl_edu``, and ``igrl --help``) do without it.
# A tensor can only exist where torch was imported, so ``_torch_of`` looks it up in sys.modules.
ArrayLike = Union[np.ndarray, "torch.Tensor", "list[float]", "tuple[float, ...]"]


def _torch_of(a):
    """The torch module if ``a`` is a tensor, else None (without importing torch)."""
    torch = sys.modules.get("torch")
    return torch if torch is not None and isinstance(a, torch.Tensor) else None

#: The optimal action of eq. (9): (steer, brake, throttle).
OPTIMAL_ACTION = (0.0, 0.0, 0.25)
#: Target throttle in eq. (8).
TARGET_THROTTLE = 0.25
#: The true range of eq. (8) over the action box (erratum 2).
REWARD_RANGE = (-9.0 / 32.0, 1.0)
#: Weights of CarWorld's lane reward terms; they sum to 1 so the reward lies in [0, 1].
LANE_REWARD_WEIGHTS = {"centring": 0.5, "speed": 0.3, "heading": 0.2}


def paper_reward_terms(action: ArrayLike) -> dict:
    """The three terms of eq. (8), before the factor 1/2.

    Args:
        action: shape (3,) or (..., 3), ordered (steer, brake, throttle); a tuple of three
            floats takes a fast path that returns floats (the environments' hot path).

    Returns:
        dict with ``steer`` = 1 - |a0|, ``brake`` = 1 - |a1|, ``throttle`` = -(0.25 - a2)^2,
        each of shape ``action.shape[:-1]``; the reward is 0.5 * their sum.
    """
    if type(action) is tuple and len(action) == 3:
        steer, brake, throttle = action
        return {"steer": 1.0 - abs(steer), "brake": 1.0 - abs(brake), "throttle": -((TARGET_THROTTLE - throttle) ** 2)}
    a = _as_array(action)
    torch = _torch_of(a)
    absf = torch.abs if torch is not None else np.abs
    return {
        "steer": 1.0 - absf(a[..., 0]),
        "brake": 1.0 - absf(a[..., 1]),
        "throttle": -((TARGET_THROTTLE - a[..., 2]) ** 2),
    }


def paper_reward_with_terms(action: ArrayLike):
    """Eq. (8) and its terms: ``(reward, terms)`` with ``terms`` as in :func:`paper_reward_terms`.

    A tuple of three floats (the environments' hot path) gives a float reward and float terms;
    arrays give arrays of shape ``action.shape[:-1]``, tensors give tensors.

    >>> paper_reward_with_terms((0.0, 0.0, 0.25))
    (1.0, {'steer': 1.0, 'brake': 1.0, 'throttle': -0.0})
    """
    terms = paper_reward_terms(action)
    return paper_reward_from_terms(terms), terms


def paper_reward_from_terms(terms: dict):
    """Eq. (8) from its three terms: r = 1/2 (steer term + brake term + throttle term)."""
    # eq. (8): 1/2 * [(1 - |str|) + (1 - |brk|) - (0.25 - thr)^2]
    return 0.5 * (terms["steer"] + terms["brake"] + terms["throttle"])


def paper_reward(action: ArrayLike):
    """Eq. (8) with erratum 1 corrected: r(a) = 1/2 [(1-|a0|) + (1-|a1|) - (0.25-a2)^2].

    Works on one action (shape (3,)) or a batch (shape (..., 3)); numpy in, numpy out (a float
    for a single action), torch in, torch out (differentiable).

    >>> paper_reward([0.0, 0.0, 0.25])
    1.0
    >>> round(paper_reward([0.28, 0.003, 0.42]), 3)
    0.844
    """
    r, _ = paper_reward_with_terms(action)
    if isinstance(r, np.ndarray) and r.ndim == 0 or isinstance(r, np.floating):
        return float(r)
    return r


def paper_reward_as_printed(action: ArrayLike):
    """Eq. (8) exactly as printed, with ``(1 - a[0])``; kept to show erratum 1 numerically.

    Its maximum over the box is 1.5 at a = (-1, 0, 0.25), not 1 at a*.
    """
    a = _as_array(action)
    terms = paper_reward_terms(a)
    terms["steer"] = 1.0 - a[..., 0]  # the printed term: no absolute value
    r = paper_reward_from_terms(terms)
    return float(r) if isinstance(r, np.ndarray) and r.ndim == 0 else r


def lane_reward(offset: float, speed: float, heading_error: float, half_width: float,
                target_speed: float, weights: dict = LANE_REWARD_WEIGHTS):
    """CarWorld's lane-keeping reward: keep to the centreline at ``target_speed``.

    Each term lies in [0, 1]:

        centring = max(0, 1 - (offset / half_width)^2)
        speed    = max(0, 1 - ((speed - target_speed) / target_speed)^2)
        heading  = max(0, cos(heading_error))
        reward   = w_centring * centring + w_speed * speed + w_heading * heading

    Args:
        offset: m from the centreline. speed: m/s. heading_error: rad, yaw minus road heading.
        half_width: m, half the road's width. target_speed: m/s, > 0.
        weights: the w's, by term name (default ``LANE_REWARD_WEIGHTS``, summing to 1).

    Returns:
        (reward, terms): a float and a dict of floats named ``centring``, ``speed``, ``heading``.
    """
    centring = max(0.0, 1.0 - (offset / half_width) ** 2)
    speed_term = max(0.0, 1.0 - ((speed - target_speed) / target_speed) ** 2)
    heading = max(0.0, math.cos(heading_error))
    reward = (weights["centring"] * centring + weights["speed"] * speed_term
              + weights["heading"] * heading)
    return reward, {"centring": centring, "speed": speed_term, "heading": heading}


def _as_array(action: ArrayLike):
    if _torch_of(action) is not None:
        a = action
    else:
        a = np.asarray(action, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(
            f"eq. (8) expects actions of shape (3,) or (..., 3) ordered (steer, brake, throttle); "
            f"got shape {tuple(a.shape)}"
        )
    return a
