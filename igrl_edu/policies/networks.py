"""Feature extractors ("bodies") behind every policy and value function.

- ``MLPBody``: the paper's Real CARLA network (Sec. 4.2), a multi-layer perceptron on (vx, vy, yaw).
  With its output layer the policy is a 4-layer MLP: 3 hidden layers + 1 linear head.
- ``CILBody``: the image module of the CNN of the paper's ref. [4], Codevilla et al. 2018
  ("End-to-end Driving via Conditional Imitation Learning"): 8 convolutions
  (32, 32, 64, 64, 128, 128, 256, 256 channels; kernels 5, 3, 3, 3, 3, 3, 3, 3;
  strides 2, 1, 2, 1, 2, 1, 1, 1; no padding), each followed by BatchNorm and ReLU,
  then two fully connected layers of 512 units. Dropout follows the authors' released code:
  none after the convolutions, p = 0.3 after each of the two fully connected layers.
  (The conditional branches and the speed input of [4] are left out: the paper's task has
  one command and no measurements.)
- ``SmallCNNBody``: two convolutions and one fully connected layer, for quick lessons on
  small images.

Each body maps observations of shape (B, *obs_shape) to features of shape (B, out_dim).

The CNNs read their (B, C, H, W) input in the channels-last memory layout (``CONV_MEMORY_FORMAT``):
the same tensor and the same convolutions, stored pixel by pixel with the channels together,
which the CPU's convolution kernels (oneDNN) compute about 1.3 times faster. Only the order of
the additions inside a convolution changes, so the outputs differ from the channels-first
layout's by rounding (about 1e-7 relative).
"""
from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

#: Codevilla et al. 2018, image module: (out_channels, kernel, stride) per conv layer.
CIL_CONV_LAYERS = (
    (32, 5, 2),
    (32, 3, 1),
    (64, 3, 2),
    (64, 3, 1),
    (128, 3, 2),
    (128, 3, 1),
    (256, 3, 1),
    (256, 3, 1),
)
CIL_FC_UNITS = (512, 512)
CIL_FC_DROPOUT = 0.3  # keep probability 0.7 in the released CIL code

ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}

#: The memory layout the convolutions read their input in (the module docstring says why).
CONV_MEMORY_FORMAT = torch.channels_last


def _activation(name: str) -> type:
    if name not in ACTIVATIONS:
        raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}; got {name!r}")
    return ACTIVATIONS[name]


class MLPBody(nn.Module):
    """Fully connected layers with a nonlinearity after each: (B, obs_dim) -> (B, hidden[-1])."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64, 64), activation: str = "tanh"):
        super().__init__()
        act = _activation(activation)
        layers, last = [], obs_dim
        for h in hidden:
            layers += [nn.Linear(last, h), act()]
            last = h
        self.net = nn.Sequential(*layers)
        self.out_dim = last

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        # self.net(x), calling each layer's forward directly: for the small batches of RL,
        # the module call machinery (hooks) costs more than the arithmetic.
        x = obs.flatten(1)
        for layer in self.net:
            x = layer.forward(x)
        return x


def conv_output_hw(hw: Sequence[int], layers: Sequence[tuple]) -> tuple:
    """Spatial size after unpadded convolutions: out = floor((in - kernel) / stride) + 1."""
    h, w = hw
    for _, k, s in layers:
        h, w = (h - k) // s + 1, (w - k) // s + 1
        if h < 1 or w < 1:
            raise ValueError(
                f"image of size {tuple(hw)} is too small for these convolutions "
                f"(kernel {k}, stride {s} leaves {h}x{w})"
            )
    return h, w


class CILBody(nn.Module):
    """The image module of Codevilla et al. 2018 (the paper's ref. [4]): (B, 3, 88, 200) -> (B, 512)."""

    def __init__(self, obs_shape: Sequence[int]):
        super().__init__()
        c, h, w = obs_shape
        convs, last = [], c
        for out, k, s in CIL_CONV_LAYERS:
            convs += [nn.Conv2d(last, out, k, s), nn.BatchNorm2d(out), nn.ReLU()]
            last = out
        self.convs = nn.Sequential(*convs)
        oh, ow = conv_output_hw((h, w), CIL_CONV_LAYERS)
        fcs, width = [], last * oh * ow
        for units in CIL_FC_UNITS:
            fcs += [nn.Linear(width, units), nn.ReLU(), nn.Dropout(CIL_FC_DROPOUT)]
            width = units
        self.fcs = nn.Sequential(*fcs)
        self.out_dim = width

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.convs(obs.contiguous(memory_format=CONV_MEMORY_FORMAT))  # (B, 256, h', w')
        return self.fcs(x.flatten(1))  # (B, 512)


#: Small CNN for quick lessons: (out_channels, kernel, stride).
SMALL_CONV_LAYERS = ((16, 5, 2), (32, 3, 2))


class SmallCNNBody(nn.Module):
    """Two convolutions and one fully connected layer: (B, C, H, W) -> (B, fc_units)."""

    def __init__(self, obs_shape: Sequence[int], fc_units: int = 64):
        super().__init__()
        c, h, w = obs_shape
        convs, last = [], c
        for out, k, s in SMALL_CONV_LAYERS:
            convs += [nn.Conv2d(last, out, k, s), nn.ReLU()]
            last = out
        self.convs = nn.Sequential(*convs)
        oh, ow = conv_output_hw((h, w), SMALL_CONV_LAYERS)
        self.fc = nn.Sequential(nn.Linear(last * oh * ow, fc_units), nn.ReLU())
        self.out_dim = fc_units

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.convs(obs.contiguous(memory_format=CONV_MEMORY_FORMAT))  # (B, 32, h', w')
        return self.fc(x.flatten(1))  # (B, fc_units)


def build_body(arch: str, obs_shape: Sequence[int], hidden: Sequence[int] = (64, 64, 64), activation: str = "tanh") -> nn.Module:
    """Make the body named ``arch`` ("mlp", "cil" or "small_cnn") for observations of ``obs_shape``."""
    obs_shape = tuple(int(d) for d in obs_shape)
    if arch == "mlp":
        if not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise ValueError(f"hidden must hold positive integers (layer widths), or be () for a linear map; got {tuple(hidden)!r}")
        obs_dim = 1
        for d in obs_shape:
            obs_dim *= d
        return MLPBody(obs_dim, hidden, activation)
    if arch in ("cil", "small_cnn"):
        if len(obs_shape) != 3:
            raise ValueError(f"arch {arch!r} needs image observations (C, H, W); got shape {obs_shape}")
        return CILBody(obs_shape) if arch == "cil" else SmallCNNBody(obs_shape)
    raise ValueError(f"arch must be one of 'mlp', 'cil', 'small_cnn'; got {arch!r}")
