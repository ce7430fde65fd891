"""What every algorithm's config shares: the network it trains, and the checks of its fields.

Configs are frozen dataclasses with the paper's defaults and a comment per field. Each one is
validated when it is made, with these helpers, so that a wrong value fails at once with a message
that names the field and what was expected (``PPOConfig.lr must be a finite number > 0; got
'1e-3'``), not later inside training.

The algorithm configs hold a ``NetworkConfig`` instead of copying its fields::

    PPOConfig(epochs=50, network=NetworkConfig(arch="mlp", hidden=(32, 32)))
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

#: Policy bodies (see ``igrl_edu.policies.networks``); "auto" picks mlp for vectors, small_cnn for images.
ARCHITECTURES = ("auto", "mlp", "cil", "small_cnn")
#: MLP nonlinearities.
ACTIVATIONS = ("tanh", "relu")
#: The widest hidden layer a config accepts (``policies.networks.MAX_WIDTH``, where the network is built, says the same).
MAX_WIDTH = 4096
DEVICES = ("cpu", "cuda")
#: Seeds must fit every generator that they seed (NumPy, torch, gymnasium).
MAX_SEED = 2**32 - 1


def _where(config: Any, name: str) -> str:
    return f"{type(config).__name__}.{name}"


def check_int(config: Any, name: str, minimum: Optional[int] = None, maximum: Optional[int] = None) -> int:
    """Field ``name`` must be an integer (not a bool) within [minimum, maximum]; returns it as int."""
    value = getattr(config, name)
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if ok:
        value = int(value)
        ok = (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    if not ok:
        bounds = " and ".join(b for b in (f">= {minimum}" if minimum is not None else "",
                                          f"<= {maximum}" if maximum is not None else "") if b)
        raise ValueError(f"{_where(config, name)} must be an integer{' ' + bounds if bounds else ''}; got {getattr(config, name)!r}")
    object.__setattr__(config, name, value)
    return value


def check_real(config: Any, name: str, low: Optional[float] = None, high: Optional[float] = None,
               low_open: bool = False, high_open: bool = False, optional: bool = False) -> Optional[float]:
    """Field ``name`` must be a finite real number in the interval given; returns it as float.

    ``low_open``/``high_open`` exclude the bound. ``optional`` also accepts None.
    """
    value = getattr(config, name)
    if optional and value is None:
        return None
    ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and math.isfinite(float(value))
    if ok:
        value = float(value)
        ok = (low is None or (value > low if low_open else value >= low)) and (
            high is None or (value < high if high_open else value <= high))
    if not ok:
        parts = []
        if low is not None:
            parts.append(f"{'>' if low_open else '>='} {low:g}")
        if high is not None:
            parts.append(f"{'<' if high_open else '<='} {high:g}")
        rng = f" {' and '.join(parts)}" if parts else ""
        none = " or None" if optional else ""
        raise ValueError(f"{_where(config, name)} must be a finite number{rng}{none}; got {getattr(config, name)!r}")
    object.__setattr__(config, name, value)
    return value


def check_bool(config: Any, name: str) -> bool:
    value = getattr(config, name)
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{_where(config, name)} must be True or False; got {value!r}")
    object.__setattr__(config, name, bool(value))
    return bool(value)


def check_choice(config: Any, name: str, choices: Sequence) -> Any:
    value = getattr(config, name)
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{_where(config, name)} must be one of {tuple(choices)}; got {value!r}")
    return value


def check_seed(config: Any, name: str = "seed") -> int:
    return check_int(config, name, 0, MAX_SEED)


def check_sizes(config: Any, name: str) -> tuple:
    """A sequence of positive integers (layer widths); () is allowed (a linear map)."""
    value = getattr(config, name)
    ok = isinstance(value, (tuple, list)) and all(
        isinstance(h, (int, np.integer)) and not isinstance(h, (bool, np.bool_)) and h >= 1 for h in value)
    if not ok:
        raise ValueError(f"{_where(config, name)} must be a tuple of positive integers such as (64, 64), "
                         f"or () for a linear policy; got {value!r}")
    sizes = tuple(int(h) for h in value)
    object.__setattr__(config, name, sizes)
    return sizes


def check_names(config: Any, name: str) -> tuple:
    """A sequence of strings (e.g. layer names); a bare string is refused (it is not a list of names)."""
    value = getattr(config, name)
    if isinstance(value, str) or not isinstance(value, (tuple, list)) or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{_where(config, name)} must be a tuple of names such as ('body.net.0',); got {value!r}")
    names = tuple(value)
    object.__setattr__(config, name, names)
    return names


def check_instance(config: Any, name: str, kind: type) -> Any:
    value = getattr(config, name)
    if not isinstance(value, kind):
        raise ValueError(f"{_where(config, name)} must be a {kind.__name__}; got {type(value).__name__}")
    return value


def check_config(config: Any, kind: type, trainer: str, hint: str = "") -> None:
    """A trainer's first check: its config has the right type (an IBRLConfig is not a PPOConfig)."""
    if type(config) is not kind:
        raise TypeError(f"{trainer} takes a {kind.__name__}; got {type(config).__name__}{hint}")


@dataclass(frozen=True)
class NetworkConfig:
    """The policy (and value) network every trainer builds, and where it runs."""

    arch: str = "auto"  # body: "mlp", "cil" (the CNN of ref. [4]), "small_cnn", or "auto" (mlp for vectors, small_cnn for images)
    hidden: Sequence[int] = (64, 64, 64)  # MLP hidden widths: with the linear head, the paper's 4-layer MLP; () = linear
    activation: str = "tanh"  # MLP nonlinearity: "tanh" or "relu"
    init_log_std: float = -0.5  # initial log sigma of the Gaussian policy, every action component
    obs_norm: bool = False  # normalise observations with running mean/std statistics (saved with the policy)
    device: str = "cpu"  # "cpu" or "cuda"

    def __post_init__(self):
        check_choice(self, "arch", ARCHITECTURES)
        if any(h > MAX_WIDTH for h in check_sizes(self, "hidden")):  # a width chooses an allocation's size
            raise ValueError(f"{_where(self, 'hidden')} widths must be at most {MAX_WIDTH}; got {self.hidden!r}")
        check_choice(self, "activation", ACTIVATIONS)
        check_real(self, "init_log_std", -20.0, 2.0)
        check_bool(self, "obs_norm")
        check_choice(self, "device", DEVICES)
