"""Environment speed, side by side in one run: steps per second and ratios.

    python benchmarks/env_speed.py [--steps N] [--repeats R]

Compares, on the same random action sequence:
- a bare pymunk loop of the same car (``Car.step`` only, same substeps), the reference;
- CarWorld through ``gymnasium.make`` with "state", "lane" and "image" observations;
- Fake CARLA with the paper's 3x88x200 images and small 3x11x25 ones.
Each loop runs ``--repeats`` times, round robin; the best rate is kept (least disturbed by other load).
Targets: CarWorld "state" >= 50% of the bare loop; image observations >= 2,000 frames/s.
"""
from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import igrl_edu  # noqa: F401
from igrl_edu.envs import CAR_WORLD_ID, FAKE_CARLA_ID
from igrl_edu.envs.car_physics import Car

EPISODE = 200  # CarWorld's time limit


def random_actions(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([-1, 0, 0], [1, 1, 1], size=(n, 3)).astype(np.float32)


def bare_loop(actions: np.ndarray) -> float:
    """Steps/s of Car.step alone, reset every EPISODE steps like the env."""
    car = Car()
    start = time.perf_counter()
    for i, (steer, brake, throttle) in enumerate(actions):
        if i % EPISODE == 0:
            car.reset(0.0, 0.0, 0.0, 1.0)
        car.step(float(steer), float(brake), float(throttle))
    return len(actions) / (time.perf_counter() - start)


def env_loop(env_id: str, actions: np.ndarray, **kwargs) -> float:
    """Steps/s of env.step through gymnasium.make (wrappers included); resets counted as steps."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rate = len(actions) / (time.perf_counter() - start)
    env.close()
    return rate


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    actions = random_actions(args.steps)
    loops = [("bare pymunk Car loop (reference)", lambda: bare_loop(actions))]
    for obs in ("state", "lane", "image"):
        loops.append((f"CarWorld-v0, observation={obs!r}", lambda obs=obs: env_loop(CAR_WORLD_ID, actions, observation=obs)))
    for shape in ((3, 88, 200), (3, 11, 25)):
        loops.append((f"FakeCarla-v0, image_shape={shape}", lambda shape=shape: env_loop(FAKE_CARLA_ID, actions, image_shape=shape)))
    best = [0.0] * len(loops)
    for _ in range(args.repeats):  # round robin: a burst of other load hits every loop alike
        for i, (_, fn) in enumerate(loops):
            best[i] = max(best[i], fn())
    rows = [(name, rate) for (name, _), rate in zip(loops, best)]
    bare = rows[0][1]
    print(f"| loop ({args.steps} steps, best of {args.repeats}) | steps/s | ratio to bare car loop |")
    print("|---|---|---|")
    for name, rate in rows:
        print(f"| {name} | {rate:,.0f} | {rate / bare:.2f} |")
    state = rows[1][1] / bare
    image = rows[3][1]
    print(f"\nCarWorld 'state' at {state:.0%} of the bare loop (target >= 50%): {'OK' if state >= 0.5 else 'BELOW TARGET'}")
    print(f"CarWorld 'image' at {image:,.0f} frames/s (target >= 2,000): {'OK' if image >= 2000 else 'BELOW TARGET'}")


if __name__ == "__main__":
    main()
