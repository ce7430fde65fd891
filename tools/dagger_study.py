"""Where DAgger's expert labels fall on the from-pixels lane task, and what each setting changes.

Runs the from-pixels preset's DAgger (``igrl_edu.experiments.from_pixels``) with the expert
instrumented: at every label it records the car's state (spawn point, step in the episode,
metres since the reset, arc length on the lap, lateral offset, speed, the expert's integrated
speed error) and the label, round by round. After every round the policy is evaluated as the
comparison evaluates it (one episode from each of the 12 spawn points) and scored by route
completion (distance / the expert's distance from the same start, capped at 1) as well as by
the old "completion" (on the road for the horizon and >= half the expert's distance).

    OMP_NUM_THREADS=1 python tools/dagger_study.py --variant base --seeds 0 1 2 --out /tmp/dagger

Variants (``VARIANTS``) change one setting of the preset's DAgger at a time. The numbers of
docs/dagger_notes.md come from this script.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from igrl_edu.algorithms import dagger, imitation
from igrl_edu.envs.experts import LaneExpert, LaneExpertConfig
from igrl_edu.experiments.experiment import seeded
from igrl_edu.experiments.from_pixels.preset import PRESETS
from igrl_edu.experiments.from_pixels.runs import clone, evaluate, expert_distances, training_env
from igrl_edu.experiments.lane_task import DemoSpec, expert_demonstrations


class RecordingExpert:
    """A ``LaneExpert`` as ``expert(obs, env)`` that keeps a row per label: the state it labelled."""

    def __init__(self, car: int, log: list, phase: list, expert: LaneExpert):
        self.car, self.log, self.phase, self.expert = car, log, phase, expert

    def __call__(self, obs, env):
        world = env.unwrapped
        action = self.expert.act(env)
        state = world.get_state()  # a single env's or a vector env's car: the same snapshot format
        self.log.append({
            "round": self.phase[0], "car": self.car, "spawn": int(world.spawn_index),
            "step": int(world.episode_steps), "distance": float(world.distance), "s": float(state["arc_length"]),
            "offset": float(state["offset"]),
            "speed": float(world.car.speed), "integral": float(self.expert._integral),
            "steer": float(action[0]), "brake": float(action[1]), "throttle": float(action[2]),
        })
        return action


def route_scores(metrics: dict, preset) -> dict:
    distance = np.asarray(metrics["distance"], dtype=float)
    route = np.minimum(1.0, distance / expert_distances(preset))
    success = np.asarray(metrics["success"], dtype=bool)
    return {"route_completion": float(route.mean()), "success_rate": float(success.mean()),
            "old_completion": float(metrics["completion_rate"]), "mean_distance": float(distance.mean()),
            "route_per_episode": route.round(3).tolist(), "stayed_on_road": success.astype(int).tolist()}


def base_config(preset, seed: int):
    return dataclasses.replace(preset.dagger, imitation=seeded(preset.dagger.imitation, seed, "cpu"), seed=seed)


#: name -> (what changes, function (preset, config) -> (config, expert config, initial DemoSpec or None)).
VARIANTS = {
    "base": "the quick preset's DAgger: 3 rounds of 4 cars x 200 steps, beta = 1, 0, 0, a new network per round",
    "warm": "warm start: every re-fit starts from the last policy",
    "geometric": "beta_i = 0.5^i: half the round-1 steps driven by the expert",
    "cars8x100": "8 cars x 100 steps per round (same labels per round, more and shorter episodes)",
    "cars16x50": "16 cars x 50 steps per round",
    "pexpert": "an expert without memory: its speed controller's integral term off (ki = 0)",
    "rounds6": "6 rounds of 4 cars x 100 steps (the same labels in more, smaller rounds)",
    "rounds6_geometric": "6 rounds of 4 cars x 100 steps, and beta_i = 0.5^i",
    "epochs60": "60 passes per re-fit instead of 30",
    "continue": "a car that leaves the road (or reaches the time limit) restarts at the next spawn point ahead, "
                "so that each car's rollouts go on round the lap (as a game puts a kart back on the track)",
}


class ContinueLap(gym.Wrapper):
    """Reset at the first spawn point ahead of where the last episode ended (the first reset: as the env picks)."""

    def __init__(self, env):
        super().__init__(env)
        self._next = None

    def reset(self, **kwargs):
        if self._next is not None:
            kwargs["options"] = {**(kwargs.get("options") or {}), "spawn_index": self._next}
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, rew, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            world = self.env.unwrapped
            road = world.road
            s = road.s[list(road.spawn_indices)]
            ahead = (s - world._s) % road.length
            self._next = int(np.argmin(np.where(ahead > 1.0, ahead, np.inf)))
        return obs, rew, terminated, truncated, info


def continue_env(preset, num_envs: int):
    """``training_env`` with ``ContinueLap`` under the frame stack."""
    from gymnasium.vector import AutoresetMode, SyncVectorEnv

    from igrl_edu.envs import CAR_WORLD_ID

    def make():
        env = ContinueLap(gym.make(CAR_WORLD_ID, **preset.env_kwargs))
        return preset.wrapper(env) if preset.wrapper is not None else env

    return SyncVectorEnv([make for _ in range(num_envs)], autoreset_mode=AutoresetMode.SAME_STEP)


def make(variant: str, preset, seed: int):
    config, expert_cfg = base_config(preset, seed), LaneExpertConfig()
    if variant == "warm":
        config = dataclasses.replace(config, warm_start=True)
    elif variant == "geometric":
        config = dataclasses.replace(config, beta="geometric", beta_decay=0.5)
    elif variant == "cars8x100":
        config = dataclasses.replace(config, num_envs=8)
    elif variant == "cars16x50":
        config = dataclasses.replace(config, num_envs=16)
    elif variant == "pexpert":
        expert_cfg = dataclasses.replace(expert_cfg, ki=0.0)
    elif variant == "rounds6":
        config = dataclasses.replace(config, rounds=6, steps_per_round=400)
    elif variant == "rounds6_geometric":
        config = dataclasses.replace(config, rounds=6, steps_per_round=400, beta="geometric", beta_decay=0.5)
    elif variant == "epochs60":
        config = dataclasses.replace(config, imitation=dataclasses.replace(config.imitation, epochs=60))
    elif variant not in ("base", "continue"):
        raise ValueError(f"unknown variant {variant!r}; one of {sorted(VARIANTS)}")
    return config, expert_cfg


def run(variant: str, seed: int, preset_name: str = "quick") -> dict:
    preset = PRESETS[preset_name]
    config, expert_cfg = make(variant, preset, seed)
    torch.set_num_threads(1)
    log, phase = [], [0]  # the hook after round i's re-fit: round i + 1 collects next
    experts = [RecordingExpert(i, log, phase, LaneExpert(config=expert_cfg)) for i in range(config.num_envs)]
    rounds = []

    def hook(policy):
        metrics = evaluate(policy, preset)
        scores = route_scores(metrics, preset)
        rounds.append(scores)
        phase[0] += 1
        return {k: scores[k] for k in ("route_completion", "success_rate", "old_completion")}

    venv = continue_env(preset, config.num_envs) if variant == "continue" else training_env(preset, config.num_envs)
    start, cpu = time.perf_counter(), time.process_time()
    try:
        spec = preset.demos  # round 0: the clone's own expert frames, driven by the same expert
        initial = expert_demonstrations(spec.n_episodes, spec.spawn_points, seed, spec.exec_noise_std,
                                        expert=LaneExpert(config=expert_cfg), env_kwargs=preset.env_kwargs,
                                        wrapper=preset.vector_wrapper)
        result = dagger.train(venv, experts, config, initial=initial, evaluate=hook, quiet=True)
    finally:
        venv.close()
    history = [{k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in row.items()} for row in result.history]
    return {"variant": variant, "seed": seed, "history": history, "rounds": rounds, "labels": log,
            "wall_time": time.perf_counter() - start, "cpu_time": time.process_time() - cpu}


def expert_labels(spec: DemoSpec, seed: int, preset_name: str = "quick") -> list:
    """The same rows for the expert's own demonstrations of ``spec`` (BC's labels)."""
    preset = PRESETS[preset_name]
    log, phase = [], [0]
    from igrl_edu.experiments.lane_task import one_env_per_start
    starts = [spec.spawn_points[i % len(spec.spawn_points)] for i in range(spec.n_episodes)]
    venv = one_env_per_start(starts, preset.env_kwargs, wrapper=preset.vector_wrapper)
    experts = [RecordingExpert(i, log, phase, LaneExpert()) for i in range(spec.n_episodes)]
    try:
        imitation.collect_demonstrations(venv, experts, spec.pairs, seed=[seed + i for i in range(spec.n_episodes)],
                                         exec_noise_std=spec.exec_noise_std, num_envs=spec.n_episodes)
    finally:
        venv.close()
    return log


def bc_curve(seed: int, preset_name: str = "quick") -> list:
    """BC at the preset's data sizes, scored as ``run`` scores DAgger's rounds."""
    preset = PRESETS[preset_name]
    torch.set_num_threads(1)
    out = []
    for spec in preset.bc_sizes:
        scores = route_scores(evaluate(clone(spec, preset, seed, "cpu"), preset), preset)
        out.append({"labels": spec.pairs, "spawn_points": list(spec.spawn_points), **scores})
    return out


# --------------------------------------------------------------------------- the tables
def label_stats(rows: list) -> dict:
    """Where a set of labels fell: per label, and per episode (cut where a car's step counter restarts)."""
    lap = float(np.asarray(__import__("igrl_edu.envs.road", fromlist=["default_road"]).default_road().length))
    episodes, by_car = [], {}
    for r in rows:
        by_car.setdefault(r["car"], []).append(r)
    for seq in by_car.values():
        current = []
        for r in seq:
            if r["step"] == 0 and current:
                episodes.append((current, current[-1]["step"] < 199))  # a reset followed: off the road if early
                current = []
            current.append(r)
        if current:
            episodes.append((current, False))  # cut by the end of the round
    col = lambda key: np.array([r[key] for r in rows], dtype=float)  # noqa: E731
    s = col("s") % lap
    stretches = np.histogram(s, bins=np.arange(0.0, lap + 20.0, 20.0))[0]
    before_leaving = sum(min(10, len(e)) for e, off in episodes if off)
    return {
        "labels": len(rows), "episodes": len(episodes), "left_road": int(sum(off for _, off in episodes)),
        "first_50_steps": float(np.mean(col("step") < 50)), "median_m_since_reset": float(np.median(col("distance"))),
        "off_centre_1m": float(np.mean(np.abs(col("offset")) > 1.0)), "last_10_before_leaving": before_leaving / len(rows),
        "mean_speed": float(col("speed").mean()), "integral_saturated": float(np.mean(np.abs(col("integral")) > 4.99)),
        "braking": float(np.mean(col("brake") > 0)), "mean_throttle": float(col("throttle").mean()),
        "lap_covered": float(np.mean(stretches > 0)),
    }


def summarise(out: Path) -> None:
    """Markdown tables of the runs in ``out``: route completion per round, and where round 1's labels fell."""
    runs = {}
    for f in sorted(out.glob("*_[0-9]*.json")):
        name, seed = f.stem.rsplit("_", 1)
        if name in VARIANTS:
            runs.setdefault(name, []).append(json.loads(f.read_text()))
    print("| variant | seeds | expert labels per round | route completion per round (mean) | on the road (mean) "
          "| old completion (mean) |")
    print("|---|---|---|---|---|---|")
    for name, rs in runs.items():
        labels = rs[0]["history"]
        route = np.mean([[r["route_completion"] for r in x["rounds"]] for x in rs], axis=0)
        road = np.mean([[r["success_rate"] for r in x["rounds"]] for x in rs], axis=0)
        old = np.mean([[r["old_completion"] for r in x["rounds"]] for x in rs], axis=0)
        print(f"| {name} | {len(rs)} | {', '.join(str(h['expert_labels']) for h in labels)} | "
              f"{', '.join(f'{v:.2f}' for v in route)} | {', '.join(f'{v:.2f}' for v in road)} | "
              f"{', '.join(f'{v:.2f}' for v in old)} |")
    keys = ("episodes", "left_road", "first_50_steps", "median_m_since_reset", "off_centre_1m", "last_10_before_leaving",
            "mean_speed", "integral_saturated", "braking", "mean_throttle", "lap_covered")
    print()
    print("| labels of | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    bc = [json.loads(f.read_text()) for f in sorted(out.glob("bc1200_*.json"))]
    sets = {"BC, 1,200 (6 spawn points)": bc}
    for name, rs in runs.items():
        for k in (1, 2):
            sets[f"{name}, round {k}"] = [[r for r in x["labels"] if r["round"] == k] for x in rs]
    for label, per_seed in sets.items():
        stats = [label_stats(rows) for rows in per_seed if rows]
        if stats:
            print(f"| {label} | " + " | ".join(f"{np.mean([st[k] for st in stats]):.2f}" for k in keys) + " |")
    curves = [json.loads(f.read_text()) for f in sorted(out.glob("bc_curve_*.json"))]
    if curves:
        print()
        print("| BC labels | route completion (mean) | on the road (mean) | old completion (mean) |")
        print("|---|---|---|---|")
        for i, point in enumerate(curves[0]):
            print(f"| {point['labels']} | {np.mean([c[i]['route_completion'] for c in curves]):.2f} | "
                  f"{np.mean([c[i]['success_rate'] for c in curves]):.2f} | "
                  f"{np.mean([c[i]['old_completion'] for c in curves]):.2f} |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", default="base", choices=sorted(VARIANTS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--out", default="dagger_study")
    parser.add_argument("--bc", action="store_true", help="also record the labels of BC's 1,200-label data set")
    parser.add_argument("--summarise", action="store_true", help="print the tables of the runs in --out and stop")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if args.summarise:
        summarise(out)
        return
    out.mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        res = run(args.variant, seed, args.preset)
        (out / f"{args.variant}_{seed}.json").write_text(json.dumps(res))
        print(args.variant, seed, [round(r["route_completion"], 2) for r in res["rounds"]],
              [round(r["success_rate"], 2) for r in res["rounds"]], f"{res['cpu_time']:.0f} CPU-s")
        if args.bc:
            rows = expert_labels(DemoSpec(6, (0, 2, 4, 6, 8, 10)), seed, args.preset)
            (out / f"bc1200_{seed}.json").write_text(json.dumps(rows))
            curve = bc_curve(seed, args.preset)
            (out / f"bc_curve_{seed}.json").write_text(json.dumps(curve))
            print("bc", seed, [(c["labels"], round(c["route_completion"], 2), round(c["success_rate"], 2)) for c in curve])


if __name__ == "__main__":
    main()
