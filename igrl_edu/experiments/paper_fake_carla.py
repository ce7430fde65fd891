"""Paper Sec. 5.1: baseline PPO vs IBRL on Fake CARLA (plus cloning alone and RRI).

One run of one method with one seed is ``run_method(method, seed, preset)``; ``igrl reproduce
fake-carla`` runs every method over several seeds and reports them with ``summarise``,
``figures`` (Figure 2, and every method's reward and sigma) and ``section`` (the Sec. 5.1
table, the paper's numbers beside ours). The interface: ``igrl_edu.experiments.experiment``.

Methods:
    ``bc``    Algorithm 1 alone: the clone of the Gaussian expert N(a*, 0.05 I).
    ``ppo``   baseline PPO from a random network (the paper's "Base").
    ``ibrl``  PPO on the eq. (6) reward with lambda = 0.05 towards the clone (the paper's "IBRL").
    ``rri``   PPO started from the clone's weights (the paper could not run it).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from igrl_edu.algorithms import ibrl, imitation, ppo, rri
from igrl_edu.algorithms.config import NetworkConfig
from igrl_edu.algorithms.imitation import ImitationConfig
from igrl_edu.algorithms.ppo import PPOConfig
from igrl_edu.algorithms.runner import evaluate_policy
from igrl_edu.envs import FAKE_CARLA_ID
from igrl_edu.envs.experts import GaussianExpert
from igrl_edu.envs.fake_carla import PAPER_IMAGE_SHAPE
from igrl_edu.envs.rewards import paper_reward
from igrl_edu.experiments import paper_numbers as paper
from igrl_edu.experiments.experiment import SAMPLE_SECONDS, seeded
from igrl_edu.experiments.reporting import (
    band,
    compare,
    epochs_to_threshold_cell,
    nan_for_none,
    num,
    pair,
    pyplot,
    save_figure,
    stat,
    vec_stat,
)
from igrl_edu.experiments.stats import first_epoch_reaching, format_ci, intervals_separate, mean_ci
from igrl_edu.seeding import stream_seed

NAME = "fake-carla"
METHODS = ("bc", "ppo", "ibrl", "rri")
METHOD_LABELS = {"bc": "Cloning (Alg. 1)", "ppo": "Baseline PPO", "ibrl": "IBRL (λ = 0.05)", "rri": "RRI"}
COLORS = {"bc": "tab:gray", "ppo": "tab:blue", "ibrl": "tab:orange", "rri": "tab:green"}
FIGURES = ("figure2.png", "methods.png")

#: The paper's PPO run, shared by ppo, ibrl and rri ("held the training hyperparameters fixed"):
#: K = 150 epochs of 1000 steps, the CNN of ref. [4]; lr, passes and minibatch are ours.
PAPER_PPO = PPOConfig(epochs=150, steps_per_epoch=1000, num_envs=10, lr=1e-3, update_epochs=5, minibatch_size=250,
                      network=NetworkConfig(arch="cil"))
#: Algorithm 1 (bc, and the clone that ibrl and rri start from): K = 10 epochs, n = 64, eta = 1e-3.
PAPER_IMITATION = ImitationConfig(epochs=10, batch_size=64, lr=1e-3, network=NetworkConfig(arch="cil"))
#: Rough CPU seconds per env step of collection (the world and one batched policy forward).
STEP_SECONDS = 1.2e-4


@dataclass(frozen=True)
class FakeCarlaPreset:
    """Settings of the Fake CARLA experiment: the configs every method shares, and the task's own.

    The configs carry seed 0 and the CPU; a run sets its own (``experiment.seeded``).
    """

    name: str
    image_shape: tuple = PAPER_IMAGE_SHAPE  # (C, H, W) of the random images (paper: 3 x 88 x 200)
    ppo: PPOConfig = PAPER_PPO  # the PPO run of ppo, ibrl and rri (its network: the policy/value CNN)
    imitation: ImitationConfig = PAPER_IMITATION  # Algorithm 1: bc, and the clone of ibrl and rri
    bonus_lambda: float = 0.05  # lambda of eq. (6) (paper: 0.05)
    demo_steps: int = 5000  # expert (state, action) pairs for cloning
    threshold: float = 0.8  # reward per step that counts as "reached" for epochs-to-threshold
    eval_steps: int = 1000  # steps of the final evaluation (one episode)

    def __post_init__(self):
        if self.ppo.network.arch != self.imitation.network.arch:
            raise ValueError(f"FakeCarlaPreset: PPO and cloning must train the same network; got "
                             f"{self.ppo.network.arch!r} and {self.imitation.network.arch!r}")

    @property
    def arch(self) -> str:
        """The network of every policy and value: "cil" (the paper's ref. [4]), "small_cnn" or "mlp"."""
        return self.ppo.network.arch


def _with_network(config, arch: str, **changes):
    return dataclasses.replace(config, network=NetworkConfig(arch=arch), **changes)


PRESETS = {
    # The paper's settings. For a GPU: one forward+backward of the CIL CNN on 1000 images takes
    # about 20 s on a 2-core CPU.
    "paper": FakeCarlaPreset(name="paper"),
    # Scaled for a 2-core CPU: images 1/8 of the paper's per side (3 x 11 x 25) and a
    # two-layer CNN; the same epochs, batch, lambda and PPO settings as "paper".
    "quick": FakeCarlaPreset(name="quick", image_shape=(3, 11, 25), ppo=_with_network(PAPER_PPO, "small_cnn"),
                             imitation=_with_network(PAPER_IMITATION, "small_cnn")),
    # For lesson 07 (its 3 seeds x 4 methods in about a minute on 2 cores): the quick preset with a
    # third of the paper's epochs.
    "lesson": FakeCarlaPreset(name="lesson", image_shape=(3, 11, 25), ppo=_with_network(PAPER_PPO, "small_cnn", epochs=50),
                              imitation=_with_network(PAPER_IMITATION, "small_cnn")),
    # Seconds: for tests and smoke runs only.
    "tiny": FakeCarlaPreset(
        name="tiny", image_shape=(1, 4, 5),
        ppo=_with_network(PAPER_PPO, "mlp", epochs=3, steps_per_epoch=200, num_envs=2, minibatch_size=100),
        imitation=_with_network(PAPER_IMITATION, "mlp", epochs=2), demo_steps=400, eval_steps=200,
    ),
}


def methods(preset: FakeCarlaPreset) -> tuple:
    return METHODS


def env_kwargs(preset: FakeCarlaPreset) -> dict:
    return {"image_shape": tuple(preset.image_shape), "max_episode_steps": preset.ppo.steps_per_epoch}


def ppo_config(preset: FakeCarlaPreset, seed: int, device: str) -> PPOConfig:
    """The PPO run shared by ppo, ibrl and rri ("held the training hyperparameters fixed"), for one seed."""
    return seeded(preset.ppo, seed, device)


def clone_expert(preset: FakeCarlaPreset, seed: int, device: str = "cpu", quiet: bool = True):
    """Algorithm 1 on demonstrations of the Gaussian expert; returns the TrainResult."""
    env = gym.make(FAKE_CARLA_ID, **env_kwargs(preset))
    expert = GaussianExpert(seed=stream_seed(seed, "expert_noise"))  # its samples: a stream of the seed's own
    demos = imitation.collect_demonstrations(env, expert, preset.demo_steps, seed=seed)
    env.close()
    return imitation.train(demos, seeded(preset.imitation, seed, device), quiet=quiet, desc="cloning")


def run_method(method: str, seed: int, preset: FakeCarlaPreset, device: str = "cpu", quiet: bool = True) -> dict:
    """Train ``method`` with ``seed``; return its curves and final numbers (JSON-ready)."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}; got {method!r}")
    start = time.perf_counter()
    kwargs = env_kwargs(preset)
    clone = clone_expert(preset, seed, device) if method != "ppo" else None
    result = None
    if method == "bc":
        policy = clone.policy
    elif method == "ppo":
        result = ppo.train(FAKE_CARLA_ID, ppo_config(preset, seed, device), env_kwargs=kwargs, quiet=quiet, desc="PPO")
    elif method == "ibrl":
        cfg = ibrl.IBRLConfig(ppo=ppo_config(preset, seed, device), bonus_lambda=preset.bonus_lambda)
        result = ibrl.train(FAKE_CARLA_ID, clone.policy, cfg, env_kwargs=kwargs, quiet=quiet)
    else:
        cfg = rri.RRIConfig(ppo=ppo_config(preset, seed, device))  # the clone's sigma kept
        result = rri.train(FAKE_CARLA_ID, clone.policy, cfg, env_kwargs=kwargs, quiet=quiet)
    if result is not None:
        policy = result.policy
    eval_kwargs = dict(kwargs, max_episode_steps=preset.eval_steps)
    # the same evaluation episode for every method of a seed (paired), another one for every seed
    eval_seed = stream_seed(seed, "evaluation")
    stochastic = evaluate_policy(FAKE_CARLA_ID, policy, episodes=1, deterministic=False, seed=eval_seed,
                                 env_kwargs=eval_kwargs)
    deterministic = evaluate_policy(FAKE_CARLA_ID, policy, episodes=1, deterministic=True, seed=eval_seed,
                                    env_kwargs=eval_kwargs)
    out = {
        "method": method,
        "seed": seed,
        "final_mean_action": deterministic["mean_action"],  # mean over states of clip(mu(s))
        "expected_reward": stochastic["mean_reward_per_step"],  # E_{a ~ pi}[r(clip(a))]
        "mean_action_reward": deterministic["mean_reward_per_step"],  # r of the deterministic policy
        "final_std": policy.std.tolist(),
        "wall_time": time.perf_counter() - start,
    }
    if result is not None:
        out.update(curves_of(result))
        out["final_reward_per_step"] = out["reward_per_step"][-1]
        out["epochs_to_threshold"] = first_epoch_reaching(out["reward_per_step"], preset.threshold)
        out["interrupted"] = result.interrupted
    else:
        out["final_reward_per_step"] = stochastic["mean_reward_per_step"]
        out["il_history"] = [{k: row[k] for k in ("epoch", "train_loss", "val_loss")} for row in clone.history]
    return out


def curves_of(result) -> dict:
    """Per-epoch curves of a PPO-family run, and its whole history (losses, clip fraction... for TensorBoard).

    The car-world run (``paper_car_world``) records its curves the same way.
    """
    return {
        "reward_per_step": result.column("reward_per_step").tolist(),
        "bonus_per_step": result.column("bonus_per_step").tolist(),
        "mean_action": [row["mean_action"] for row in result.history],
        "policy_std": [row["policy_std"] for row in result.history],
        "approx_kl": result.column("approx_kl").tolist(),
        "history": [dict(row) for row in result.history],
    }


def estimated_seconds(method: str, preset: FakeCarlaPreset) -> float:
    """A task's rough cost from its preset: collection, updates, cloning (bc, ibrl, rri) and evaluation."""
    step, sample = STEP_SECONDS, SAMPLE_SECONDS[preset.arch]
    cost = 2 * preset.eval_steps * step  # the stochastic and the deterministic evaluation
    if method != "ppo":  # Algorithm 1 first: demonstrations, then its epochs over them
        cost += preset.demo_steps * step + preset.imitation.epochs * preset.demo_steps * sample
    if method != "bc":
        steps = preset.ppo.epochs * preset.ppo.steps_per_epoch
        cost += steps * (step + preset.ppo.update_epochs * sample)
        if method == "ibrl":  # pi_IL's forward pass for the eq. (6) bonus
            cost += steps * sample / 3
    return cost


def preset_values(preset: FakeCarlaPreset) -> dict:
    """The preset's values as run.json, summary.json and the report name them."""
    p, il = preset.ppo, preset.imitation
    return {
        "name": preset.name, "image_shape": list(preset.image_shape), "arch": preset.arch,
        "epochs": p.epochs, "steps_per_epoch": p.steps_per_epoch, "num_envs": p.num_envs, "lr": p.lr,
        "update_epochs": p.update_epochs, "minibatch_size": p.minibatch_size, "bonus_lambda": preset.bonus_lambda,
        "demo_steps": preset.demo_steps, "il_epochs": il.epochs, "il_batch_size": il.batch_size, "il_lr": il.lr,
        "threshold": preset.threshold, "eval_steps": preset.eval_steps,
    }


# ---------------------------------------------------------------------------------------------
# summary.json
# ---------------------------------------------------------------------------------------------


def summarise(runs: list, settings: dict, seeds: int, machine: dict) -> dict:
    """Aggregate the per-seed runs into the summary.json structure."""
    return summarise_runs(NAME, runs, settings, seeds, machine, METHOD_LABELS)


def summarise_runs(experiment: str, runs: list, settings: dict, seeds: int, machine: dict, labels: dict) -> dict:
    """The summary.json of the paper's experiments (this one and ``paper_car_world``): per method,
    its final numbers as ``reporting.stat`` dicts and its curves per seed; ``labels`` names the
    methods, in table order."""
    methods = {}
    for method in sorted({r["method"] for r in runs}, key=list(labels).index):
        rs = [r for r in runs if r["method"] == method]
        entry = {
            "label": labels[method],
            "seeds": [r["seed"] for r in rs],
            "final_mean_action": vec_stat([r["final_mean_action"] for r in rs]),
            "final_reward_per_step": stat([r["final_reward_per_step"] for r in rs]),
            "mean_action_reward": stat([r["mean_action_reward"] for r in rs]),
            "final_std": vec_stat([r["final_std"] for r in rs]),
            "wall_time": stat([r["wall_time"] for r in rs]),
        }
        if "expected_reward" in rs[0]:
            entry["expected_reward"] = stat([r["expected_reward"] for r in rs])
        if "reward_per_step" in rs[0]:
            reached = [r["epochs_to_threshold"] for r in rs]
            hit = [e for e in reached if e is not None]
            m, h = mean_ci(hit) if hit else (float("nan"), float("nan"))
            entry["epochs_to_threshold"] = {
                "threshold": settings["threshold"], "per_seed": reached, "reached": len(hit),
                "mean": num(m), "ci95": num(h),
            }
            entry["curves"] = {
                key: [r[key] for r in rs]
                for key in ("reward_per_step", "bonus_per_step", "mean_action", "policy_std", "approx_kl")
            }
        else:
            entry["il_history"] = [r.get("il_history") for r in rs]
        methods[method] = entry
    return {"experiment": experiment, "seeds": seeds, "settings": settings, "machine": machine, "methods": methods}


# ---------------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------------


def figures(summary: dict, out_dir: str) -> list:
    """Figure 2 as in the paper (baseline left, IBRL right) and every method's reward and sigma."""
    plt = pyplot()
    paths = []
    methods = summary["methods"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, method in zip(axes, ("ppo", "ibrl")):
        if method in methods:
            band(ax, methods[method]["curves"]["reward_per_step"], COLORS[method], methods[method]["label"], hi=1.0)
        ax.set_xlabel("epoch (1000 env steps each)")
        ax.set_title(methods.get(method, {}).get("label", method))
        ax.axhline(1.0, color="k", ls=":", lw=1, label="r(a*) = 1")
        ax.legend(loc="lower right", fontsize=8)
    axes[0].set_ylabel("average env reward per step")
    fig.suptitle("Figure 2 (reproduced): Fake CARLA, mean and 95% CI over seeds")
    fig.tight_layout()
    paths.append(save_figure(fig, out_dir, "figure2.png"))
    # All methods, reward and policy std
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for method, entry in methods.items():
        if "curves" in entry:
            band(axes[0], entry["curves"]["reward_per_step"], COLORS[method], entry["label"], hi=1.0)
            std = np.asarray(entry["curves"]["policy_std"]).mean(axis=2)  # mean over action components
            band(axes[1], std, COLORS[method], entry["label"], lo=0.0)
        else:
            axes[0].axhline(entry["final_reward_per_step"]["mean"], color=COLORS[method], ls="--", label=f"{entry['label']} (expected reward)")
            axes[1].axhline(np.mean(entry["final_std"]["mean"]), color=COLORS[method], ls="--", label=entry["label"])
    axes[0].set(xlabel="epoch", ylabel="average env reward per step", title="All methods")
    axes[1].set(xlabel="epoch", ylabel="policy std σ (mean over components)", title="Spread of the policy")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    paths.append(save_figure(fig, out_dir, "methods.png"))
    plt.close("all")
    return paths


# ---------------------------------------------------------------------------------------------
# report.md
# ---------------------------------------------------------------------------------------------


def section(summary: dict) -> str:
    """The report's section: settings, the Sec. 5.1 table beside the paper's, and what the run shows."""
    m, st, seeds = summary["methods"], summary["settings"], summary["seeds"]
    lines = ["## Fake CARLA (paper Sec. 5.1, Figure 2 and the table)", ""]
    lines += [
        f"Settings: preset `{st['name']}`; images {tuple(st['image_shape'])} (paper: (3, 88, 200)); "
        f"network `{st['arch']}` (paper: the CNN of ref. [4], `cil`); {st['epochs']} epochs × {st['steps_per_epoch']} steps "
        f"(paper: 150 × 1000); λ = {st['bonus_lambda']} (paper: 0.05); {seeds} seeds (paper: 1 run); "
        f"PPO lr {st['lr']}, {st['update_epochs']} update epochs, minibatch {st['minibatch_size']}, {st['num_envs']} envs, "
        f"the same for every method; cloning on {st['demo_steps']} expert pairs, {st['il_epochs']} epochs.",
        "",
    ]
    if st["name"] != "paper":
        ref = preset_values(PRESETS["paper"])
        diffs = [f"{k} {st[k]} (paper preset: {ref[k]})" for k in ref if k != "name" and st.get(k) != ref[k]]
        lines += [f"Scaled from the `paper` preset in preset `{st['name']}`: " + "; ".join(diffs) + ".", ""]
    lines += [
        "Mean predicted action at the end (mean over the final states of clip(μ(s)); mean ± 95% CI over seeds):",
        "",
        "| method | steer | brake | throttle | paper (str, brk, thr) | eq. (8) at the mean action | reward/step, deterministic policy | E[r] under π | final reward/step (training) | policy σ (str, brk, thr) | epochs to reward ≥ %.2f |" % st["threshold"],
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, e in m.items():
        act = e["final_mean_action"]
        cells = [format_ci(mu, h) for mu, h in zip(act["mean"], nan_for_none(act["ci95"]))]
        ref = paper.FAKE_CARLA_TABLE.get(key)
        ref_s = ", ".join(f"{v:g}" for v in ref) if ref else "not run"
        exp_r = format_ci(*pair(e["expected_reward"])) if "expected_reward" in e else "n/a"
        std = ", ".join(f"{v:.3f}" for v in e["final_std"]["mean"])
        ett = e.get("epochs_to_threshold")
        ett_s = "n/a (no RL)" if ett is None else epochs_to_threshold_cell(ett, st["epochs"])
        lines.append(
            f"| {e['label']} | {cells[0]} | {cells[1]} | {cells[2]} | {ref_s} | {paper_reward(act['mean']):.3f} | {format_ci(*pair(e['mean_action_reward']))} | "
            f"{exp_r} | {format_ci(*pair(e['final_reward_per_step']))} | {std} | {ett_s} |"
        )
    lines += ["", "Under eq. (8) the paper's own final actions score r(Base) = %.3f and r(IBRL) = %.3f." % (
        paper_reward(paper.FAKE_CARLA_TABLE["ppo"]), paper_reward(paper.FAKE_CARLA_TABLE["ibrl"])), ""]
    lines += ["What this run shows:", ""]
    if "ppo" in m and "ibrl" in m:
        lines.append("- Final reward per step: " + compare("IBRL", m["ibrl"]["final_reward_per_step"], "baseline PPO", m["ppo"]["final_reward_per_step"], "final reward per step", seeds))
        lines.append("- Deterministic policy (always the mean action): " + compare("IBRL", m["ibrl"]["mean_action_reward"], "baseline PPO", m["ppo"]["mean_action_reward"], "reward per step of the deterministic policy", seeds))
        ei, ep = m["ibrl"]["epochs_to_threshold"], m["ppo"]["epochs_to_threshold"]
        if ei["reached"] == seeds and ep["reached"] == seeds:
            lines.append("- Speed: " + compare("IBRL", ei, "baseline PPO", ep, f"number of epochs to reach {st['threshold']}", seeds, digits=1).replace("higher", "larger"))
        else:
            lines.append(f"- Speed (epochs to reach {st['threshold']}; some seeds never did): IBRL {epochs_to_threshold_cell(ei, st['epochs'])}; "
                         f"baseline PPO {epochs_to_threshold_cell(ep, st['epochs'])}.")
        si, sp = np.mean(m["ibrl"]["final_std"]["mean"]), np.mean(m["ppo"]["final_std"]["mean"])
        spread = f"- Spread: the final policy σ (mean over components) is {si:.3f} for IBRL and {sp:.3f} for baseline PPO"
        if "bc" in m:
            sc = np.mean(m["bc"]["final_std"]["mean"])
            closer = "IBRL's" if abs(si - sc) < abs(sp - sc) else "baseline PPO's"
            spread += f"; the clone's σ is {sc:.3f}, and {closer} σ is the closer to it"
        lines.append(
            spread + ". In expectation the eq. (6) bonus is −λ·KL(π_θ‖π_IL) = λ(E[log π_IL] + H[π_θ]): a pull towards "
            "the clone plus an entropy term that keeps σ from collapsing; added to eq. (8), its optimum lies between a* and the clone. Under eq. (8), whose optimum is one deterministic action, "
            "σ costs env reward per step wherever the mean lies inside the action box; the reward of the deterministic "
            "policy does not depend on σ."
        )
        brake_clipped = m["ppo"]["final_mean_action"]["mean"][1] < 0.005
        ppo_wins = intervals_separate(pair(m["ppo"]["final_reward_per_step"]), pair(m["ibrl"]["final_reward_per_step"])) and (
            m["ppo"]["final_reward_per_step"]["mean"] > m["ibrl"]["final_reward_per_step"]["mean"])
        if brake_clipped and si < sp and ppo_wins:
            lines.append(
                "- Why baseline PPO scores more per step with the larger σ: its raw brake mean is pushed below the box "
                "(clip(μ) = 0 in the table), so most brake samples are clipped to 0, where eq. (8) costs nothing; IBRL "
                "keeps its brake mean inside the box, near the clone's, and pays for its spread on both sides."
            )
        paper_says = "the paper found IBRL better than the baseline (higher reward, final action closer to a*)"
        lines.append(f"- Versus the paper: {paper_says}; compare the rows above. The paper ran one seed of each; its baseline had not converged after 150 epochs (r = 0.774 at its final mean action).")
    if "rri" in m and "bc" in m:
        lines.append("- RRI versus cloning alone: " + compare("RRI", m["rri"]["final_reward_per_step"], "cloning", m["bc"]["final_reward_per_step"], "reward per step (RRI: last training epoch; cloning: evaluation)", seeds))
    return "\n".join(lines) + "\n" + "\n" + "Figures: `fake-carla/figure2.png`, `fake-carla/methods.png`.\n"
