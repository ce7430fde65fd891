"""The from-pixels clone's sigma by each rule, and the eq. (6) bonus scale each one gives.

For the quick preset of ``igrl_edu.experiments.from_pixels`` (camera frames, the small CNN), one
clone per (rule, seed):

- ``today``: the preset's clone, 2 clean expert episodes from spawn point 0, sigma = RMS
  residual on 10 % random held-out pairs (``std="fit"``, ``val_split="pairs"``).
- ``episode``: the same demonstrations, sigma fitted on a third clean episode from spawn point
  0 (another seed): the residual where the clone has seen the road.
- ``other_spawns``: sigma fitted on clean episodes from spawn points 3, 6 and 9: the residual
  on stretches of road the clone has not seen.
- ``dart_<s>``: 2 episodes from spawn point 0 driven with DART noise s (labels clean), sigma by
  the calibrated rule sqrt(s^2 + r_j^2), r_j on held-out DART episodes from spawn points 3, 6, 9.

For each clone: its route completion as a driver (``--drive``: the comparison's 12 evaluation
episodes), sigma per component, and the eq. (6) bonus a fresh pi_theta would be paid
(the preset's PPO network, sigma_theta = exp(-0.5)), in closed form per component,
E_{a ~ pi_theta}[lambda (log pi_IL - log pi_theta)] = -lambda KL(pi_theta || pi_IL), averaged
over 1,000 states of that pi_theta's own rollout (8 cars), and by Monte Carlo through
``ibrl.ImitationBonus`` on the same rollout's sampled actions.

    OMP_NUM_THREADS=1 python tools/calibrated_sigma.py --seeds 0 1 2
"""
from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np
import torch

from igrl_edu.algorithms import ibrl, imitation
from igrl_edu.algorithms.rollout import collect_rollout
from igrl_edu.algorithms.training import policy_for, seed_everything
from igrl_edu.experiments.experiment import seeded
from igrl_edu.experiments.from_pixels.preset import PRESETS
from igrl_edu.experiments.from_pixels.runs import evaluate, expert_distances, training_env
from igrl_edu.experiments.lane_task import expert_demonstrations

LAMBDA = 0.05  # eq. (6), the paper's
HELD_OUT_SPAWNS = (3, 6, 9)


def demos(preset, n, spawns, seed, noise=0.0):
    return expert_demonstrations(n, spawns, seed, noise, env_kwargs=preset.env_kwargs, wrapper=preset.vector_wrapper)


def kl_per_component(mu_t, std_t, mu_il, std_il):
    """KL(N(mu_t, std_t^2) || N(mu_il, std_il^2)) per component, (B, A)."""
    return torch.log(std_il / std_t) + (std_t**2 + (mu_t - mu_il) ** 2) / (2 * std_il**2) - 0.5


def bonus_scale(clone, rollout, theta) -> dict:
    with torch.no_grad():
        x = rollout.obs.flatten(0, 1)
        mu_t, std_t = theta(x), theta.std
        mu_il = clone(clone.normalize(x))
        kl = kl_per_component(mu_t, std_t, mu_il, clone.std).mean(0)  # (A,)
        mc = ibrl.ImitationBonus(clone, LAMBDA)(x, rollout.act.flatten(0, 1), rollout.logp.flatten()).mean()
    return {"bonus_closed_form": float(-LAMBDA * kl.sum()), "bonus_per_component": (-LAMBDA * kl).tolist(),
            "bonus_monte_carlo": float(mc)}


def run(seed: int, preset_name: str = "quick", dart=(0.1, 0.2, 0.3), drive: bool = False) -> list:
    preset = PRESETS[preset_name]
    torch.set_num_threads(1)
    il = seeded(preset.imitation, seed, "cpu")
    spec = preset.demos
    train = demos(preset, spec.n_episodes, spec.spawn_points, seed)
    same = demos(preset, 1, spec.spawn_points, seed + 1000)
    other = demos(preset, len(HELD_OUT_SPAWNS), HELD_OUT_SPAWNS, seed + 2000)
    clones = {
        "today": imitation.train(train, il, quiet=True).policy,
        "episode": imitation.train(train, il, quiet=True, held_out=same).policy,
        "other_spawns": imitation.train(train, il, quiet=True, held_out=other).policy,
    }
    for s in dart:
        noisy = demos(preset, spec.n_episodes, spec.spawn_points, seed, s)
        noisy_held = demos(preset, len(HELD_OUT_SPAWNS), HELD_OUT_SPAWNS, seed + 2000, s)
        clones[f"dart_{s:g}"] = imitation.train(noisy, dataclasses.replace(il, std="calibrated"), quiet=True,
                                                held_out=noisy_held).policy
    # a fresh pi_theta, as the preset's PPO starts, and 1,000 steps of its own rollout
    venv = training_env(preset, preset.ppo.num_envs)
    try:
        seed_everything(seed)
        theta = policy_for(venv, preset.ppo.network)
        rollout = collect_rollout(venv, theta, preset.ppo.steps_per_epoch // preset.ppo.num_envs, seed=seed,
                                  num_envs=preset.ppo.num_envs)
    finally:
        venv.close()
    rows = []
    for rule, clone in clones.items():
        row = {"seed": seed, "rule": rule, "sigma": clone.std.tolist(), **bonus_scale(clone, rollout, theta),
               "reward_per_step": float(rollout.rew.mean())}
        if drive:
            distance = np.asarray(evaluate(clone, preset)["distance"], dtype=float)
            row["route_completion"] = float(np.minimum(1.0, distance / expert_distances(preset)).mean())
        rows.append(row)
        print(rule, seed, np.round(row["sigma"], 3), f"bonus {row['bonus_closed_form']:.3g} (MC {row['bonus_monte_carlo']:.3g})",
              np.round(row["bonus_per_component"], 3), f"route {row.get('route_completion', float('nan')):.2f}")
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--out", default=None, help="write the rows as JSON here")
    parser.add_argument("--drive", action="store_true", help="also evaluate each clone as a driver")
    args = parser.parse_args(argv)
    rows = [row for seed in args.seeds for row in run(seed, drive=args.drive)]
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f)


if __name__ == "__main__":
    main()
