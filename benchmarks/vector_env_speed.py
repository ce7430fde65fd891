"""Car-world vector env speed, side by side in one run: N single envs against the native vector env.

    OMP_NUM_THREADS=1 python benchmarks/vector_env_speed.py [--num-envs 8] [--steps 1000] [--repeats 5]
    OMP_NUM_THREADS=1 python benchmarks/vector_env_speed.py --profile lane   # where the time goes, by part
    OMP_NUM_THREADS=1 python benchmarks/vector_env_speed.py --cprofile lane  # ... by function
    OMP_NUM_THREADS=1 python benchmarks/vector_env_speed.py --physics        # the physics alone
    OMP_NUM_THREADS=1 python benchmarks/vector_env_speed.py --ppo            # PPO on either vector env

For each task, on the same random actions:
- "sync": gymnasium's ``SyncVectorEnv(autoreset_mode=SAME_STEP)`` of ``gym.make`` envs (each
  wrapped in ``CameraFrames`` for the from-pixels task), the vector env the trainers stepped
  before the native one (``make_vector_env`` builds it for every other id);
- "native": ``gym.make_vec(..., vectorization_mode="vector_entry_point")``, the
  ``CarWorldVectorEnv`` (with ``VectorCameraFrames`` for the from-pixels task).
The two loops alternate, ``--repeats`` times, so that a burst of other load hits both alike; each
pair gives a ratio (native env steps/s over sync env steps/s) and the median of those is
reported with their range, by wall time and by the process's CPU time (which other jobs on a
shared machine disturb less). Env steps count every car's step (a vector step of 8 cars is 8);
autoresets are inside the loops, as in training. The load average is printed with the numbers.
Target (8 cars, "lane" and the from-pixels camera task): ratio >= 3.

``--physics`` times the physics alone, per vector step of N cars: N single ``Car.step`` calls
(each car its own pymunk Space), ``CarFleet.step`` (one Space, the substep in plain floats car
after car) and ``NumpyTyreFleet.step`` below (the same substep in numpy across cars), checking
first that all three move the cars bit for bit alike.

``--ppo`` trains PPO (``ppo.train``, which takes a SAME_STEP vector env as ``env``) on either
vector env and checks that the histories and weights are the same bit for bit: on CarWorld with
``ppo_vs_sb3.py``'s settings (4 cars, "state", the paper reward) and on the from-pixels task
with the quick preset's PPO (8 cars, 2 stacked 3x16x32 camera frames, the small CNN; the native
side is ``pixels.training_env``). It prints the wall time per env step of each, alternating.
"""
from __future__ import annotations

import argparse
import cProfile
import dataclasses
import math
import os
import pstats
import statistics
import time

import gymnasium as gym
import numpy as np
import pymunk.batch
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv

import igrl_edu  # noqa: F401
from igrl_edu.envs import CAR_WORLD_ID, car_world, car_world_vector, observations
from igrl_edu.envs.car_fleet import _READ_SUBSTEP, _SUBSTEP, _WRITE, CarFleet, held_command
from igrl_edu.envs.car_physics import Car
from igrl_edu.envs.vector_frames import VectorCameraFrames
from igrl_edu.envs.wrappers import CameraFrames

PIXELS = (3, 16, 32)  # the from-pixels quick preset's camera frame

#: name -> (gym.make keyword arguments, frames stacked or None)
TASKS = {
    "state": ({"observation": "state"}, None),
    "lane": ({"observation": "lane", "reward": "lane"}, None),
    "image": ({"observation": "image", "reward": "lane", "image_shape": PIXELS}, None),
    "camera": ({"observation": "camera", "reward": "lane", "image_shape": PIXELS}, 2),  # the from-pixels task
}


