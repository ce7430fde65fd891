"""The from-pixels comparison's methods past the paper: a prior IBRL can use, forward-KL guidance, DAgger's other beta.

The paper-form IBRL regularises towards a clone whose sigma is a by-product of its fit: from
400 clean frames the brake's residual is 0 (the expert never brakes there), sigma_IL,brake sits
at the fit's floor, and eq. (6)'s bonus, -lambda KL(pi_theta || pi_IL) in expectation, is
thousands of times the lane reward (per component, lambda [log sigma_IL/sigma_theta +
((mu_theta - mu_IL)^2 + sigma_theta^2) / (2 sigma_IL^2) - 1/2]: it diverges as sigma_IL -> 0).
The methods here keep the clone (the same pi_IL, the same weights, the same 400 frames) and
change what is taken from it:

==================  ===========================================================================
``ibrl_calibrated``  IBRL (eq. 6, the preset's lambda) with sigma_IL set by a rule stated before
                     any run (``calibrated_sigma``): the clone's residual r_j on held-out expert
                     episodes from spawn points it never saw (``PixelPreset.calibration``), and
                     DART's noise of the size of that error, sigma_DART = sqrt(mean_j r_j^2):
                     sigma_IL,j = max(floor_j, sqrt(sigma_DART^2 + r_j^2)), the spread of the
                     actions an expert driving with DART noise executes around the clone
                     (``imitation.calibrated_std``, ``imitation.dart_noise_std``). The held-out
                     episodes are expert labels too, and are counted.
``ibrl_sigma<s>``    IBRL with sigma_IL = s on every component: the sigma_IL sweep, a study of its
                     own (``PixelPreset.sigma_sweep``), not part of the comparison.
``guided_dapg``      guided PPO (guided_ppo.py), DAPG's form: PPO from the clone plus the decaying
                     behaviour-cloning term -log pi_theta(a*|s) on the clone's own frames
                     (forward KL: bounded whatever the clone's sigma).
``guided_kickstart`` guided PPO, Kickstarting's form: the term is the cross-entropy of pi_theta
                     under the clone pi_IL on the learner's own states (``PixelPreset.extra_methods``:
                     run by ``run_method``, not part of the comparison's budget).
``dagger_geometric`` DAgger with Ross et al.'s second schedule beta_i = p^i (p =
                     ``PixelPreset.dagger_beta_decay``): the expert drives part of each round.
==================  ===========================================================================

Every RL method here runs the preset's PPO (the same epochs, steps, network and seed streams
as PPO, RRI and IBRL); guided PPO starts from the clone with log sigma reset as RRI's is.
"""
from __future__ import annotations

import copy
import dataclasses
from typing import Callable

import torch

from igrl_edu.algorithms import guided_ppo, ibrl, imitation
from igrl_edu.algorithms.dagger import DAggerConfig
from igrl_edu.experiments.experiment import seeded
from igrl_edu.experiments.from_pixels.preset import DAGGER_GEOMETRIC, GUIDED_METHODS, IBRL_CALIBRATED, PixelPreset, sigma_of
from igrl_edu.policies import GaussianPolicy
from igrl_edu.seeding import nested_seed

__all__ = ["GUIDED_METHODS", "calibrated_sigma", "calibration_frames", "dagger_config", "extra_labels",
           "with_sigma", "train_rl", "is_guided_rl"]


def calibration_frames(preset: PixelPreset, seed: int) -> imitation.Demonstrations:
    """The held-out expert episodes of ``preset.calibration`` for ``seed``, as the policies see them.

    Their starts come from a stream of their own (``"demonstrations"``, index 1): they share no
    episode with the clone's frames (index 0 is ``DemoSpec.collect``'s own stream of the seed).
    """
    return preset.calibration.collect(nested_seed(seed, "demonstrations", 1), preset.env_kwargs,
                                      preset.vector_wrapper)


