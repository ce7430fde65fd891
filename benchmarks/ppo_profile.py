"""Where PPO's time goes: a breakdown of one training call into the parts of a PPO step.

    python benchmarks/ppo_profile.py            # CarWorld, Pendulum (ppo_vs_sb3's settings), Fake CARLA quick
    python benchmarks/ppo_profile.py --env Pendulum-v1 --epochs 3

The functions that do each part are wrapped, for the length of one ``ppo.train`` call, by
timers that keep their own (exclusive) time: a function's time minus that of the timed
functions it calls. Each timed function counts towards one part, the part depending on
whether it runs during collection or during the update. The table gives microseconds per env
step and the share of the training call's wall time, and the same call untimed, to show what
the timers cost (about a microsecond per timed call).

Parts:
  collection: the env step (the vector env's ``step``, wrappers and info merging included),
  the policy and value forward passes, the distribution, sample and log-prob, and the
  bookkeeping of the runner and the buffer (the rest of ``RolloutBuffer.collect``).
  update: minibatch indexing (the shuffle and ``Batch`` indexing), the policy and value
  forward passes, log-prob, entropy and distribution construction, the loss arithmetic (the
  rest of ``ppo_losses``), backward, the optimizer (zero_grad, grad-norm clip, Adam), and the
  Python overhead of ``update`` itself (its loop and the statistics it keeps).
  other: the rest of ``train`` (GAE, the history row, the per-epoch snapshot, set-up).

Everything runs in one process with ``torch.set_num_threads(1)``; the numbers are one run's,
on a machine that may be shared: compare parts within a table, not tables across runs.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import sys
import time

import torch

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO_ROOT not in sys.path:
    sys.path.insert(0, REPO_ROOT)

import gymnasium as gym  # noqa: E402
import igrl_edu  # noqa: E402,F401
from igrl_edu.algorithms import ppo, rollout, runner  # noqa: E402
from igrl_edu.policies import gaussian  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ppo_vs_sb3 import SETTINGS  # noqa: E402

from igrl_edu.envs import FAKE_CARLA_ID  # noqa: E402
from igrl_edu.experiments import paper_fake_carla  # noqa: E402

FAKE_CARLA_QUICK = "FakeCarla-quick"  # the Fake CARLA quick preset's PPO run (3x11x25 images, small CNN, 10 envs)
DEFAULT_EPOCHS = {"igrl_edu/CarWorld-v0": 10, "Pendulum-v1": 3, FAKE_CARLA_QUICK: 5}

def _optional(module: str, owner: str, name: str) -> list:
    """[(class, method)] where this version of the code has the module and the class, else []."""
    import importlib

    try:
        return [(getattr(importlib.import_module(module), owner), name)]
    except (ImportError, AttributeError):
        return []


#: (part during collection, part during the update) -> the functions timed as that part. A
#: function that this version of the code does not have is skipped, so that the same table
#: profiles older versions too.
PARTS = {
    ("env step", "env step"): [(gym.vector.SyncVectorEnv, "step"),
                               *_optional("igrl_edu.envs.vector", "SameStepSyncVectorEnv", "step"),
                               *_optional("igrl_edu.envs.car_world_vector", "CarWorldVectorEnv", "step"),
                               *_optional("igrl_edu.envs.vector_frames", "VectorCameraFrames", "step")],
    ("bookkeeping (runner, buffer)", "Python overhead of update"): [
        (rollout.RolloutBuffer, "collect"), (runner.Runner, "run"), (runner.Runner, "policy_input"),
        (rollout.RolloutBuffer, "add")],
    ("distribution, sample, log-prob", "distribution, log-prob, entropy"): [
        (runner.PolicyActor, "__call__"), (gaussian.GaussianPolicy, "sample"), (gaussian.GaussianPolicy, "draw"),
        (gaussian.GaussianPolicy, "distribution"), (gaussian.GaussianPolicy, "log_prob"),
        (gaussian.GaussianPolicy, "std_like"), (gaussian.GaussianPolicy, "clip"), (rollout, "epoch_log_probs"),
        (ppo, "gaussian_log_prob"), (ppo, "gaussian_entropy"), (rollout, "gaussian_log_prob"),
        (torch.distributions.Independent, "log_prob"), (torch.distributions.Independent, "entropy"),
        (torch.distributions.Independent, "sample")],
    ("policy and value forward", "policy and value forward"): [
        (gaussian.GaussianPolicy, "forward"), (gaussian.ValueFunction, "forward"), (gaussian.RunningNorm, "forward"),
        (rollout, "epoch_values")],
    ("-", "minibatch indexing"): [(rollout.Batch, "__getitem__"), (rollout.Batch, "minibatches")],
    ("-", "loss arithmetic"): [(ppo, "ppo_losses")],
    ("-", "backward"): [(torch.Tensor, "backward")],
    ("-", "optimizer (zero_grad, clip, Adam)"): [
        (torch.optim.Adam, "step"), (torch.optim.Optimizer, "zero_grad"), (torch.nn.utils, "clip_grad_norm_"),
        (ppo, "clip_grad_norm")],
}
COLLECTION_PARTS = ["env step", "policy and value forward", "distribution, sample, log-prob",
                    "bookkeeping (runner, buffer)"]
UPDATE_PARTS = ["minibatch indexing", "policy and value forward", "distribution, log-prob, entropy",
                "loss arithmetic", "backward", "optimizer (zero_grad, clip, Adam)", "Python overhead of update"]


class Profile:
    """Exclusive time per (phase, part) of the wrapped functions."""

    def __init__(self):
        self.stack = []  # [start, time spent in timed callees]
        self.totals = {}
        self.phase = "other"

    def wrap(self, fn, parts, phase=None):
        prof = self

        def timed(*args, **kwargs):
            outer = prof.phase
            if phase is not None:
                prof.phase = phase
            part = parts[0] if prof.phase == "collection" else parts[1]
            prof.stack.append([time.perf_counter(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                start, inner = prof.stack.pop()
                spent = time.perf_counter() - start
                key = (prof.phase, part)
                prof.totals[key] = prof.totals.get(key, 0.0) + spent - inner
                if prof.stack:
                    prof.stack[-1][1] += spent
                prof.phase = outer

        return timed

    @contextlib.contextmanager
    def installed(self):
        saved = []
        for parts, functions in PARTS.items():
            for owner, name in functions:
                if owner is None or name not in vars(owner):
                    continue  # this version of the code has no such function
                fn = vars(owner)[name]
                phase = "collection" if (owner, name) == (rollout.RolloutBuffer, "collect") else None
                saved.append((owner, name, fn))
                setattr(owner, name, self.wrap(fn, parts, phase))
        update_fn = self.wrap(ppo.update, ("Python overhead of update", "Python overhead of update"), "update")
        try:
            yield update_fn
        finally:
            for owner, name, fn in saved:
                setattr(owner, name, fn)


def run_for(name: str, epochs: int):
    """(env id, PPOConfig, env_kwargs) of the run called ``name``."""
    if name == FAKE_CARLA_QUICK:
        preset = paper_fake_carla.PRESETS["quick"]
        config = dataclasses.replace(paper_fake_carla.ppo_config(preset, seed=0, device="cpu"), epochs=epochs)
        return FAKE_CARLA_ID, config, paper_fake_carla.env_kwargs(preset)
    return name, ppo.PPOConfig(**{**SETTINGS[name], "epochs": epochs}), None


def profile(name: str, epochs: int) -> None:
    env_id, config, env_kwargs = run_for(name, epochs)
    steps = config.epochs * config.steps_per_epoch
    ppo.train(env_id, dataclasses.replace(config, epochs=1), env_kwargs=env_kwargs, quiet=True)  # warm-up
    start = time.perf_counter()
    ppo.train(env_id, config, env_kwargs=env_kwargs, quiet=True)
    plain = time.perf_counter() - start
    prof = Profile()
    with prof.installed() as update_fn:
        start = time.perf_counter()
        ppo.train(env_id, config, env_kwargs=env_kwargs, quiet=True, update_fn=update_fn)
        timed = time.perf_counter() - start
    print(f"\n### {name}: {epochs} epochs x {config.steps_per_epoch} steps, {config.num_envs} envs "
          f"({config.update_epochs} x {config.steps_per_epoch // config.minibatch_size} minibatches of "
          f"{config.minibatch_size} per epoch)\n")
    print(f"untimed: {1e6 * plain / steps:.0f} us/env step; timed: {1e6 * timed / steps:.0f} us/env step\n")
    print("| phase | part | us per env step | share |")
    print("|---|---|---|---|")
    accounted = 0.0
    for phase, parts in (("collection", COLLECTION_PARTS), ("update", UPDATE_PARTS)):
        subtotal = 0.0
        for part in parts:
            t = prof.totals.get((phase, part), 0.0)
            subtotal += t
            print(f"| {phase} | {part} | {1e6 * t / steps:.1f} | {t / timed:.0%} |")
        print(f"| {phase} | **total** | **{1e6 * subtotal / steps:.1f}** | **{subtotal / timed:.0%}** |")
        accounted += subtotal
    other = timed - accounted
    print(f"| other | GAE, history, snapshot, set-up | {1e6 * other / steps:.1f} | {other / timed:.0%} |")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", nargs="+", default=list(DEFAULT_EPOCHS), choices=list(DEFAULT_EPOCHS))
    p.add_argument("--epochs", type=int, default=None, help="epochs per run (default: 10 CarWorld, 3 Pendulum, 5 Fake CARLA)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    print(f"command: python {' '.join(sys.argv)}; torch {torch.__version__}, threads {torch.get_num_threads()}")
    for env_id in args.env:
        profile(env_id, args.epochs or DEFAULT_EPOCHS[env_id])
    return 0


if __name__ == "__main__":
    sys.exit(main())
