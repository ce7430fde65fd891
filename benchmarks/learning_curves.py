"""Learning curves over several seeds, to show that two versions of the code learn alike.

    python benchmarks/learning_curves.py --save new.json              # this checkout
    python benchmarks/learning_curves.py --save old.json              # the same script in a checkout of the other version
    python benchmarks/learning_curves.py --compare old.json new.json

Two settings of one checkout: ``--ppo FIELD=VALUE`` (repeatable) sets a ``PPOConfig`` field in
every task's run, e.g. ``--save global.json --ppo clip_grad='"global"'`` beside ``--save
separate.json`` (values are read as JSON, else kept as text: ``--ppo clip_grad=global`` works too).

Saving into a file that exists goes on from the seeds it holds (``--seeds 8`` after a run of 4
runs seeds 4 to 7).

Where a change alters float rounding (a fused optimizer kernel, a matrix product of another
batch size), the same seed no longer gives the same numbers: after a few updates the runs
drift apart as two seeds do. What must not change is the learning itself. This script runs
PPO with the settings of ``ppo_vs_sb3.py`` (CarWorld: 100 epochs of 1000 steps; Pendulum-v1:
``--pendulum-epochs`` updates of 4096 steps), the Fake CARLA quick preset
(``--fake-carla-epochs`` epochs) and the from-pixels lane task (the quick preset's PPO from
scratch, 8 cars, 2 camera frames of 3x16x32, the small CNN; ``--pixel-epochs`` epochs of 1000
steps) for ``--seeds`` seeds, and keeps each run's curve (reward per step per epoch; Pendulum:
the mean return of the episodes that ended in each epoch). A MuJoCo task held out from the
package's own, Hopper-v5 (``--tasks hopper``; needs ``pip install "gymnasium[mujoco]"``, a
benchmark-only dependency), runs with CleanRL's continuous-PPO settings (2048 steps per update,
10 passes of minibatches of 64, lr 3e-4, observation normalisation, a 64-64 MLP) for
``--hopper-epochs`` updates; its curve is the mean return of the episodes that ended in each
update.

``--compare`` prints, per task, the two versions' mean +- standard deviation over seeds at a
few epochs and at the end, and the difference of the means in units of its standard error
(Welch's t): |t| well under 2 at every epoch shown means the two versions are equal within
seed noise.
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
if REPO_ROOT not in sys.path and not os.environ.get("PYTHONPATH"):  # PYTHONPATH picks another checkout
    sys.path.insert(0, REPO_ROOT)

import igrl_edu  # noqa: E402,F401
from igrl_edu.algorithms import ppo  # noqa: E402
from igrl_edu.algorithms.config import NetworkConfig  # noqa: E402
from igrl_edu.envs import CAR_WORLD_ID, FAKE_CARLA_ID  # noqa: E402

#: The settings of benchmarks/ppo_vs_sb3.py (repeated here so that this file runs in older checkouts).
CARWORLD = dict(epochs=100, steps_per_epoch=1000, num_envs=4, lr=1e-3)
PENDULUM = dict(steps_per_epoch=4096, num_envs=4, lr=1e-3, gamma=0.9, gae_lambda=0.95, update_epochs=10,
                minibatch_size=64, clip_eps=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5)
#: CleanRL's ppo_continuous_action.py settings for MuJoCo (its reward normalisation is PPOConfig.norm_reward).
HOPPER = dict(steps_per_epoch=2048, num_envs=1, lr=3e-4, gamma=0.99, gae_lambda=0.95, update_epochs=10,
              minibatch_size=64, clip_eps=0.2, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5, anneal_lr=True)


def curve(result, key: str) -> list:
    return [float(row[key]) for row in result.history]


def ppo_changes(pairs) -> dict:
    """``["clip_grad=global", "norm_reward=true"]`` -> {"clip_grad": "global", "norm_reward": True}."""
    out = {}
    for pair in pairs or ():
        key, _, text = pair.partition("=")
        try:
            out[key] = json.loads(text)
        except json.JSONDecodeError:
            out[key] = text
    return out


def run(task: str, seed: int, args) -> list:
    changes = ppo_changes(args.ppo)
    if task == "carworld":
        config = ppo.PPOConfig(**{**CARWORLD, "epochs": args.carworld_epochs, **changes}, seed=seed)
        result = ppo.train(CAR_WORLD_ID, config, quiet=True)
        return curve(result, "reward_per_step")
    if task == "pendulum":
        config = ppo.PPOConfig(**{**PENDULUM, **changes}, epochs=args.pendulum_epochs, seed=seed,
                               network=NetworkConfig(hidden=(64, 64), init_log_std=0.0))
        return curve(ppo.train("Pendulum-v1", config, quiet=True), "episode_return")
    if task == "hopper":
        config = ppo.PPOConfig(**{**HOPPER, **changes}, epochs=args.hopper_epochs, seed=seed,
                               network=NetworkConfig(hidden=(64, 64), init_log_std=0.0, obs_norm=True))
        return curve(ppo.train("Hopper-v5", config, quiet=True), "episode_return")
    if task == "pixel-lane":
        presets, pixels = pixel_task()
        preset = presets["quick"]
        config = dataclasses.replace(pixels.ppo_config(preset, seed, "cpu"), epochs=args.pixel_epochs,
                                     **changes)
        return curve(ppo.train(pixels.training_env(preset, config.num_envs), config, quiet=True), "reward_per_step")
    try:
        from igrl_edu.experiments import paper_fake_carla
    except ImportError:  # the older layout
        from igrl_edu.experiments import fake_carla as paper_fake_carla
    preset = paper_fake_carla.PRESETS["quick"]
    config = dataclasses.replace(paper_fake_carla.ppo_config(preset, seed, "cpu"), epochs=args.fake_carla_epochs,
                                 **changes)
    return curve(ppo.train(FAKE_CARLA_ID, config, env_kwargs=paper_fake_carla.env_kwargs(preset), quiet=True),
                 "reward_per_step")


def pixel_task():
    """(presets, the module with ``training_env`` and ``ppo_config``) of the from-pixels study, in either layout."""
    try:
        from igrl_edu.experiments.from_pixels import preset, runs
        return preset.PRESETS, runs
    except ImportError:  # before the experiments were split into packages
        from igrl_edu.experiments import pixels
        return pixels.PRESETS, pixels


def compare(paths) -> None:
    runs = []
    for path in paths:
        with open(path) as f:
            runs.append(json.load(f))
    a, b = runs
    print(f"A = {paths[0]} ({a.get('version', '?')}), B = {paths[1]} ({b.get('version', '?')})\n")
    print("| task | epoch | A: mean +- sd | B: mean +- sd | seeds A / B | Welch t |")
    print("|---|---|---|---|---|---|")
    for task in a["curves"]:
        if task not in b["curves"]:
            continue
        ca, cb = np.array(a["curves"][task]), np.array(b["curves"][task])  # (seeds, epochs)
        n = min(ca.shape[1], cb.shape[1])
        epochs = sorted({0, n // 4, n // 2, 3 * n // 4, n - 1})
        worst = 0.0
        for e in range(n):
            t = welch_t(ca[:, e], cb[:, e])
            if np.isfinite(t):
                worst = max(worst, abs(t))
            if e in epochs:
                print(f"| {task} | {e + 1} | {np.nanmean(ca[:, e]):.3f} +- {np.nanstd(ca[:, e], ddof=1):.3f} | "
                      f"{np.nanmean(cb[:, e]):.3f} +- {np.nanstd(cb[:, e], ddof=1):.3f} | {len(ca)} / {len(cb)} | {t:+.2f} |")
        last = slice(max(0, n - 10), n)  # the last 10 epochs, averaged per seed
        la, lb = np.nanmean(ca[:, last], 1), np.nanmean(cb[:, last], 1)
        t = welch_t(la, lb)
        print(f"| {task} | last 10, mean | {la.mean():.3f} +- {la.std(ddof=1):.3f} | "
              f"{lb.mean():.3f} +- {lb.std(ddof=1):.3f} | {len(ca)} / {len(cb)} | {t:+.2f} |")
        print(f"| {task} | largest \\|t\\| over all {n} epochs | | | | {worst:.2f} |")


def welch_t(x, y) -> float:
    """(mean y - mean x) / its standard error; NaN entries (an epoch in which no episode ended) left out."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if len(x) < 2 or len(y) < 2:
        return float("nan")
    se = np.sqrt(x.var(ddof=1) / len(x) + y.var(ddof=1) / len(y))
    return float((y.mean() - x.mean()) / se) if se > 0 else 0.0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--save", help="run the tasks and write their curves to this JSON file")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"), help="compare two saved files")
    p.add_argument("--tasks", nargs="+", default=["carworld", "pendulum", "fake-carla", "pixel-lane"],
                   choices=["carworld", "pendulum", "fake-carla", "pixel-lane", "hopper"])
    p.add_argument("--seeds", type=int, default=4, help="seeds 0..N-1 (default 4)")
    p.add_argument("--pendulum-epochs", type=int, default=25, help="Pendulum updates of 4096 steps (default 25)")
    p.add_argument("--fake-carla-epochs", type=int, default=60, help="Fake CARLA quick epochs (default 60)")
    p.add_argument("--pixel-epochs", type=int, default=20, help="from-pixels lane task epochs of 1000 steps (default 20)")
    p.add_argument("--carworld-epochs", type=int, default=100, help="CarWorld epochs of 1000 steps (default 100)")
    p.add_argument("--hopper-epochs", type=int, default=50, help="Hopper-v5 updates of 2048 steps (default 50)")
    p.add_argument("--ppo", action="append", metavar="FIELD=VALUE", help="set a PPOConfig field in every run")
    p.add_argument("--version", default="", help="a label kept in the file (e.g. the commit)")
    args = p.parse_args(argv)
    if args.compare:
        compare(args.compare)
        return 0
    if not args.save:
        p.error("give --save FILE or --compare A B")
    torch.set_num_threads(1)
    out = {"version": args.version, "settings": vars(args), "curves": {}}
    if os.path.exists(args.save):  # go on: the seeds already in the file are kept, not run again
        with open(args.save) as f:
            out["curves"] = json.load(f)["curves"]
    for task in args.tasks:
        out["curves"].setdefault(task, [])
        for seed in range(len(out["curves"][task]), args.seeds):
            start = time.perf_counter()
            out["curves"][task].append(run(task, seed, args))
            print(f"{task} seed {seed}: last {out['curves'][task][-1][-1]:.3f} ({time.perf_counter() - start:.0f} s)", flush=True)
            with open(args.save, "w") as f:
                json.dump(out, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
