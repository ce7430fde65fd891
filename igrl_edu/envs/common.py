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
    if type(action) is np.ndarray and action.shape == (3,) and action.dtype.kind == "f":
        steer, brake, throttle = action.tolist()  # the common case, without a conversion
    else:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be 3 numbers (steer, brake, throttle); got {action!r}") from err
        if a.shape != (3,):
            raise ValueError(f"action must have shape (3,) ordered (steer, brake, throttle); got shape {a.shape}")
        steer, brake, throttle = a.tolist()
    if not (math.isfinite(steer) and math.isfinite(brake) and math.isfinite(throttle)):
        raise ValueError(f"action must be finite (no NaN or inf); got {[steer, brake, throttle]}")
    # Clip to the box (conditional expressions: cheaper than min/max calls on the hot path).
    return (
        -1.0 if steer < -1.0 else (1.0 if steer > 1.0 else steer),
        0.0 if brake < 0.0 else (1.0 if brake > 1.0 else brake),
        0.0 if throttle < 0.0 else (1.0 if throttle > 1.0 else throttle),
    )


#: The largest image side (pixels) and channel count an env or a policy accepts: the paper's frames
#: are 88 x 200, and a crafted shape must not choose a multi-gigabyte allocation.
MAX_IMAGE_SIDE = 1024
MAX_IMAGE_CHANNELS = 16


def check_image_shape(image_shape, channels: int | None = None) -> tuple:
    """Validate an image shape (channels, height, width): three positive integers, each side at
    most ``MAX_IMAGE_SIDE`` pixels and at most ``MAX_IMAGE_CHANNELS`` channels.

    Python and numpy integers are accepted (so are JSON lists like ``[3, 11, 25]``); floats,
    bools and strings are refused rather than rounded.

    Args:
        image_shape: the shape to check.
        channels: if given, the number of channels the image must have.

    Returns:
        the shape as a tuple of three Python ints.
    """
    expected = "image_shape must be three positive integers (channels, height, width)"
    try:
        dims = tuple(image_shape)
    except TypeError:
        dims = None
    if isinstance(image_shape, (str, bytes)) or dims is None or len(dims) != 3 or not all(
            isinstance(d, (int, np.integer)) and not isinstance(d, (bool, np.bool_)) and d > 0
            for d in dims):
        raise ValueError(f"{expected}; got {image_shape!r}")
    dims = tuple(int(d) for d in dims)
    if dims[0] > MAX_IMAGE_CHANNELS or max(dims[1:]) > MAX_IMAGE_SIDE:
        raise ValueError(f"image_shape must be at most {MAX_IMAGE_CHANNELS} channels and {MAX_IMAGE_SIDE} x "
                         f"{MAX_IMAGE_SIDE} pixels (the paper's frames are 3 x 88 x 200); got {image_shape!r}")
    if channels is not None and dims[0] != channels:
        raise ValueError(f"{expected} with {channels} colour channels; got {image_shape!r}")
    return dims


# ---------------------------------------------------------------------- after close()
def check_open(env, call: str, closed: bool) -> None:
    """A ``RuntimeError`` when ``env`` is used (``call``: "step", "reset", "render") after ``close()``.

    Gymnasium leaves a closed env's behaviour undefined; ours say so instead of quietly going on
    (a loop that closed its env too early would otherwise keep stepping a world without a window).
    """
    if closed:
        raise RuntimeError(f"{type(env).__name__}.{call}() after close(): make a new environment "
                           "(gym.make) to go on")


# ---------------------------------------------------------------------- state snapshots
def check_state_dict(state, env_id: str, keys) -> None:
    """A one-line ``ValueError`` unless ``state`` is a snapshot of ``env_id`` with ``keys``."""
    if not isinstance(state, dict) or state.get("env") != env_id:
        got = state.get("env") if isinstance(state, dict) else type(state).__name__
        raise ValueError(f"state must be a dict from {env_id}'s get_state(); got {got!r}")
    missing, unknown = set(keys) - set(state), set(state) - set(keys) - {"env"}
    if missing or unknown:
        raise ValueError(f"{env_id} state: missing keys {sorted(missing)}, unknown keys "
                         f"{sorted(unknown)}")


def rng_state(env) -> dict:
    """The env's ``np_random`` generator, as plain Python values (JSON and torch.load safe)."""
    return generator_state(env.np_random, env.np_random_seed)


def set_rng_state(env, state: dict) -> None:
    """Restore ``env.np_random`` from :func:`rng_state`'s output, bit for bit."""
    env.np_random, seed = generator_from_state(state)
    env._np_random_seed = seed  # the setter above marks the seed unknown (-1)


def generator_state(generator: np.random.Generator, seed) -> dict:
    """A generator and the seed it came from, as :func:`rng_state` gives them (plain values)."""
    return {"bit_generator": generator.bit_generator.state, "seed": seed}


def generator_from_state(state: dict) -> tuple:
    """(generator, seed) from :func:`rng_state`'s or :func:`generator_state`'s output, bit for bit."""
    bits = state["bit_generator"]
    name = bits.get("bit_generator") if isinstance(bits, dict) else None
    bit_generator = getattr(np.random, str(name), None)
    if not (isinstance(bit_generator, type) and issubclass(bit_generator, np.random.BitGenerator)):
        raise ValueError(f"np_random state must name a numpy bit generator; got {name!r}")
    generator = np.random.Generator(bit_generator())
    generator.bit_generator.state = bits
    return generator, state["seed"]
