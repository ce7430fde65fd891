"""Does IBRL's policy move? Its first epochs from pixels at every lambda, under each way of clipping PPO's gradients.

    python benchmarks/ibrl_motion.py --epochs 5 --out ibrl_motion.json

IBRL's eq. (6) bonus with the clone's fitted sigma (~0.001 on the brake) is ~10^4 per step at
lambda = 0.05, so its returns, and the value loss (their square), are huge. This script runs the
from-pixels quick preset's IBRL (seed 0, the same clone) for ``--epochs`` epochs at each lambda
of the preset (0.05 and its sweep) with each PPO setting (``clip_grad`` global or separate,
``norm_reward`` off or on), and prints per setting and lambda the median over epochs of: how far
an epoch's update moved the policy's parameters (|theta_{k+1} - theta_k|), the approx. KL, the
policy's and the value's gradient norms before clipping and the policy's clip factor, and the
policy sigma after the last epoch. A policy that "moves" has a step and a KL of the order of PPO
from scratch's (printed first, as the yardstick).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np
import torch

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)

from igrl_edu.algorithms import ibrl, ppo  # noqa: E402
from igrl_edu.experiments.experiment import seeded  # noqa: E402
from igrl_edu.experiments.from_pixels import PRESETS, runs  # noqa: E402

SETTINGS = {
    "global": dict(clip_grad="global"),
    "separate": dict(clip_grad="separate"),
    "global + norm_reward": dict(clip_grad="global", norm_reward=True),
    "separate + norm_reward": dict(clip_grad="separate", norm_reward=True),
}
KEYS = ("policy_step", "approx_kl", "policy_grad_norm", "value_grad_norm", "policy_clip_factor")


def run(preset, lam, changes, epochs, seed, pi_il):
    config = dataclasses.replace(seeded(preset.ppo, seed, "cpu"), epochs=epochs, **changes)
    venv = runs.training_env(preset, config.num_envs)
    try:
        if lam is None:
            result = ppo.train(venv, config, quiet=True)
        else:
            result = ibrl.train(venv, pi_il, ibrl.IBRLConfig(ppo=config, bonus_lambda=lam), quiet=True)
    finally:
        venv.close()
    row = {k: float(np.median(result.column(k))) for k in KEYS}
    row["bonus_per_step"] = float(np.mean(result.column("bonus_per_step")))
    row["sigma"] = [round(v, 4) for v in result.policy.std.tolist()]
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="quick")
    p.add_argument("--out", help="write the table's numbers to this JSON file")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    preset = PRESETS[args.preset]
    pi_il = runs.clone(preset.demos, preset, args.seed, "cpu")
    lambdas = (preset.ibrl.bonus_lambda, *preset.lambda_sweep)
    out = {}
    print(f"| setting | method | policy step / epoch | approx KL | policy grad norm | value grad norm | "
          f"policy clip factor | bonus / step | final sigma |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, changes in SETTINGS.items():
        for lam in (None, *lambdas):
            start = time.perf_counter()
            row = run(preset, lam, changes, args.epochs, args.seed, pi_il)
            row["wall_time"] = time.perf_counter() - start
            label = "PPO from scratch" if lam is None else f"IBRL λ = {lam:g}"
            out[f"{name} | {label}"] = row
            print(f"| {name} | {label} | {row['policy_step']:.3g} | {row['approx_kl']:.3g} | "
                  f"{row['policy_grad_norm']:.3g} | {row['value_grad_norm']:.3g} | {row['policy_clip_factor']:.3g} | "
                  f"{row['bonus_per_step']:.3g} | {row['sigma']} |", flush=True)
            if args.out:
                with open(args.out, "w") as f:
                    json.dump({"epochs": args.epochs, "seed": args.seed, "preset": args.preset, "rows": out}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
