"""Where PPO's time goes: a breakdown of one training call into the parts of a PPO step.

    python benchmarks/ppo_profile.py            # CarWorld, Pendulum (ppo_vs_sb3's settings), Fake CARLA quick
    python benchmarks/ppo_profile.py --env pixels-quick    # the from-pixels quick preset's PPO (8 cars, small CNN)
    python benchmarks/ppo_profile.py --env Pendulum-v1 --epochs 3
    python benchmarks/ppo_profile.py --env pixels-quick --against ../old-checkout --pairs 5

``--against DIR`` times the untimed training call of this checkout and of the package in DIR
(another checkout, before a change) in alternating subprocesses, ``--pairs`` times, and prints
each one's wall and CPU time per env step and the median of the paired ratios (the other's
time over this one's: > 1 means this checkout is faster).

The functions that do each part are wrapped, for the length of one ``ppo.train`` call, by
timers that keep their own (exclusive) time: a function's time minus that of the timed
functions it calls. Each timed function counts towards one part, in the phase it runs in:
collection (``RolloutBuffer.collect`` stepping the envs), after the epoch (the batched passes
that give V(x_t), log pi(a_t|x_t) and the clipped means of the whole epoch) and the update. The
table gives microseconds per env step and the share of the training call's wall time, and the
same call untimed, to show what the timers cost (about a microsecond per timed call).

Parts:
  env: the physics (pymunk and the tyre arithmetic), the camera images, the frame stack, and
  the rest of the env step (where the car is on the road, the reward, infos, wrappers, the
  vector env); the policy and value forward passes; the distribution, sample, log-prob and
  entropy; bookkeeping (the runner, the buffer, the update loop's own Python); minibatch
  indexing; the loss arithmetic (the rest of ``ppo_losses``); backward; the optimizer
  (zero_grad, grad-norm clip, Adam). Other: the rest of ``train`` (GAE, the history row, the
  per-epoch snapshot, set-up).

The same script profiles older versions of the package (run it with ``PYTHONPATH`` set to
their checkout): a timed function that a version does not have is skipped.

Everything runs in one process with ``torch.set_num_threads(1)``; the numbers are one run's,
on a machine that may be shared: compare parts within a table, not tables across runs.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import os
import sys
import time

import torch

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO_ROOT not in sys.path and not os.environ.get("PYTHONPATH"):  # PYTHONPATH picks another checkout
    sys.path.insert(0, REPO_ROOT)

import gymnasium as gym  # noqa: E402
import igrl_edu  # noqa: E402,F401
from igrl_edu.algorithms import ppo, rollout, runner  # noqa: E402
from igrl_edu.policies import gaussian  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))

FAKE_CARLA_QUICK = "FakeCarla-quick"  # the Fake CARLA quick preset's PPO run (3x11x25 images, small CNN, 10 envs)
PIXELS_QUICK = "pixels-quick"  # the from-pixels quick preset's PPO run (8 cars, 2 frames of 3x16x32, small CNN)
DEFAULT_EPOCHS = {"igrl_edu/CarWorld-v0": 10, "Pendulum-v1": 3, FAKE_CARLA_QUICK: 5, PIXELS_QUICK: 3}


def _optional(module: str, owner: str, name: str) -> list:
    """[(class or module, function name)] where this version of the code has them, else []."""
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return []
    obj = mod if owner is None else getattr(mod, owner, None)
    return [] if obj is None or name not in vars(obj) else [(obj, name)]


def _each(module: str, owners, names) -> list:
    return [pair for owner in owners for name in names for pair in _optional(module, owner, name)]


def pixel_task():
    """(presets, the module with ``training_env`` and ``ppo_config``) of the from-pixels study, in either layout."""
    try:
        from igrl_edu.experiments.from_pixels import preset, runs
        return preset.PRESETS, runs
    except ImportError:  # before the experiments were split into packages
        from igrl_edu.experiments import pixels
        return pixels.PRESETS, pixels


_OBSERVERS = ("StateObservation", "LaneObservation", "BirdsEyeObservation", "CameraObservation")

#: part -> the functions timed as that part (in whichever phase they run).
PARTS = {
    "env: physics": _optional("igrl_edu.envs.car_physics", "Car", "step")
    + _optional("igrl_edu.envs.car_fleet", "CarFleet", "step"),
    "env: camera images": _each("igrl_edu.envs.observations", ("BirdsEyeObservation", "CameraObservation"),
                                ("__call__", "many")),
    "env: frame stack": _each("igrl_edu.envs.wrappers", ("CameraFrames",), ("step", "reset", "observation"))
    + _each("igrl_edu.experiments.pixels", ("CameraFrames",), ("step", "reset", "observation"))
    + _each("igrl_edu.envs.vector_frames", ("VectorCameraFrames",), ("step", "reset")),
    "env: the rest (road, reward, infos, wrappers)": [(gym.vector.SyncVectorEnv, "step")]
    + _optional("igrl_edu.envs.vector", "SameStepSyncVectorEnv", "step")
    + _optional("igrl_edu.envs.car_world_vector", "CarWorldVectorEnv", "step")
    + _each("igrl_edu.envs.observations", ("StateObservation", "LaneObservation"), ("__call__", "many")),
    "bookkeeping (runner, buffer, update loop)": [
        (rollout.RolloutBuffer, "collect"), (runner.Runner, "run"), (runner.Runner, "policy_input"),
        (rollout.RolloutBuffer, "add")],
    "distribution, sample, log-prob, entropy": [
        (runner.PolicyActor, "__call__"), (gaussian.GaussianPolicy, "sample"), (gaussian.GaussianPolicy, "draw"),
        (gaussian.GaussianPolicy, "distribution"), (gaussian.GaussianPolicy, "log_prob"),
        (gaussian.GaussianPolicy, "std_like"), (gaussian.GaussianPolicy, "clip"),
        (ppo, "gaussian_log_prob"), (ppo, "gaussian_entropy"), (rollout, "gaussian_log_prob"),
        (torch.distributions.Independent, "log_prob"), (torch.distributions.Independent, "entropy"),
        (torch.distributions.Independent, "sample")],
    "policy and value forward": [
        (gaussian.GaussianPolicy, "forward"), (gaussian.ValueFunction, "forward"), (gaussian.RunningNorm, "forward")],
    "minibatch indexing": [(rollout.Batch, "__getitem__"), (rollout.Batch, "minibatches")],
    "loss arithmetic": [(ppo, "ppo_losses")],
    "backward": [(torch.Tensor, "backward")],
    "optimizer (zero_grad, clip, Adam)": [
        (torch.optim.Adam, "step"), (torch.optim.Optimizer, "zero_grad"), (torch.nn.utils, "clip_grad_norm_"),
        (ppo, "clip_grad_norm"), (ppo, "clip_gradients")],
}
#: Functions that start a phase: what they and their callees do counts there.
PHASE_STARTS = {(rollout.RolloutBuffer, "collect"): "collection",
                **{pair: "after epoch" for pair in _optional("igrl_edu.algorithms.rollout", None, "epoch_values")
                   + _optional("igrl_edu.algorithms.rollout", None, "epoch_log_probs")}}
#: The table's rows: per phase, its parts in order.
ROWS = {
    "collection": ["env: physics", "env: camera images", "env: frame stack",
                   "env: the rest (road, reward, infos, wrappers)", "policy and value forward",
                   "distribution, sample, log-prob, entropy", "bookkeeping (runner, buffer, update loop)"],
    "after epoch": ["policy and value forward", "distribution, sample, log-prob, entropy",
                    "bookkeeping (runner, buffer, update loop)"],
    "update": ["minibatch indexing", "policy and value forward", "distribution, sample, log-prob, entropy",
               "loss arithmetic", "backward", "optimizer (zero_grad, clip, Adam)",
               "bookkeeping (runner, buffer, update loop)"],
}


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
            part = parts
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
        for part, functions in PARTS.items():
            for owner, name in functions + [p for p in PHASE_STARTS if p not in functions]:
                if (owner, name) in [(o, n) for o, n, _ in saved] or name not in vars(owner):
                    continue
                fn = vars(owner)[name]
                timed_part = part if (owner, name) in functions else "bookkeeping (runner, buffer, update loop)"
                saved.append((owner, name, fn))
                setattr(owner, name, self.wrap(fn, timed_part, PHASE_STARTS.get((owner, name))))
        update_fn = self.wrap(ppo.update, "bookkeeping (runner, buffer, update loop)", "update")
        try:
            yield update_fn
        finally:
            for owner, name, fn in reversed(saved):
                setattr(owner, name, fn)


def run_for(name: str, epochs: int):
    """(env: an id or a function making the vector env, PPOConfig, env_kwargs) of the run called ``name``."""
    if name == FAKE_CARLA_QUICK:
        from igrl_edu.envs import FAKE_CARLA_ID
        from igrl_edu.experiments import paper_fake_carla

        preset = paper_fake_carla.PRESETS["quick"]
        config = dataclasses.replace(paper_fake_carla.ppo_config(preset, seed=0, device="cpu"), epochs=epochs)
        return FAKE_CARLA_ID, config, paper_fake_carla.env_kwargs(preset)
    if name == PIXELS_QUICK:
        presets, pixels = pixel_task()
        preset = presets["quick"]
        config = dataclasses.replace(pixels.ppo_config(preset, 0, "cpu"), epochs=epochs)
        return (lambda: pixels.training_env(preset, config.num_envs)), config, None
    sys.path.insert(0, HERE)
    from ppo_vs_sb3 import SETTINGS

    return name, ppo.PPOConfig(**{**SETTINGS[name], "epochs": epochs}), None


def plain_run(name: str, epochs: int) -> dict:
    """One untimed training call after a one-epoch warm-up: wall and CPU seconds per env step."""
    env, config, env_kwargs = run_for(name, epochs)
    make = env if callable(env) else (lambda: env)
    ppo.train(make(), dataclasses.replace(config, epochs=1), env_kwargs=env_kwargs, quiet=True)
    venv = make()
    start, cpu = time.perf_counter(), time.process_time()
    ppo.train(venv, config, env_kwargs=env_kwargs, quiet=True)
    steps = config.epochs * config.steps_per_epoch
    return {"wall": (time.perf_counter() - start) / steps, "cpu": (time.process_time() - cpu) / steps}


def against(name: str, epochs: int, other: str, pairs: int) -> None:
    """This checkout against the one in ``other``, in alternating subprocesses (see the module docstring)."""
    import json
    import statistics
    import subprocess

    roots = {"this": REPO_ROOT, "other": os.path.abspath(other)}
    times = {"this": [], "other": []}
    for r in range(pairs):
        for side in (("other", "this") if r % 2 == 0 else ("this", "other")):
            env = {**os.environ, "PYTHONPATH": roots[side], "OMP_NUM_THREADS": "1"}
            out = subprocess.run([sys.executable, os.path.abspath(__file__), "--env", name, "--epochs", str(epochs),
                                  "--plain"], env=env, capture_output=True, text=True, check=True)
            times[side].append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"\n### {name}, {epochs} epochs per run, {pairs} alternating pairs; load average "
          f"{os.getloadavg()[0]:.2f} after\n")
    print(f"| version | wall, us per env step (median) | CPU, us per env step (median) |")
    print("|---|---|---|")
    for side in ("other", "this"):
        print(f"| {roots[side]} | {1e6 * statistics.median(t['wall'] for t in times[side]):.0f} | "
              f"{1e6 * statistics.median(t['cpu'] for t in times[side]):.0f} |")
    for key in ("wall", "cpu"):
        ratios = [b[key] / a[key] for a, b in zip(times["other"], times["this"])]
        print(f"\nthis / other, {key}: median {statistics.median(ratios):.3f} (pairs {min(ratios):.3f}-{max(ratios):.3f})")


def profile(name: str, epochs: int) -> None:
    env, config, env_kwargs = run_for(name, epochs)
    make = env if callable(env) else (lambda: env)
    steps = config.epochs * config.steps_per_epoch
    ppo.train(make(), dataclasses.replace(config, epochs=1), env_kwargs=env_kwargs, quiet=True)  # warm-up
    start = time.perf_counter()
    ppo.train(make(), config, env_kwargs=env_kwargs, quiet=True)
    plain = time.perf_counter() - start
    prof = Profile()
    venv = make()
    with prof.installed() as update_fn:
        start = time.perf_counter()
        ppo.train(venv, config, env_kwargs=env_kwargs, quiet=True, update_fn=update_fn)
        timed = time.perf_counter() - start
    print(f"\n### {name}: {epochs} epochs x {config.steps_per_epoch} steps, {config.num_envs} envs "
          f"({config.update_epochs} x {config.steps_per_epoch // config.minibatch_size} minibatches of "
          f"{config.minibatch_size} per epoch); load average {os.getloadavg()[0]:.2f}\n")
    print(f"untimed: {1e6 * plain / steps:.0f} us/env step; timed: {1e6 * timed / steps:.0f} us/env step\n")
    print("| phase | part | us per env step | share |")
    print("|---|---|---|---|")
    accounted = 0.0
    for phase, parts in ROWS.items():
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
    p.add_argument("--epochs", type=int, default=None,
                   help="epochs per run (default: 10 CarWorld, 3 Pendulum, 5 Fake CARLA, 3 pixels)")
    p.add_argument("--against", metavar="DIR", help="time this checkout against the package in DIR (untimed calls)")
    p.add_argument("--pairs", type=int, default=3, help="alternating pairs for --against")
    p.add_argument("--plain", action="store_true", help=argparse.SUPPRESS)  # one untimed call, as JSON
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.plain:
        import json

        print(json.dumps(plain_run(args.env[0], args.epochs or DEFAULT_EPOCHS[args.env[0]])))
        return 0
    if args.against:
        for env_id in args.env:
            against(env_id, args.epochs or DEFAULT_EPOCHS[env_id], args.against, args.pairs)
        return 0
    print(f"command: python {' '.join(sys.argv)}; torch {torch.__version__}, threads {torch.get_num_threads()}; "
          f"igrl_edu from {os.path.dirname(igrl_edu.__file__)}")
    for env_id in args.env:
        profile(env_id, args.epochs or DEFAULT_EPOCHS[env_id])
    return 0


if __name__ == "__main__":
    sys.exit(main())