@torch.no_grad()
def calibrated_sigma(policy: GaussianPolicy, held_out: imitation.Demonstrations, floor) -> dict:
    """The rule of ``ibrl_calibrated``: sigma_IL,j = max(floor_j, sqrt(sigma_DART^2 + r_j^2)).

    r_j: the clone's RMS residual on ``held_out`` (``imitation.fit_std`` without a floor);
    sigma_DART = ``imitation.dart_noise_std(r)``. Returns {"sigma", "residual", "sigma_dart"}
    (lists, one value per action component, and a float).
    """
    x = policy.normalize(held_out.obs.to(policy.log_std.device))
    residual = imitation.fit_std(policy, x, held_out.act, floor=0.0)
    sigma_dart = imitation.dart_noise_std(residual)
    floor = torch.as_tensor(floor, dtype=residual.dtype, device=residual.device)
    sigma = imitation.calibrated_std(residual, sigma_dart, floor)
    return {"sigma": sigma.tolist(), "residual": residual.tolist(), "sigma_dart": sigma_dart}


def with_sigma(policy: GaussianPolicy, sigma) -> GaussianPolicy:
    """A copy of ``policy`` (same weights, same observation statistics) with sigma = ``sigma`` (a number or (A,))."""
    out = copy.deepcopy(policy)
    sigma = torch.as_tensor(sigma, dtype=out.log_std.dtype, device=out.log_std.device).expand_as(out.log_std)
    if not bool((sigma > 0).all()):
        raise ValueError(f"sigma_IL must be > 0 on every component; got {sigma.tolist()}")
    out.log_std.data.copy_(sigma.log())
    return out


def dagger_config(preset: PixelPreset, method: str) -> DAggerConfig:
    """The preset's DAgger (``dagger``) or the same rounds with beta_i = p^i (``dagger_geometric``)."""
    if method == DAGGER_GEOMETRIC:
        return dataclasses.replace(preset.dagger, beta="geometric", beta_decay=preset.dagger_beta_decay)
    return preset.dagger


def extra_labels(method: str, preset: PixelPreset) -> int:
    """Expert labels a method takes besides the clone's frames: the calibration episodes of ``ibrl_calibrated``."""
    return preset.calibration.pairs if method == IBRL_CALIBRATED else 0


def is_guided_rl(method: str, preset: PixelPreset) -> bool:
    """Whether ``method`` is one of this module's RL methods (``train_rl`` runs it)."""
    return method in (IBRL_CALIBRATED, "guided_dapg", "guided_kickstart") or sigma_of(method) is not None


def train_rl(method: str, venv, pi_il: GaussianPolicy, demos: imitation.Demonstrations, preset: PixelPreset,
             seed: int, device: str, quiet: bool, update_fn: Callable):
    """One run of an RL method of this module on ``venv``: (``TrainResult``, extra JSON-ready fields).

    ``demos``: the clone's own frames (DAPG's demonstrations). ``update_fn``: PPO's minibatch
    loop with the evaluation hook (guided PPO adds its term inside it).
    """
    extra: dict = {}
    if method == IBRL_CALIBRATED or sigma_of(method) is not None:
        if method == IBRL_CALIBRATED:
            rule = calibrated_sigma(pi_il, calibration_frames(preset, seed), preset.imitation.std_floor)
            extra = {"sigma_il": rule["sigma"], "held_out_residual": rule["residual"], "sigma_dart": rule["sigma_dart"]}
        else:
            extra = {"sigma_il": [sigma_of(method)] * int(pi_il.log_std.numel())}
        prior = with_sigma(pi_il, extra["sigma_il"])
        config = dataclasses.replace(preset.ibrl, ppo=seeded(preset.ibrl.ppo, seed, device))
        result = ibrl.train(venv, prior, config, quiet=quiet, desc=method, update_fn=update_fn)
        return result, {"bonus_lambda": config.bonus_lambda, **extra}
    guide = {"guided_dapg": "demos", "guided_kickstart": "teacher"}[method]
    config = dataclasses.replace(preset.guided, ppo=seeded(preset.guided.ppo, seed, device), guide=guide)
    result = guided_ppo.train(venv, config, demos=demos if guide == "demos" else None,
                              teacher=pi_il if guide == "teacher" else None, policy=pi_il, quiet=quiet, desc=method,
                              update_fn=update_fn)
    return result, {"guide": guide, "guide_weight": [h.get("guide_weight") for h in result.history],
                    "guide_loss": [h.get("guide_loss") for h in result.history]}
