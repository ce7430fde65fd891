"""The figures of the from-pixels comparison, drawn from its summary.json.

``learning_curves.png`` (route completion, success and distance along env steps), ``expert_labels.png``
(route completion against the expert labels and against the env steps each method used),
``paths.png`` (the paths driven from one spawn point) and ``camera.png`` (what the policy sees:
the expert's frames, and the last frames before a car left the road).
"""
from __future__ import annotations

import numpy as np

from igrl_edu.experiments.from_pixels.report import COLORS, color
from igrl_edu.experiments.reporting import band, pair, pyplot, save_figure

#: The figures ``figures`` writes.
FIGURES = ("learning_curves.png", "expert_labels.png", "paths.png", "camera.png")
#: The opacity of the 95% bands (lighter than the paper experiments' figures: more curves share a panel).
BAND_ALPHA = 0.2


def figures(summary: dict, out_dir: str) -> list:
    """Write learning_curves.png, expert_labels.png, paths.png and camera.png into ``out_dir``."""
    plt = pyplot()
    paths = [
        save_figure(_learning_curves(plt, summary), out_dir, "learning_curves.png"),
        save_figure(_expert_labels(plt, summary), out_dir, "expert_labels.png"),
        save_figure(_paths(plt, summary), out_dir, "paths.png"),
        save_figure(_camera(plt, summary), out_dir, "camera.png"),
    ]
    plt.close("all")
    return paths


def _x(entry: dict, key: str) -> np.ndarray:
    return np.asarray(entry["curves"][key][0], dtype=float)


def _learning_curves(plt, summary: dict):
    m, expert, st = summary["methods"], summary["expert"], summary["settings"]
    order = list(m)
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2))
    for ax, key, top in ((axes[0], "route_completion", 1.0), (axes[1], "success_rate", 1.0),
                         (axes[2], "mean_distance", np.inf)):
        for method, e in m.items():
            if method in ("bc", "dagger"):
                continue
            band(ax, e["curves"][key], color(method, order), e["label"], lo=0.0, hi=top, x=_x(e, "env_steps"), alpha=BAND_ALPHA)
        if "bc" in m:
            ax.axhline(m["bc"][key]["mean"], color=COLORS["bc"], ls="--", lw=1.2, label=f"{m['bc']['label']} (its start)")
        if "dagger" in m:
            e = m["dagger"]
            band(ax, e["curves"][key], COLORS["dagger"], e["label"] + " (its rollouts)", lo=0.0, hi=top,
                 x=_x(e, "env_steps"), marker="o", alpha=BAND_ALPHA)
        ax.axhline(expert.get(key, 1.0), color="k", ls=":", lw=1, label="scripted expert")
        ax.set_xlabel("env steps of the learner")
    axes[0].set(ylabel="route completion (share of the expert's route)", ylim=(-0.02, 1.02),
                title=f"Route completion from all {len(st['eval_spawn_indices'])} spawn points")
    axes[1].set(ylabel=f"success rate (completion ≥ {st['success_completion']:g} on the road)",
                ylim=(-0.02, 1.02), title="Success: most of the route, on the road")
    axes[2].set(ylabel="distance before leaving the road (m)", title="Distance driven")
    handles, labels = axes[0].get_legend_handles_labels()  # one legend below the panels: it covers no data
    fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=4, frameon=False)
    fig.suptitle(f"From pixels ({st['name']} preset): mean and 95% CI over {summary['seeds']} seeds")
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    return fig


