"""Saving and loading policies: ``torch.save`` of (spec, weights); ``torch.load(weights_only=True)``.

A checkpoint is a plain dict ``{"spec": {...}, "state_dict": {...}}``. The spec names the
architecture (arch, observation shape, action size, hidden sizes, ...); loading weights into a
policy of another architecture raises an error that names both.
"""
from __future__ import annotations

import os
from typing import Union

import torch

from igrl_edu.policies.gaussian import GaussianPolicy

PathLike = Union[str, "os.PathLike[str]"]


class ArchitectureMismatchError(ValueError):
    """Weights of one architecture were given to a policy of another."""


def checkpoint(policy: GaussianPolicy) -> dict:
    """The dict that ``save_policy`` writes: the spec, the action box and the weights."""
    return {
        "spec": dict(policy.spec),
        "action_low": policy.action_low.tolist(),
        "action_high": policy.action_high.tolist(),
        "state_dict": {k: v.detach().cpu() for k, v in policy.state_dict().items()},
    }


def save_policy(policy: GaussianPolicy, path) -> None:
    """Write ``policy`` to ``path``: a file name, or a binary file open for writing."""
    torch.save(checkpoint(policy), path)


def read_checkpoint(path: PathLike) -> dict:
    """Load a checkpoint safely (``weights_only=True``: tensors and plain containers only)."""
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or "spec" not in ckpt or "state_dict" not in ckpt:
        raise ValueError(f"{path} is not an igrl_edu policy checkpoint (expected keys 'spec' and 'state_dict')")
    return ckpt


def policy_from_checkpoint(ckpt: dict) -> GaussianPolicy:
    spec = ckpt["spec"]
    if spec.get("kind") != "GaussianPolicy":
        raise ValueError(f"unknown policy kind {spec.get('kind')!r}; expected 'GaussianPolicy'")
    policy = GaussianPolicy(
        obs_shape=spec["obs_shape"],
        action_low=ckpt["action_low"],
        action_high=ckpt["action_high"],
        arch=spec["arch"],
        hidden=tuple(spec["hidden"]),  # exactly as saved: () is a linear policy
        activation=spec["activation"] or "tanh",  # "" for the CNNs, which have no such choice
        obs_norm=spec["obs_norm"],
    )
    policy.load_state_dict(ckpt["state_dict"])
    return policy


def load_policy(path: PathLike) -> GaussianPolicy:
    """Rebuild the policy saved at ``path`` (its architecture comes from the file)."""
    return policy_from_checkpoint(read_checkpoint(path))


def describe(spec: dict) -> str:
    hidden = f", hidden={spec.get('hidden')}" if spec.get("arch") == "mlp" else ""
    return f"{spec.get('arch')} (obs_shape={spec.get('obs_shape')}, act_dim={spec.get('act_dim')}{hidden}, obs_norm={spec.get('obs_norm')})"


def copy_weights(source: Union[GaussianPolicy, dict, PathLike], target: GaussianPolicy) -> GaussianPolicy:
    """Load the weights of ``source`` (a policy, a checkpoint dict or a path) into ``target``.

    Raises ``ArchitectureMismatchError`` naming both architectures when they differ.
    """
    if isinstance(source, GaussianPolicy):
        ckpt = checkpoint(source)
    elif isinstance(source, dict):
        ckpt = source
    else:
        ckpt = read_checkpoint(source)
    if ckpt["spec"] != target.spec:
        raise ArchitectureMismatchError(
            f"cannot load weights of a {describe(ckpt['spec'])} policy into a {describe(target.spec)} policy: "
            "the architectures must be identical"
        )
    target.load_state_dict(ckpt["state_dict"])
    return target
