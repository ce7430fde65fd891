"""The one policy interface of the package: a diagonal Gaussian with a state-independent std.

    pi_theta(a | s) = N( mu_theta(s), diag(sigma^2) ),   sigma = exp(log_std)   (a learned vector)

The same class serves the MLP on vector observations and the CNNs on images; only the body
(``igrl_edu.policies.networks``) differs. Every algorithm uses the same five methods:

======================  ==========================================  ======================
method                  returns                                     shape
======================  ==========================================  ======================
``distribution(obs)``   ``torch.distributions.Independent(Normal)``  batch (B,), event (A,)
``log_prob(obs, act)``  log pi(a|s), summed over action components  (B,)
``entropy(obs)``        entropy of pi(.|s)                          (B,)
``mean_action(obs)``    mu(s) clipped to the action box             (B, A)
``act(obs)``            (env action, raw action, logp, mean act.)   (B, A), (B, A), (B,), (B, A)
======================  ==========================================  ======================

Clipping. A Gaussian's samples leave the action box. ``act`` returns both the raw sample and
the sample clipped to the box: the clipped one goes to the environment, the raw one is kept
for log-probabilities (the density of the clipped action is not the Gaussian's). This is the
convention of CleanRL and Stable-Baselines3.
"""
from __future__ import annotations

from typing import NamedTuple, Optional, Sequence

import numpy as np
import torch
from torch import nn
from torch.distributions import Independent, Normal

from igrl_edu.policies.networks import build_body


