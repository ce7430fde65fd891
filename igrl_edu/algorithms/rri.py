"""Reward-Reinforced Imitator (paper Sec. 3.2): PPO started from the imitation policy's weights.

    theta_IL <- Algorithm 1 on expert demonstrations
    pi_theta_0 <- pi_theta_IL          (the two networks must be identical)
    PPO (ppo.py) from pi_theta_0

The paper could not test RRI on Fake CARLA ("no room for improvement" after cloning); the
lessons run it on the car world's lane task, where cloning is brittle.

Freezing (paper Sec. 6.1). PPO limits each update, not the whole run, so RL can drift far
from the clone. The paper suggests freezing part of the network so the agent never forgets
the whole IL policy: ``RRIConfig.freeze`` names layers (``policy.layer_names()``) whose
weights PPO leaves at their cloned values, e.g. ``("body.net.0",)`` for the first layer.

The value function starts fresh (the clone has none). ``value_warmup_epochs`` first trains
only the value on the clone's own rollouts, so that the first policy updates are not driven
by a random critic's advantages.
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Optional, Sequence, Union


from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.rollout import EnvLike, make_vector_env, policy_for
from igrl_edu.algorithms.training import TrainResult, check_integers
from igrl_edu.policies import GaussianPolicy, copy_weights, make_value


@dataclass(frozen=True)
class RRIConfig(ppo.PPOConfig):
    """PPO's hyperparameters plus what to freeze and how long to warm up the critic."""

    freeze: Sequence[str] = ()  # layers of pi_theta kept at their cloned weights (Sec. 6.1)
    value_warmup_epochs: int = 0  # epochs that train only V before the policy moves
    init_log_std: Optional[float] = None  # reset log sigma to this value; None keeps the clone's

    def __post_init__(self):
        super().__post_init__()
        object.__setattr__(self, "freeze", tuple(self.freeze))
        check_integers(self, ("value_warmup_epochs",), minimum=0)

    def ppo_config(self, **overrides) -> ppo.PPOConfig:
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(ppo.PPOConfig)}
        fields["init_log_std"] = -0.5 if self.init_log_std is None else self.init_log_std
        fields.update(overrides)
        return ppo.PPOConfig(**fields)


def freeze_layers(policy: GaussianPolicy, names: Sequence[str]) -> list:
    """Stop gradients for the named layers; return the names of the parameters frozen."""
    known = policy.layer_names()
    frozen = []
    for name in names:
        if name not in known:
            raise ValueError(f"no layer {name!r} in the policy; its layers are {known}")
        for pname, p in policy.named_parameters():
            if pname.startswith(name + "."):
                p.requires_grad_(False)
                frozen.append(pname)
    return frozen


def train(
    env: EnvLike,
    il_policy: Union[GaussianPolicy, dict, str],
    config: RRIConfig = RRIConfig(),
    env_kwargs: Optional[dict] = None,
    quiet: bool = False,
    desc: str = "RRI",
) -> TrainResult:
    """PPO from the weights of ``il_policy`` (a policy, a checkpoint dict or a path).

    The PPO policy is built from ``config`` for ``env`` and the clone's weights are copied
    into it: an ``ArchitectureMismatchError`` names both architectures if they differ.
    """
    venv = make_vector_env(env, config.num_envs, env_kwargs)
    policy = policy_for(venv, config, init_log_std=0.0)  # every weight, log sigma too, comes from the clone below
    source = copy.deepcopy(il_policy) if isinstance(il_policy, GaussianPolicy) else il_policy
    copy_weights(source, policy)  # pi_theta_0 = pi_theta_IL
    if config.init_log_std is not None:
        policy.log_std.data.fill_(config.init_log_std)
    value_fn = make_value(policy)
    if config.value_warmup_epochs:
        # Train only the critic: freeze every policy parameter, then release them below.
        for p in policy.parameters():
            p.requires_grad_(False)
        warm = ppo.train(
            venv, config.ppo_config(epochs=config.value_warmup_epochs), policy=policy,
            value_fn=value_fn, quiet=quiet, desc=f"{desc} value warm-up",
        )
        for p in policy.parameters():
            p.requires_grad_(True)
        value_fn = warm.value_fn
    freeze_layers(policy, config.freeze)
    result = ppo.train(venv, config.ppo_config(), policy=policy, value_fn=value_fn, quiet=quiet, desc=desc)
    result.config = config
    if isinstance(env, str):  # close only what we opened
        venv.close()
    return result
