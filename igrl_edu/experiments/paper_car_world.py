"""Paper Sec. 5.2, "Real CARLA", run in our car world: PPO with the 4-layer MLP on (vx, vy, yaw) and eq. (8).

The paper ran this in CARLA for 100 epochs of 1000 steps (36 hours) and reached a mean
action of [0.28, +-0.003, 0.42] and about 0.84 reward per frame. CARLA is not available here:
``igrl_edu/CarWorld-v0`` (a pymunk car on a road map, spawned uniformly over its spawn points)
stands in for it. Because eq. (8) ignores the state, the task is the same one: learn to output
a* = (0, 0, 0.25) whatever the car is doing.

``igrl reproduce real-carla`` runs it over several seeds (Figure 3 and the Sec. 5.2 numbers);
the interface is ``igrl_edu.experiments.experiment``'s.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from igrl_edu.algorithms import ppo
from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.ppo import PPOConfig
from igrl_edu.algorithms.runner import evaluate_policy
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.rewards import paper_reward
from igrl_edu.experiments import paper_numbers as paper
from igrl_edu.experiments.experiment import SAMPLE_SECONDS, seeded
from igrl_edu.experiments.paper_fake_carla import curves_of, summarise_runs
from igrl_edu.experiments.reporting import band, epochs_to_threshold_cell, nan_for_none, pair, pyplot, save_figure
from igrl_edu.experiments.stats import first_epoch_reaching, format_ci
from igrl_edu.seeding import stream_seed

NAME = "real-carla"
METHODS = ("ppo",)
LABELS = {"ppo": "PPO, 4-layer MLP"}
COLOR = "tab:blue"
FIGURES = ("figure3.png",)

#: The paper's run: K = 100 epochs of 1000 steps, the 4-layer MLP (3 hidden layers of 64 and the
#: output layer) on (vx, vy, yaw); lr, cars, passes and minibatch are ours.
PAPER_PPO = PPOConfig(epochs=100, steps_per_epoch=1000, num_envs=4, lr=1e-3, update_epochs=10, minibatch_size=100,
                      network=NetworkConfig(arch="mlp", hidden=(64, 64, 64)))
#: Rough CPU seconds per env step of collection (the car world and one batched policy forward).
STEP_SECONDS = 1.8e-4


@dataclass(frozen=True)
class CarWorldPreset:
    """Settings of the car-world PPO run. ``ppo`` carries seed 0 and the CPU; a run sets its own."""

    name: str
    ppo: PPOConfig = PAPER_PPO  # the PPO run (cars driven together: its num_envs)
    threshold: float = 0.9  # reward per step counted as "reached"
    eval_episodes: int = 5  # deterministic evaluation episodes at the end


PRESETS = {
    "paper": CarWorldPreset(name="paper"),
    "quick": CarWorldPreset(name="quick"),  # already fast on a CPU: the paper's settings
    "lesson": CarWorldPreset(name="lesson"),  # lesson 08: the same
    "tiny": CarWorldPreset(name="tiny", ppo=dataclasses.replace(PAPER_PPO, epochs=3, steps_per_epoch=200, num_envs=2),
                           eval_episodes=1),
}


def methods(preset: CarWorldPreset) -> tuple:
    return METHODS


def run_method(method: str, seed: int, preset: CarWorldPreset, device: str = "cpu", quiet: bool = True) -> dict:
    """One PPO run (``method`` "ppo"); returns its curves and final numbers (JSON-ready)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")
    start = time.perf_counter()
    config = seeded(preset.ppo, seed, device)
    result = ppo.train(CAR_WORLD_ID, config, quiet=quiet, desc="PPO car world")
    train_time = time.perf_counter() - start
    det = evaluate_policy(CAR_WORLD_ID, result.policy, episodes=preset.eval_episodes, deterministic=True,
                          seed=stream_seed(seed, "evaluation"))  # the seed's own evaluation episodes
    out = {
        "method": "ppo",
        "seed": seed,
        **curves_of(result),
        "final_mean_action": result.history[-1]["mean_action"],
        "final_reward_per_step": result.history[-1]["reward_per_step"],
        "mean_action_reward": det["mean_reward_per_step"],
        "final_std": result.policy.std.tolist(),
        "epochs_to_threshold": first_epoch_reaching(result.column("reward_per_step"), preset.threshold),
        "wall_time": train_time,
        "interrupted": result.interrupted,
    }
    return out


def estimated_seconds(method: str, preset: CarWorldPreset) -> float:
    """A task's rough cost: collection and updates."""
    p = preset.ppo
    steps, sample = p.epochs * p.steps_per_epoch, SAMPLE_SECONDS["mlp"]
    return steps * (STEP_SECONDS + p.update_epochs * sample)


def preset_values(preset: CarWorldPreset) -> dict:
    """The preset's values as run.json, summary.json and the report name them."""
    p = preset.ppo
    return {"name": preset.name, "epochs": p.epochs, "steps_per_epoch": p.steps_per_epoch, "num_envs": p.num_envs,
            "lr": p.lr, "update_epochs": p.update_epochs, "minibatch_size": p.minibatch_size,
            "hidden": list(p.network.hidden), "threshold": preset.threshold, "eval_episodes": preset.eval_episodes}