class RunningNorm(nn.Module):
    """Running mean and variance of observations (Welford / parallel update), as buffers.

    ``forward(obs)`` returns (obs - mean) / sqrt(var + eps), clipped to +-``clip``. The
    statistics are saved with the policy so that evaluation sees the same inputs as training.
    """

    def __init__(self, shape: Sequence[int], clip: float = 10.0, eps: float = 1e-8):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape))
        self.register_buffer("var", torch.ones(shape))
        self.register_buffer("count", torch.tensor(1e-4))
        self.clip, self.eps = clip, eps

    @torch.no_grad()
    def update(self, batch: torch.Tensor) -> None:
        """Fold a batch of shape (B, *shape) into the running statistics."""
        b_mean, b_var, b_count = batch.mean(0), batch.var(0, unbiased=False), batch.shape[0]
        delta, total = b_mean - self.mean, self.count + b_count
        new_mean = self.mean + delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return ((obs - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)


class ActResult(NamedTuple):
    env_action: np.ndarray  # (B, A) clipped to the action box: what the env receives
    raw_action: torch.Tensor  # (B, A) the Gaussian sample: what log-probs are computed on
    logp: torch.Tensor  # (B,) log pi(raw_action | obs)
    mean_action: torch.Tensor  # (B, A) mu(obs) clipped to the box: the deterministic action


def orthogonal_init(module: nn.Module, gain: float = float(np.sqrt(2))) -> None:
    """Orthogonal weights and zero biases for every Linear/Conv layer (PPO implementation detail)."""
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            nn.init.orthogonal_(m.weight, gain)
            nn.init.zeros_(m.bias)


class GaussianPolicy(nn.Module):
    """pi_theta(a|s) = N(mu_theta(s), diag(exp(log_std)^2)).

    Args:
        obs_shape: shape of one observation.
        action_low, action_high: the action box (sequences of length A).
        arch: "mlp" (vector obs), "cil" (the CNN of ref. [4]) or "small_cnn".
        hidden: hidden layer sizes of the MLP (the paper's 4-layer MLP: 3 hidden + head).
        activation: "tanh" or "relu" for the MLP.
        init_log_std: initial log sigma, the same for every action component.
        obs_norm: normalise observations with running statistics (``RunningNorm``).
    """

    def __init__(
        self,
        obs_shape: Sequence[int],
        action_low: Sequence[float],
        action_high: Sequence[float],
        arch: str = "mlp",
        hidden: Sequence[int] = (64, 64, 64),
        activation: str = "tanh",
        init_log_std: float = -0.5,
        obs_norm: bool = False,
    ):
        super().__init__()
        low = np.asarray(action_low, dtype=np.float32)
        high = np.asarray(action_high, dtype=np.float32)
        if low.shape != high.shape or low.ndim != 1:
            raise ValueError(f"action_low and action_high must be 1-D of equal length; got {low.shape}, {high.shape}")
        self.spec = {
            "kind": "GaussianPolicy",
            "arch": arch,
            "obs_shape": [int(d) for d in obs_shape],
            "act_dim": int(low.shape[0]),
            "hidden": [int(h) for h in hidden] if arch == "mlp" else [],
            "activation": activation if arch == "mlp" else "",
            "obs_norm": bool(obs_norm),
        }
        act_dim = int(low.shape[0])
        self.obs_norm = RunningNorm(tuple(obs_shape)) if obs_norm else None
        self.body = build_body(arch, obs_shape, hidden, activation)
        self.mu_head = nn.Linear(self.body.out_dim, act_dim)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))
        self.register_buffer("action_low", torch.as_tensor(low))
        self.register_buffer("action_high", torch.as_tensor(high))
        orthogonal_init(self.body)
        orthogonal_init(self.mu_head, gain=0.01)  # near-zero initial mean: small first actions

    # -- the interface ----------------------------------------------------------------------
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean mu_theta(s), unclipped: (B, *obs_shape) -> (B, A)."""
        if self.obs_norm is not None:
            obs = self.obs_norm(obs)
        return self.mu_head(self.body(obs))

    def distribution(self, obs: torch.Tensor) -> Independent:
        """pi_theta(.|s) for a batch: batch shape (B,), event shape (A,)."""
        mu = self(obs)
        # validate_args=False: the arguments are ours and finite; validation costs a few
        # microseconds per call on the rollout's hot path.
        return Independent(Normal(mu, self.log_std.exp().expand_as(mu), validate_args=False), 1, validate_args=False)

    def log_prob(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """log pi_theta(a|s) of raw (unclipped) actions, shape (B,)."""
        return self.distribution(obs).log_prob(act)

    def entropy(self, obs: torch.Tensor) -> torch.Tensor:
        """Entropy of pi_theta(.|s), shape (B,). State-independent std: the same for every s."""
        return self.distribution(obs).entropy()

    @torch.no_grad()
    def mean_action(self, obs) -> torch.Tensor:
        """The deterministic action mu(s), clipped to the box: (B, A)."""
        return self.clip(self(self.as_tensor(obs)))

    @torch.no_grad()
    def act(self, obs, deterministic: bool = False) -> ActResult:
        """Sample a ~ pi(.|s): (clipped env action as numpy, raw sample, log pi(raw|s), clipped mean)."""
        dist = self.distribution(self.as_tensor(obs))
        raw = dist.mean if deterministic else dist.sample()
        return ActResult(self.clip(raw).cpu().numpy(), raw, dist.log_prob(raw), self.clip(dist.mean))

    # -- helpers ----------------------------------------------------------------------------
    @property
    def std(self) -> torch.Tensor:
        """sigma = exp(log_std), shape (A,)."""
        return self.log_std.exp()

    def clip(self, act: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(act, self.action_high), self.action_low)

    def as_tensor(self, obs) -> torch.Tensor:
        """Observations as a float32 tensor on the policy's device, with a batch dimension."""
        device = self.log_std.device
        t = torch.as_tensor(np.asarray(obs) if not isinstance(obs, torch.Tensor) else obs, dtype=torch.float32, device=device)
        if t.dim() == len(self.spec["obs_shape"]):
            t = t.unsqueeze(0)
        return t

    def layer_names(self) -> list:
        """Names of the parameterised layers, input to output (for freezing in RRI)."""
        names = []
        for name, mod in self.named_modules():
            if isinstance(mod, (nn.Linear, nn.Conv2d, nn.BatchNorm2d)):
                names.append(name)
        return names


class ValueFunction(nn.Module):
    """V_phi(s): a separate network of the same kind as the policy's body, with a linear head."""

    def __init__(
        self,
        obs_shape: Sequence[int],
        arch: str = "mlp",
        hidden: Sequence[int] = (64, 64, 64),
        activation: str = "tanh",
        obs_norm: Optional[RunningNorm] = None,
    ):
        super().__init__()
        self.body = build_body(arch, obs_shape, hidden, activation)
        self.head = nn.Linear(self.body.out_dim, 1)
        # Shared with the policy (not a submodule of the value: saved once, with the policy).
        self._obs_norm = [obs_norm]
        orthogonal_init(self.body)
        orthogonal_init(self.head, gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, *obs_shape) -> (B,)"""
        norm = self._obs_norm[0]
        if norm is not None:
            obs = norm(obs)
        return self.head(self.body(obs)).squeeze(-1)