class NumpyTyreFleet(CarFleet):
    """``CarFleet`` with the substep's arithmetic in numpy arrays across the cars (a lever measured,
    not taken): the same operations in the same order, cosines, sines and hypotenuses through
    ``math`` (numpy's may round differently), so that the cars move exactly as ``CarFleet``'s."""

    def step(self, actions: np.ndarray) -> None:
        p, k = self.params, self._constants
        dt, m, inv_m, inv_i, lr = k.dt, k.mass, k.inv_mass, k.inv_inertia, k.cg_to_rear
        cap_f, cap_r, k_r, c_lin, c_quad = k.cap_front, k.cap_rear, k.mass_rear, k.linear_drag, k.quadratic_drag
        actions = np.asarray(actions, dtype=np.float64)
        commands = np.array([held_command(*row, p, k) for row in actions.tolist()]).T  # (8, n)
        wheel, drive, resist, hold, cd, sd, rxn_f, k_f = commands
        self.steer[:] = actions[:, 0]
        self.wheel_angle[:] = wheel
        pushed = self._pushed.reshape(self.n, 5)
        for _ in range(self._substeps):
            records = self._records(_READ_SUBSTEP, _SUBSTEP, self._substep_order)
            angles, vx, vy, w = records[:, 0].tolist(), records[:, 1].copy(), records[:, 2].copy(), records[:, 3].copy()
            c = np.array([math.cos(a) for a in angles])
            s = np.array([math.sin(a) for a in angles])
            v_fwd = vx * c + vy * s
            drag = c_lin + c_quad * np.array([math.hypot(a, b) for a, b in zip(vx.tolist(), vy.tolist())])
            f_fwd = drive - drag * v_fwd
            v_next = v_fwd + f_fwd * dt * inv_m
            f_fwd = np.where(np.abs(v_next) <= hold, -v_fwd * m / dt,
                             f_fwd - np.where(v_next > 0.0, resist, -resist))
            fx = f_fwd * c - drag * (vx - v_fwd * c)
            fy = f_fwd * s - drag * (vy - v_fwd * s)
            nfx, nfy = -(s * cd + c * sd), c * cd - s * sd
            nrx, nry = -s, c
            j_f = np.zeros(self.n)
            j_r = np.zeros(self.n)
            for _ in range(k.iterations):
                j_new = np.minimum(np.maximum(j_f - k_f * (vx * nfx + vy * nfy + w * rxn_f), -cap_f), cap_f)
                dj, j_f = j_new - j_f, j_new
                vx = vx + dj * nfx * inv_m
                vy = vy + dj * nfy * inv_m
                w = w + dj * rxn_f * inv_i
                j_new = np.minimum(np.maximum(j_r - k_r * (vx * nrx + vy * nry - w * lr), -cap_r), cap_r)
                dj, j_r = j_new - j_r, j_new
                vx = vx + dj * nrx * inv_m
                vy = vy + dj * nry * inv_m
                w = w - dj * lr * inv_i
            columns = np.stack([vx, vy, w, fx, fy], axis=1)
            pushed[:] = columns if self._write_order is None else columns[:, self._write_order]
            pymunk.batch.set_space_bodies(self.space, _WRITE, self._write)
            self.space.step(dt)
        self.time += dt * self._substeps


def physics(sizes=(4, 8, 16, 32, 128), steps: int = 100, repeats: int = 5) -> None:
    """Microseconds per vector step of the physics alone: single Cars, CarFleet, NumpyTyreFleet."""
    print(f"physics alone, {steps} policy steps per loop, best of {repeats} alternating rounds; {load()}")
    print("\n| cars | N x Car.step (us) | CarFleet.step (us) | NumpyTyreFleet.step (us) | Car / CarFleet "
          "| Car / NumpyTyreFleet |")
    print("|---|---|---|---|---|---|")
    for n in sizes:
        rng = np.random.default_rng(n)
        poses = rng.uniform([-50, -50, -3, 0], [50, 50, 3, 3], size=(n, 4)).tolist()
        actions = rng.uniform([-1, 0, 0], [1, 1, 1], size=(steps, n, 3))
        cars, fleet, numpy_fleet = [Car() for _ in range(n)], CarFleet(n), NumpyTyreFleet(n)

        def start():
            for i, pose in enumerate(poses):
                cars[i].reset(*pose)
                fleet.reset(i, *pose)
                numpy_fleet.reset(i, *pose)

        def singles():
            for a in actions:
                for car, row in zip(cars, a.tolist()):
                    car.step(*row)

        def batched(f):
            for a in actions:
                f.step(a)

        start()
        singles(), batched(fleet), batched(numpy_fleet)
        same = [car.get_state() for car in cars] == [fleet.get_state(i) for i in range(n)] == \
            [numpy_fleet.get_state(i) for i in range(n)]
        if not same:
            raise AssertionError(f"the three physics loops moved {n} cars differently")
        best = [math.inf] * 3
        for _ in range(repeats):
            for j, loop in enumerate((singles, lambda: batched(fleet), lambda: batched(numpy_fleet))):
                start()
                t = time.perf_counter()
                loop()
                best[j] = min(best[j], (time.perf_counter() - t) / steps * 1e6)
        print(f"| {n} | {best[0]:,.0f} | {best[1]:,.0f} | {best[2]:,.0f} | {best[0] / best[1]:.2f} | "
              f"{best[0] / best[2]:.2f} |", flush=True)
    print(f"\n{load()} after")