def _expert_labels(plt, summary: dict):
    """Route completion against the expert data each method used, and against the env steps it drove."""
    m, st = summary["methods"], summary["settings"]
    order, key = list(m), "route_completion"
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6))
    ax = axes[0]
    for method in ("bc", "dagger"):
        if method in m:
            e = m[method]
            band(ax, e["curves"][key], COLORS[method], e["label"] + (" at several data sizes" if method == "bc"
                 else " per round"), lo=0.0, hi=1.0, x=_x(e, "expert_labels"), marker="o", alpha=BAND_ALPHA)
    for method, e in m.items():
        if method in ("bc", "dagger"):
            continue
        mean, half = pair(e[key])
        ax.errorbar([e["expert_labels"]["mean"]], [mean], yerr=[[0 if np.isnan(half) else half]], fmt="s",
                    color=color(method, order), capsize=3,
                    label=f"{e['label']} after {int(e['env_steps']['mean']):,} env steps")
    ax.axhline(st["threshold"], color="k", ls=":", lw=1, label=f"threshold {st['threshold']:g}")
    ax.set(xlabel="expert labels used (frames with the expert's action)", ylabel="route completion", ylim=(-0.02, 1.02),
           title="What expert data buys")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)  # below: no data covered
    ax = axes[1]
    for method, e in m.items():
        if method in ("rri", "rri_frozen", "ibrl", "ppo", "dagger"):
            band(ax, e["curves"][key], color(method, order), e["label"], lo=0.0, hi=1.0,
                 x=_x(e, "env_steps"), marker="o" if method == "dagger" else None, alpha=BAND_ALPHA)
    ax.axhline(st["threshold"], color="k", ls=":", lw=1)
    ax.set(xlabel="env steps of the learner", ylabel="route completion", ylim=(-0.02, 1.02),
           title=f"What env steps buy (all but PPO from the same {st['demos']['n_episodes'] * 200}-frame clone)")
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False)
    fig.suptitle(f"From pixels ({st['name']} preset): route completion, mean and 95% CI over {summary['seeds']} seeds",
                 fontsize=10)
    fig.tight_layout()
    return fig


def _paths(plt, summary: dict):
    from igrl_edu.envs.render import plot_road, plot_trajectory

    m, expert, st = summary["methods"], summary["expert"], summary["settings"]
    names = list(m)
    cols = min(4, len(names))
    rows = -(-len(names) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat[len(names):]:
        ax.axis("off")
    for ax, method in zip(axes.flat, names):
        plot_road(ax)
        plot_trajectory(ax, expert["path"], color="k", lw=1.5, ls="--")
        for path in m[method]["paths"]:
            plot_trajectory(ax, path, color=color(method, names), lw=1.2, alpha=0.8)
        ax.set_title(f"{m[method]['label']}", fontsize=8)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("y (m)", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.suptitle(f"Paths from spawn point {st['path_spawn']}, one per seed (dashed: the expert)", fontsize=10)
    fig.tight_layout()
    return fig


def _camera(plt, summary: dict):
    """The expert's camera frames along its path, and each method's last frames before it left the road."""
    m, expert = summary["methods"], summary["expert"]
    failing = [(k, e["failure_frames"]) for k, e in m.items() if e["failure_frames"] is not None]
    cols = max(len(expert["frames"]), max((len(f["frames"]) for _, f in failing), default=1))
    rows = 1 + len(failing)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 1.5 * rows + 0.4), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for j, (frame, step) in enumerate(zip(expert["frames"], expert["frame_steps"])):
        axes[0, j].imshow(np.asarray(frame, dtype=np.uint8))
        axes[0, j].set_title(f"expert, step {step}", fontsize=7)
    for i, (method, f) in enumerate(failing, start=1):
        for j, (frame, offset) in enumerate(zip(f["frames"], f["offsets"])):
            axes[i, j].imshow(np.asarray(frame, dtype=np.uint8))
            axes[i, j].set_title(f"{m[method]['label'][:24]}, seed {f['seed']}, spawn point {f['spawn_index']}\n"
                                 f"step {f['first_step'] + j}: offset {offset:+.1f} m", fontsize=6)
    fig.suptitle("What the policy sees: the newest camera frame before it acts at step t, and the car's offset "
                 "then (top: the expert; below: the last frames before leaving the road, recorded in the final "
                 "evaluation, from the first episode in which each method left it)", fontsize=8)
    fig.tight_layout()
    return fig
