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
by a random critic's advantages. Warm-up and RL are one PPO run: one seed stream, fresh data
in every epoch, and the warm-up's env steps count in the budget.

The actor's warm-up (PIRLNav, Ramrakhya et al. 2023: a critic-only phase, then the actor's
learning rate rises linearly from 0). With ``actor_warmup_epochs = W`` the actor's eta in RL
epoch j is eta * min(1, (j + 1) / (W + 1)) (``ppo.actor_lr_factor``), the critic's stays eta:
the first policy steps, taken on a critic that has just learnt, are small ones. PIRLNav ramps
over updates; we ramp per epoch, so that the schedule is one number per history row::

    epoch            value warm-up (V only)   | RL epochs j = 0, 1, 2, ...
    eta of the actor 0 ... 0                  | eta/(W+1), 2 eta/(W+1), ..., eta, eta, ...

The spread. The clone's sigma is the RMS residual of its mean on held-out demonstrations
(imitation.py): the right density for IBRL's eq. (6), but often far too small to explore
with (a clean expert is matched to a few millimetres of steering). ``init_log_std`` resets it
for RL; None keeps the clone's.

If the clone normalises its observations, RRI keeps the clone's statistics fixed: moving them
would change the function that was cloned.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence, Union

from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.config import check_config, check_instance, check_int, check_names, check_real
from igrl_edu.algorithms.env_adapters import EnvLike, check_policy_fits, make_vector_env
from igrl_edu.algorithms.training import TrainResult, policy_for
from igrl_edu.policies import GaussianPolicy, copy_weights, load_policy


@dataclass(frozen=True)
class RRIConfig:
    """PPO's hyperparameters, what to freeze, the critic's and the actor's warm-ups and the initial spread."""

    ppo: ppo.PPOConfig = field(default_factory=ppo.PPOConfig)  # the PPO run (K = ppo.epochs after the warm-up)
    freeze: Sequence[str] = ()  # layers of pi_theta kept at their cloned weights (Sec. 6.1)
    value_warmup_epochs: int = 0  # epochs that train only V before the policy moves
    actor_warmup_epochs: int = 0  # W: RL epochs over which the actor's eta rises linearly from 0 (PIRLNav)
    init_log_std: Optional[float] = None  # reset log sigma to this value; None keeps the clone's

    def __post_init__(self):
        check_instance(self, "ppo", ppo.PPOConfig)
        check_names(self, "freeze")
        check_int(self, "value_warmup_epochs", 0)
        check_int(self, "actor_warmup_epochs", 0)
        check_real(self, "init_log_std", -20.0, 2.0, optional=True)

    @property
    def seed(self) -> int:
        return self.ppo.seed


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
    il_policy: Union[GaussianPolicy, dict, str, os.PathLike],
    config: RRIConfig = RRIConfig(),
    env_kwargs: Optional[dict] = None,
    quiet: bool = False,
    desc: str = "RRI",
    *,
    resume: Optional[dict] = None,
    update_fn: Callable = ppo.update,
) -> TrainResult:
    """PPO from the weights of ``il_policy`` (a policy, a checkpoint dict or a ``policy.pt`` path).

    The PPO policy is built from ``config.ppo.network`` for ``env`` and the clone's weights are
    copied into it: an ``ArchitectureMismatchError`` names both architectures if they differ.
    ``il_policy`` itself is not changed. The returned policy has every layer trainable again.
    ``resume``: a snapshot of an interrupted run with the same clone and config (``ppo.train``).
    ``update_fn`` is PPO's minibatch loop (``ppo.train``'s argument of that name).
    """
    check_config(config, RRIConfig, "rri.train")
    venv = make_vector_env(env, config.ppo.num_envs, env_kwargs)
    try:
        source = load_policy(il_policy) if isinstance(il_policy, (str, os.PathLike)) else il_policy
        if not isinstance(source, dict):  # a policy (anything else is named in the error); copy_weights checks a dict
            check_policy_fits(source, venv, "the imitation policy")
        policy = policy_for(venv, config.ppo.network, init_log_std=0.0)  # every weight comes from the clone below
        copy_weights(source, policy)  # pi_theta_0 = pi_theta_IL
        if config.init_log_std is not None:
            policy.log_std.data.fill_(config.init_log_std)
        freeze_layers(policy, config.freeze)
        result = ppo.train(
            venv, config.ppo, policy=policy, quiet=quiet, desc=desc,
            value_warmup_epochs=config.value_warmup_epochs, actor_warmup_epochs=config.actor_warmup_epochs,
            update_obs_norm=False, resume=resume,
            update_fn=update_fn,
        )
    finally:
        if isinstance(env, str):  # close only what we opened
            venv.close()
    for p in result.policy.parameters():  # frozen for this run only
        p.requires_grad_(True)
    result.config = config
    return result