def world_frame(seed: int = 0) -> np.ndarray:
    """An RGB frame of the car world (the counterpart of the paper's CARLA camera frame)."""
    import gymnasium as gym

    env = gym.make(CAR_WORLD_ID, render_mode="rgb_array")
    env.reset(seed=seed)
    for _ in range(15):
        env.step(np.array([0.0, 0.0, 0.25], dtype=np.float32))
    frame = env.render()
    env.close()
    return frame


def summarise(runs: list, settings: dict, seeds: int, machine: dict) -> dict:
    """Aggregate the per-seed runs into the summary.json structure (the one of ``paper_fake_carla``)."""
    return summarise_runs(NAME, runs, settings, seeds, machine, LABELS)


def figures(summary: dict, out_dir: str) -> list:
    """Figure 3: a frame of the car world, and the reward per step per epoch beside the paper's."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), gridspec_kw={"width_ratios": [1, 1.6]})
    axes[0].imshow(world_frame())
    axes[0].set_title("a frame of the car world (the stand-in for CARLA)")
    axes[0].axis("off")
    entry = summary["methods"]["ppo"]
    band(axes[1], entry["curves"]["reward_per_step"], COLOR, LABELS["ppo"], hi=1.0)
    axes[1].axhline(paper.REAL_CARLA_REWARD_PER_FRAME, color="tab:red", ls="--", label="paper, final ≈ 0.84 (CARLA)")
    axes[1].axhline(1.0, color="k", ls=":", lw=1, label="r(a*) = 1")
    axes[1].set(xlabel="epoch (1000 env steps each)", ylabel="average env reward per step",
                title="Figure 3 (reproduced): reward per step per epoch")
    axes[1].legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    paths = [save_figure(fig, out_dir, "figure3.png")]
    plt.close("all")
    return paths


def section(summary: dict) -> str:
    """The report's section: our numbers beside the paper's Sec. 5.2, and a verdict on the reward."""
    e, st, seeds = summary["methods"]["ppo"], summary["settings"], summary["seeds"]
    act = e["final_mean_action"]
    hours = e["wall_time"]["mean"] / 3600.0
    action = ", ".join(format_ci(m, h, 3) if m is not None else "n/a" for m, h in zip(act["mean"], nan_for_none(act["ci95"])))
    lines = ["## Real CARLA, in our car world (paper Sec. 5.2, Figure 3)", ""]
    lines += [
        f"CARLA is not available: `igrl_edu/CarWorld-v0` (a pymunk car on a road map, spawned uniformly over its spawn points) "
        f"stands in for it. PPO with the 4-layer MLP (hidden {tuple(st['hidden'])}) on (vx, vy, yaw), eq. (8); "
        f"{st['epochs']} epochs × {st['steps_per_epoch']} steps (paper: 100 × 1000), {st['num_envs']} cars, lr {st['lr']}, "
        f"{seeds} seeds (paper: the best of several runs).",
        "",
        "| | ours (mean ± 95% CI over seeds) | paper (CARLA) |",
        "|---|---|---|",
        f"| final mean action (steer, brake, throttle) | {action} | 0.28, ±0.003, 0.42 |",
        f"| reward per frame, last epoch (stochastic policy) | {format_ci(*pair(e['final_reward_per_step']))} | ≈ 0.84 |",
        f"| reward per frame of the deterministic policy | {format_ci(*pair(e['mean_action_reward']))} | – |",
        f"| eq. (8) at the final mean action | {paper_reward(act['mean']):.3f} | {paper_reward(paper.REAL_CARLA_MEAN_ACTION):.3f} |",
        f"| wall time per run | {e['wall_time']['mean']:.0f} s ({hours:.3f} h) | over 36 h |",
        f"| epochs to reward ≥ {st['threshold']} | {epochs_to_threshold_cell(e['epochs_to_threshold'], st['epochs'])} | – |",
        "",
    ]
    fr = pair(e["final_reward_per_step"])
    if np.isfinite(fr[1]) and fr[0] - fr[1] > paper.REAL_CARLA_REWARD_PER_FRAME:
        verdict = "above the paper's ≈ 0.84 (the whole 95% interval)"
    elif np.isfinite(fr[1]) and fr[0] + fr[1] < paper.REAL_CARLA_REWARD_PER_FRAME:
        verdict = "below the paper's ≈ 0.84 (the whole 95% interval)"
    else:
        verdict = "not distinguishable from the paper's ≈ 0.84"
    lines.append(
        f"Our final reward per frame is {verdict}. The reward ignores the state, so the task is to output one action; "
        "the car world's dynamics only change which states the MLP sees. The gap in wall time is the simulator's: a "
        "step of the car world costs tens of microseconds, where CARLA renders and simulates a town, and our cars "
        "share one batched forward pass."
    )
    return "\n".join(lines) + "\n" + "\n" + "Figure: `real-carla/figure3.png`.\n"