def ppo_runs(pairs: int = 3, epochs: int = 2) -> None:
    """PPO on today's vector env and on the native one: identical results, and their wall times."""
    import torch

    from igrl_edu.algorithms import ppo
    from igrl_edu.experiments.from_pixels import preset as pixel_presets, runs as pixels

    torch.set_num_threads(1)
    quick = pixel_presets.PRESETS["quick"]
    runs = {  # name -> (config, today's env, the native env)
        "CarWorld, ppo_vs_sb3 settings": (
            ppo.PPOConfig(epochs=epochs, steps_per_epoch=1000, num_envs=4, lr=1e-3),
            lambda: make_sync(4, {}, None), lambda: CAR_WORLD_ID),
        "from pixels, quick preset": (
            dataclasses.replace(pixels.ppo_config(quick, 0, "cpu"), epochs=epochs),
            lambda: make_sync(quick.ppo.num_envs, quick.env_kwargs, quick.frames),
            lambda: pixels.training_env(quick, quick.ppo.num_envs)),
    }
    print(f"PPO, {epochs} epochs per run, {pairs} alternating pairs, one torch thread; {load()}\n")
    print("| run | today's vector env (us per env step) | native (us per env step) | today's / native | same results |")
    print("|---|---|---|---|---|")
    for name, (config, today, native) in runs.items():
        times, same = {"today": [], "native": []}, True
        for r in range(pairs):
            config = dataclasses.replace(config, seed=r)
            results = {}
            for side in (("today", "native") if r % 2 == 0 else ("native", "today")):
                env = (today if side == "today" else native)()
                start = time.perf_counter()
                results[side] = ppo.train(env, config, quiet=True)
                times[side].append((time.perf_counter() - start) / (config.epochs * config.steps_per_epoch))
            a, b = results["today"], results["native"]
            same &= _without_wall_time(a.history) == _without_wall_time(b.history) and all(
                torch.equal(x, y) for x, y in zip(a.policy.state_dict().values(), b.policy.state_dict().values()))
        t, n = statistics.median(times["today"]), statistics.median(times["native"])
        print(f"| {name} | {t * 1e6:,.0f} | {n * 1e6:,.0f} | **{t / n:.2f}** | {'yes' if same else 'NO'} |",
              flush=True)
    print(f"\n{load()} after")


def _without_wall_time(history: list) -> str:
    """The history but its wall times, as text (NaN, an epoch without a finished episode, equals NaN)."""
    return repr([{k: v for k, v in row.items() if k != "wall_time"} for row in history])


def make_sync(num_envs: int, kwargs: dict, frames) -> VectorEnv:
    """gymnasium's SyncVectorEnv of ``num_envs`` single envs (each in ``CameraFrames`` when ``frames``)."""
    def make():
        env = gym.make(CAR_WORLD_ID, **kwargs)
        return env if frames is None else CameraFrames(env, frames)

    return SyncVectorEnv([make for _ in range(num_envs)], autoreset_mode=AutoresetMode.SAME_STEP)


def make_native(num_envs: int, kwargs: dict, frames):
    venv = gym.make_vec(CAR_WORLD_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    return venv if frames is None else VectorCameraFrames(venv, frames)


def rate(venv, actions: np.ndarray, seed: int = 0, cpu: bool = False):
    """Env steps per second (all cars) of ``venv`` stepped through ``actions`` (steps, N, 3);
    with ``cpu``, (per wall second, per second of this process's CPU time)."""
    venv.reset(seed=seed)
    start, start_cpu = time.perf_counter(), time.process_time()
    for a in actions:
        venv.step(a)
    wall, used = time.perf_counter() - start, time.process_time() - start_cpu
    steps = actions.size // 3
    return (steps / wall, steps / used) if cpu else steps / wall


def load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def compare(task: str, num_envs: int, steps: int, repeats: int) -> dict:
    kwargs, frames = TASKS[task]
    actions = np.random.default_rng(0).uniform([-1, 0, 0], [1, 1, 1], size=(steps, num_envs, 3)).astype(np.float32)
    sync, native = make_sync(num_envs, kwargs, frames), make_native(num_envs, kwargs, frames)
    rate(sync, actions[:20])  # warm up (first calls build lookup tables)
    rate(native, actions[:20])
    pairs = []
    for r in range(repeats):  # alternate, and alternate which goes first
        if r % 2:
            b = rate(native, actions, cpu=True)
            a = rate(sync, actions, cpu=True)
        else:
            a = rate(sync, actions, cpu=True)
            b = rate(native, actions, cpu=True)
        pairs.append((a, b))
    ratios = [b[0] / a[0] for a, b in pairs]
    cpu_ratios = [b[1] / a[1] for a, b in pairs]
    return {"task": task, "sync": max(a[0] for a, _ in pairs), "native": max(b[0] for _, b in pairs),
            "ratio": statistics.median(ratios), "low": min(ratios), "high": max(ratios),
            "cpu": statistics.median(cpu_ratios), "cpu_low": min(cpu_ratios), "cpu_high": max(cpu_ratios)}


#: part -> the functions timed as that part (exclusive time: minus the timed functions they call).
PARTS = {
    "physics (pymunk and the tyre arithmetic)": [(Car, "step"), (CarFleet, "step")],
    "where each car is on the road": [(car_world.CarWorldEnv, "_locate"),
                                      (car_world_vector.CarWorldVectorEnv, "_locate")],
    "observation": [(cls, name) for cls in (observations.StateObservation, observations.LaneObservation,
                                            observations.BirdsEyeObservation, observations.CameraObservation)
                    for name in ("__call__", "many")],
    "reward": [(car_world, "lane_reward"), (car_world, "paper_reward_with_terms"),
               (car_world_vector, "lane_reward"), (car_world_vector, "paper_reward_with_terms")],
    "frame stack": [(CameraFrames, "step"), (CameraFrames, "reset"), (VectorCameraFrames, "step")],
    "info dicts and their merging": [(car_world.CarWorldEnv, "_info"), (gym.vector.VectorEnv, "_add_info"),
                                     (car_world_vector.CarWorldVectorEnv, "_info"), (car_world_vector, "merge_infos")],
    "resets (autoreset)": [(car_world.CarWorldEnv, "reset"), (car_world_vector.CarWorldVectorEnv, "_reset_cars")],
    "wrappers and input checks": [(gym.wrappers.TimeLimit, "step"), (gym.wrappers.OrderEnforcing, "step"),
                                  (gym.wrappers.PassiveEnvChecker, "step"), (car_world, "check_and_clip_action"),
                                  (car_world_vector.CarWorldVectorEnv, "_check_actions")],
    "the env's own step (the rest)": [(car_world.CarWorldEnv, "step"), (SyncVectorEnv, "step"),
                                      (car_world_vector.CarWorldVectorEnv, "step")],
}


class PartTimer:
    """Exclusive wall time per part of the functions of ``PARTS``, while installed."""

    def __init__(self):
        self.totals, self._stack, self._saved = {}, [], []

    def _wrap(self, fn, part):
        timer = self

        def timed(*args, **kwargs):
            timer._stack.append([time.perf_counter(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                start, inner = timer._stack.pop()
                spent = time.perf_counter() - start
                timer.totals[part] = timer.totals.get(part, 0.0) + spent - inner
                if timer._stack:
                    timer._stack[-1][1] += spent

        return timed

    def __enter__(self):
        for part, functions in PARTS.items():
            for owner, name in functions:
                fn = owner.__dict__.get(name) if isinstance(owner, type) else getattr(owner, name, None)
                if fn is not None and all(o is not owner or n != name for o, n, _ in self._saved):
                    self._saved.append((owner, name, fn))
                    setattr(owner, name, self._wrap(fn, part))
        return self

    def __exit__(self, *exc):
        for owner, name, fn in reversed(self._saved):
            setattr(owner, name, fn)


def profile(task: str, num_envs: int, steps: int, repeats: int = 3) -> None:
    """Where the time goes in both loops of ``task``: microseconds per vector step, per part.

    The two loops alternate ``repeats`` times, timed and untimed; each column is the timed run
    with the shortest loop (the least disturbed by other load).
    """
    kwargs, frames = TASKS[task]
    actions = np.random.default_rng(0).uniform([-1, 0, 0], [1, 1, 1], size=(steps, num_envs, 3)).astype(np.float32)
    best = {}  # name -> (timed s per vector step, untimed, {part: s per vector step})
    for _ in range(repeats):
        for name, make in (("sync", make_sync), ("native", make_native)):
            venv = make(num_envs, kwargs, frames)
            rate(venv, actions[:20])
            untimed = num_envs / rate(venv, actions)  # s per vector step
            with PartTimer() as timer:  # made inside: the single env binds its observer when made
                venv = make(num_envs, kwargs, frames)
                rate(venv, actions[:20])
                timer.totals.clear()
                timed = num_envs / rate(venv, actions)
            if name not in best or timed < best[name][0]:
                parts = {part: seconds / steps for part, seconds in timer.totals.items()}
                best[name] = (timed, min(untimed, best.get(name, (0, untimed))[1]), parts)
            elif untimed < best[name][1]:
                best[name] = (best[name][0], untimed, best[name][2])
    print(f"{task}: {num_envs} cars, {steps} vector steps, best of {repeats}; microseconds per vector step and "
          f"share of the timed loop ({load()})\n")
    print("| part | sync | native |")
    print("|---|---|---|")
    for part in PARTS:
        cells = []
        for name in ("sync", "native"):
            seconds = best[name][2].get(part)
            cells.append("-" if seconds is None else f"{seconds * 1e6:,.0f} ({seconds / best[name][0]:.0%})")
        print(f"| {part} | {cells[0]} | {cells[1]} |")
    print(f"| **the loop, timed** | {best['sync'][0] * 1e6:,.0f} | {best['native'][0] * 1e6:,.0f} |")
    print(f"| **the loop, untimed** | {best['sync'][1] * 1e6:,.0f} | {best['native'][1] * 1e6:,.0f} |")


def cprofile(task: str, num_envs: int, steps: int, top: int = 25) -> None:
    """cProfile of both loops of ``task`` (tottime first)."""
    kwargs, frames = TASKS[task]
    actions = np.random.default_rng(0).uniform([-1, 0, 0], [1, 1, 1], size=(steps, num_envs, 3)).astype(np.float32)
    for name, make in (("sync", make_sync), ("native", make_native)):
        venv = make(num_envs, kwargs, frames)
        rate(venv, actions[:20])
        profiler = cProfile.Profile()
        profiler.enable()
        rate(venv, actions)
        profiler.disable()
        print(f"\n### {task}, {name}: {steps} vector steps of {num_envs} cars ({load()})")
        pstats.Stats(profiler).sort_stats("tottime").print_stats(top)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=1000, help="vector steps per loop")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument("--profile", choices=list(TASKS), help="time the parts of one task's loops instead")
    parser.add_argument("--cprofile", choices=list(TASKS), help="cProfile one task's loops instead")
    parser.add_argument("--physics", action="store_true", help="time the physics alone instead")
    parser.add_argument("--ppo", action="store_true", help="train PPO on either vector env instead")
    args = parser.parse_args(argv)
    if args.ppo:
        ppo_runs(args.repeats)
        return
    if args.physics:
        physics()
        return
    if args.profile:
        profile(args.profile, args.num_envs, args.steps, args.repeats)
        return
    if args.cprofile:
        cprofile(args.cprofile, args.num_envs, args.steps)
        return
    print(f"{args.num_envs} cars, {args.steps} vector steps per loop, {args.repeats} alternating pairs; "
          f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}; {load()} before")
    print("\n| task | sync env steps/s (best) | native env steps/s (best) | native / sync, wall (median of pairs, "
          "range) | native / sync, CPU time |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        r = compare(task, args.num_envs, args.steps, args.repeats)
        print(f"| {task} | {r['sync']:,.0f} | {r['native']:,.0f} | **{r['ratio']:.2f}** "
              f"({r['low']:.2f}-{r['high']:.2f}) | {r['cpu']:.2f} ({r['cpu_low']:.2f}-{r['cpu_high']:.2f}) |",
              flush=True)
    print(f"\n{load()} after")


if __name__ == "__main__":
    main()
