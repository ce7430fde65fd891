"""``igrl reproduce pixels``: the runs of the from-pixels comparison as summary.json and a report section.

Every sentence of the section that compares methods is computed from the run's data: a
difference is claimed only when the 95% confidence intervals over seeds do not overlap, and
a seed that never reached a threshold is counted as such (censored at the budget), not left out.
"""
from __future__ import annotations

import json
from typing import Optional

import numpy as np

from igrl_edu.experiments.driving import RATES
from igrl_edu.experiments.from_pixels.preset import METRICS, PRESETS, preset_values, sigma_of
from igrl_edu.experiments.from_pixels.runs import TRAIN_KEYS, expert_run
from igrl_edu.experiments.reporting import compare, num, pair, rate_stat, stat, text
from igrl_edu.experiments.stats import format_ci, intervals_separate, median_with_censored

EXPERIMENT = "pixels"
BASE_LABELS = {
    "bc": "BC, π_IL (Alg. 1)",
    "dagger": "DAgger",
    "ppo": "PPO from scratch, π_PPO",
    "rri": "RRI, π_RRI",
    "rri_frozen": "RRI, convolutions frozen",
    "ibrl": "IBRL, π_IBRL",
    "dagger_geometric": "DAgger, β_i = 0.5^i",
    "ibrl_calibrated": "IBRL, σ_IL calibrated",
    "guided_dapg": "Guided PPO, DAPG",
    "guided_kickstart": "Guided PPO, Kickstarting",
}
#: What each method takes from the expert.
USES = {
    "bc": "a fixed set of expert frames",
    "dagger": "the same frames, then the expert queried at the frames the learner visits, every round",
    "ppo": "nothing: the lane reward only",
    "rri": "the clone's weights (its frames, once), then the reward",
    "rri_frozen": "the clone's weights, its convolutions kept, then the reward",
    "ibrl": "the clone's density as a reward bonus (eq. 6), plus the reward",
    "dagger_geometric": "as DAgger, the expert driving a share β_i of each round's steps",
    "ibrl_calibrated": "the clone's mean with σ_IL from held-out expert episodes (DART rule), as a reward bonus",
    "guided_dapg": "the clone's weights and its frames, a decaying behaviour-cloning term (forward KL)",
    "guided_kickstart": "the clone's weights and the clone as teacher on the learner's states (forward KL)",
}
COLORS = {"bc": "tab:gray", "dagger": "tab:purple", "ppo": "tab:blue", "rri": "tab:green",
          "rri_frozen": "tab:olive", "ibrl": "tab:orange", "dagger_geometric": "indigo",
          "ibrl_calibrated": "darkgoldenrod", "guided_dapg": "teal", "guided_kickstart": "crimson"}
SWEEP_COLORS = ("tab:red", "tab:brown", "tab:pink", "tab:cyan")


def label(method: str, bonus_lambda: Optional[float] = None) -> str:
    if method in BASE_LABELS:
        return BASE_LABELS[method] + (f" (λ = {bonus_lambda:g})" if method == "ibrl" and bonus_lambda else "")
    if sigma_of(method) is not None:
        return f"IBRL (σ_IL = {sigma_of(method):g})"
    return f"IBRL (λ = {float(method.split('_', 1)[1]):g})"


def color(method: str, methods: list) -> str:
    if method in COLORS:
        return COLORS[method]
    sweep = [m for m in methods if m not in COLORS]
    return SWEEP_COLORS[sweep.index(method) % len(SWEEP_COLORS)]


# --------------------------------------------------------------------------- summary.json
def reaching(values: list, budget: float) -> dict:
    """Env steps (or labels) to a threshold over seeds; None marks a seed that never got there.

    The median counts the censored seeds as "more than the budget"; it is None when half or
    more of the seeds never reached the threshold. The mean (and CI) is given only when every
    seed reached it.
    """
    n = len(values)
    hit = sorted(v for v in values if v is not None)
    median = median_with_censored(values) if n else None
    mean = stat(hit) if len(hit) == n and n else {"mean": None, "ci95": None}
    return {"per_seed": values, "reached": len(hit), "seeds": n, "median": median, "budget": budget,
            "mean": mean["mean"], "ci95": mean["ci95"]}


def summarise(runs: list, settings: dict, seeds: int, machine: dict, expert: Optional[dict] = None) -> dict:
    """Aggregate the (method, seed) runs of the from-pixels comparison into summary.json's structure.

    ``expert``: ``runs.expert_run(preset, seeds)`` (computed here from ``settings["name"]`` and the
    runs' seeds if None). Rates (``driving.RATES``) carry their interval clipped to [0, 1].
    """
    if expert is None:
        expert = expert_run(PRESETS[settings["name"]], sorted({r["seed"] for r in runs}))
    order = list(settings["methods"])
    methods = {}
    for method in sorted({r["method"] for r in runs}, key=order.index):
        rs = sorted((r for r in runs if r["method"] == method), key=lambda r: r["seed"])
        first = rs[0]
        entry = {
            "label": label(method, first.get("bonus_lambda")),
            "uses": USES.get(method, USES["ibrl"]),
            "seeds": [r["seed"] for r in rs],
            "expert_labels": stat([r["expert_labels"] for r in rs]),
            "env_steps": stat([r["env_steps"] for r in rs]),
            **{m: metric_stat(m, [_finite(r[m]) for r in rs]) for m in METRICS},
            "steps_to_threshold": reaching([r["steps_to_threshold"] for r in rs], settings["env_steps"]),
            "labels_to_threshold": reaching([r["labels_to_threshold"] for r in rs], None),
            "curves": _curves(rs),
            "completion_per_episode": [r["completion"] for r in rs],
            "success_per_episode": [r["success"] for r in rs],
            "on_road_per_episode": [r["on_road"] for r in rs],
            "distance_per_episode": [r["distance"] for r in rs],
            "paths": [r["path"] for r in rs],
            "failures": [None if r["failure"] is None else {k: v for k, v in r["failure"].items() if k != "frames"}
                         for r in rs],
            "policy_std": [r["policy_std"] for r in rs],
            "wall_time": stat([r["wall_time"] for r in rs]),
            "cpu_time": stat([r.get("cpu_time", float("nan")) for r in rs]),
        }
        shown = next((r for r in rs if r["failure"] is not None), None)  # one seed's frames, for the figure
        entry["failure_frames"] = None if shown is None else {**shown["failure"], "seed": shown["seed"]}
        if first.get("bonus_lambda") is not None:
            entry["bonus_lambda"] = first["bonus_lambda"]
        for key in ("sigma_il", "held_out_residual", "sigma_dart", "guide_weight"):  # the methods past the paper
            if key in first:
                entry[key] = [r[key] for r in rs]
        for key in (f"train_{k}" for k in TRAIN_KEYS):
            if key in first:
                entry[key] = [r[key] for r in rs]
        methods[method] = entry
    return {"experiment": EXPERIMENT, "seeds": seeds, "settings": settings, "machine": machine,
            "expert": expert, "methods": methods}


def metric_stat(metric: str, values: list) -> dict:
    """The ``stat`` of one metric over seeds: a rate with its interval clipped to [0, 1]; |offset| over the
    seeds in which some car moved (``moving_seeds`` says how many), None where none did."""
    if metric in RATES:
        return rate_stat(values)
    if metric == "mean_abs_offset":
        finite = [v for v in values if np.isfinite(v)]
        out = stat(finite) if finite else {"mean": None, "ci95": None}
        return {**out, "per_seed": [num(v) for v in values], "moving_seeds": len(finite)}
    return stat(values)


def _finite(x) -> float:
    """A metric as a float, NaN for None (|offset| where no car moved)."""
    return float("nan") if x is None else float(x)


def _curves(rs: list) -> dict:
    """Per-seed curves as lists: x axes (env steps, expert labels) and one list per metric."""
    keys = ("env_steps", "expert_labels", *METRICS)
    return {k: [[num(p[k]) for p in r["curve"]] for r in rs] for k in keys}


# --------------------------------------------------------------------------- report section
def _ci(stat: dict, digits: int = 2) -> str:
    return text(stat, digits)


def _reach_text(r: dict, unit: str = "") -> str:
    if r["seeds"] == 0:
        return "n/a"
    if r["reached"] == 0:
        return f"never (0/{r['seeds']})"
    if r["mean"] is not None:
        return f"{format_ci(*pair(r), 0)}{unit} (all {r['seeds']} seeds)"
    hit = ", ".join(f"{v:,.0f}" for v in sorted(v for v in r["per_seed"] if v is not None))
    median = "not reached" if r["median"] is None else f"{r['median']:,.0f}{unit}"
    return f"{r['reached']}/{r['seeds']} seeds (at {hit}{unit}); median {median}"


def _differs(a: dict, b: dict) -> bool:
    return intervals_separate(pair(a), pair(b))


def section(summary: dict) -> str:
    """The report's markdown section: settings, the table, and sentences computed from the data."""
    m, st, seeds, expert = summary["methods"], summary["settings"], summary["seeds"], summary["expert"]
    shape = "×".join(str(d) for d in st["image_shape"])
    demos = st["demos"]
    n_eval = len(st["eval_spawn_indices"]) * st["eval_repeats"]
    lines = ["## From pixels: the paper's plan of Sec. 4 on camera frames", ""]
    lines += [
        "The paper planned to train π_IL and π_PPO on camera images, derive π_RRI and π_IBRL from the clone and "
        "compare them on task performance and convergence; it never ran. Here: the car world's lane task (our "
        "stand-in for CARLA; lane reward, leaving the road ends the episode), the policy reading the dashboard "
        f"camera only (the last {st['frames']} frames of {shape} stacked, so that motion shows the speed), the "
        "scripted expert reading the car's state.",
        "",
        f"Settings: preset `{st['name']}`; CNN `{st['arch']}` for every policy and value; "
        f"π_IL cloned on {demos['n_episodes']} clean expert episodes from spawn point(s) "
        f"{', '.join(map(str, demos['spawn_points']))} ({demos['n_episodes'] * 200} frames), chosen so that cloning is "
        f"brittle; every RL method {st['env_steps']:,} env steps ({st['epochs']} epochs × {st['steps_per_epoch']}, "
        f"{st['num_envs']} cars, PPO lr {st['lr']} annealed, {st['update_epochs']} passes, minibatch {st['minibatch_size']}; "
        f"RRI's first {st['rri_value_warmup_epochs']} epochs train its critic only); IBRL λ = {st['bonus_lambda']} "
        f"(paper: 0.05) and λ ∈ {{{', '.join(f'{v:g}' for v in st['lambda_sweep'])}}}; DAgger {st['dagger_rounds']} "
        f"rounds of {st['dagger_num_envs']} × {st['dagger_steps_per_car']} learner steps, β = 1, 0, 0, …; "
        f"evaluation: one episode of {st['eval_max_steps']} steps from each of {n_eval} starts (every spawn point, "
        f"its initial speed from the seed's evaluation stream), deterministic policy; {seeds} seeds.",
        "",
    ]
    if st["name"] != "paper":
        lines += [_scaled_from(st), ""]
    threshold = st["threshold"]
    lines += [
        f"Route completion (the score): the metres an episode drove along the road before it ended, over the metres "
        f"the scripted expert drives from the same start (spawn point, initial speed) in {st['eval_max_steps']} steps, "
        f"capped at 1, as the CARLA leaderboard scores routes. Success: completion ≥ {st['success_completion']:g} "
        "without leaving the road. Stayed on road: on the road for the whole episode, however far it got (a parked "
        "car stays on the road). |offset|: over the episodes that drove at least half the route. Rates: mean and the "
        f"95% t interval over seeds, clipped to [0, 1]; the rest mean ± 95% half-width. Every method of a seed is "
        "scored on that seed's starts; each seed has its own.",
        "",
        f"| method | uses of the expert | expert labels | env steps | route completion | success rate | stayed on road | "
        f"distance (m) | \\|offset\\| (m) | reward/step | env steps to completion ≥ {threshold:g} |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        f"| scripted expert | privileged state | – | – | {expert['route_completion']:.2f} | {expert['success_rate']:.2f} | "
        f"{expert['on_road_rate']:.2f} | {expert['mean_distance']:.1f} | {expert['mean_abs_offset']:.2f} | "
        f"{expert['reward_per_step']:.2f} | – |",
    ]
    for method, e in m.items():
        if method == "bc":
            reach = "– (no RL)"
        elif method in ("dagger", "dagger_geometric"):
            reach = _reach_text(e["labels_to_threshold"], " labels") + f" within {st['dagger_rounds']} rounds"
        else:
            reach = _reach_text(e["steps_to_threshold"])
        lines.append(
            f"| {e['label']} | {e['uses']} | {e['expert_labels']['mean']:,.0f} | {e['env_steps']['mean']:,.0f} | "
            f"{_ci(e['route_completion'])} | {_ci(e['success_rate'])} | {_ci(e['on_road_rate'])} | "
            f"{_ci(e['mean_distance'], 1)} | {_ci(e['mean_abs_offset'])} | {_ci(e['reward_per_step'])} | {reach} |")
    lines += ["", "What this run shows:", ""]
    lines += [f"- {s}" for s in findings(summary)]
    lines += ["", "Figures: `pixels/expert_labels.png` (completion against expert labels and against env steps), "
              "`pixels/learning_curves.png`, `pixels/paths.png`, `pixels/camera.png`.", ""]
    return "\n".join(lines)


def _scaled_from(st: dict) -> str:
    """Which settings of this run differ from the paper preset's."""
    paper = json.loads(json.dumps(preset_values(PRESETS["paper"])))  # tuples as lists, as in a summary read back
    st = json.loads(json.dumps(st))
    changed = [key for key in paper if key not in ("name", "methods") and st.get(key) != paper[key]]
    return f"Scaled from the `paper` preset in `{st['name']}`: " + "; ".join(
        f"{key} {st.get(key)} instead of {paper[key]}" for key in changed) + "."


def findings(summary: dict) -> list:
    """The comparative sentences of the section, each computed from the summary."""
    m, st, seeds, expert = summary["methods"], summary["settings"], summary["seeds"], summary["expert"]
    out, threshold, budget = [], st["threshold"], st["env_steps"]
    score = "route completion"
    if "bc" in m:
        e = m["bc"]
        labels = e["curves"]["expert_labels"][0]
        done = np.asarray(e["curves"]["route_completion"], dtype=float).mean(axis=0)
        points = ", ".join(f"{c:.2f} at {int(n):,}" for n, c in zip(labels, done))
        out.append(f"Cloning along the expert-data axis (mean route completion over seeds, by expert labels): {points}. "
                   f"π_IL, the {int(e['expert_labels']['mean']):,}-frame clone that DAgger, RRI and IBRL start from, "
                   f"completes {_ci(e['route_completion'])} of the route (success {_ci(e['success_rate'])}).")
    if "dagger" in m and "bc" in m:
        d = m["dagger"]
        out.append("DAgger against its starting clone: " + compare(
            "DAgger", d["route_completion"], "π_IL", m["bc"]["route_completion"], score, seeds, 2))
        r = d["labels_to_threshold"]
        out.append(f"DAgger reached a route completion ≥ {threshold:g} in {r['reached']}/{r['seeds']} seeds within "
                   f"{st['dagger_rounds']} rounds ({int(d['expert_labels']['mean']):,} expert labels, "
                   f"{int(d['env_steps']['mean']):,} env steps of its own rollouts)"
                   + (f"; median {r['median']:,.0f} labels" if r["median"] is not None else "")
                   + f". Its final success rate: {_ci(d['success_rate'])}.")
    for method in ("rri", "rri_frozen", "ibrl"):
        if method in m and "bc" in m:
            e = m[method]
            out.append(f"{e['label']} against π_IL: " + compare(
                e["label"], e["route_completion"], "π_IL", m["bc"]["route_completion"], score, seeds, 2)
                + f" Route completion ≥ {threshold:g}: {_reach_text(e['steps_to_threshold'])} within {budget:,} env "
                f"steps, with no expert labels beyond π_IL's; final success rate {_ci(e['success_rate'])}.")
    if "ppo" in m:
        e = m["ppo"]
        out.append(f"PPO from scratch: route completion ≥ {threshold:g} {_reach_text(e['steps_to_threshold'])} within "
                   f"{budget:,} env steps; final route completion {_ci(e['route_completion'])}, success "
                   f"{_ci(e['success_rate'])}, distance {_ci(e['mean_distance'], 1)} m.")
        for method in ("rri", "ibrl", "dagger"):
            if method in m:
                out.append(f"{m[method]['label']} against PPO from scratch: " + compare(
                    m[method]["label"], m[method]["route_completion"], "PPO", e["route_completion"], score, seeds, 2))
    if "rri" in m and "rri_frozen" in m:
        out.append("Freezing the convolutions (Sec. 6.1): " + compare(
            "frozen RRI", m["rri_frozen"]["route_completion"], "RRI", m["rri"]["route_completion"], score, seeds, 2))
    sweep = sorted((e["bonus_lambda"], k) for k, e in m.items()
                   if e.get("bonus_lambda") is not None and "sigma_il" not in e)  # the paper-form IBRL at each lambda
    if len(sweep) > 1:
        cells = "; ".join(f"λ = {lam:g}: route completion {_ci(m[k]['route_completion'])}, distance "
                          f"{_ci(m[k]['mean_distance'], 1)} m" for lam, k in sweep)
        apart = [(a, b) for i, (_, a) in enumerate(sweep) for _, b in sweep[i + 1:]
                 if _differs(m[a]["route_completion"], m[b]["route_completion"])]
        verdict = ("the route completion differs (95% intervals apart) between " + ", and between ".join(
                   f"λ = {m[a]['bonus_lambda']:g} and {m[b]['bonus_lambda']:g}" for a, b in apart)) if apart else \
            f"no two λ can be told apart in route completion with {seeds} seeds"
        out.append(f"The λ sweep: {cells}; {verdict}.")
    for e in m.values():
        if e.get("bonus_lambda") is not None and e.get("train_bonus_per_step"):
            bonus = float(np.mean([np.mean(b) for b in e["train_bonus_per_step"]]))
            reward = float(np.mean([np.mean(r) for r in e["train_reward_per_step"]]))
            sigma = float(np.mean(e["policy_std"]))
            moved = ""
            if e.get("train_policy_step"):
                steps = np.asarray(e["train_policy_step"], dtype=float)  # (seeds, epochs)
                kls = np.asarray(e["train_approx_kl"], dtype=float)
                moved = (f"; its update moved the policy's parameters by {np.nanmedian(steps):.2g} per epoch "
                         f"(median over epochs and seeds; smallest seed median {np.nanmin(np.nanmedian(steps, 1)):.2g}) "
                         f"with an approx. KL of {np.nanmedian(kls):.2g} per epoch")
            out.append(f"{e['label']}: during training the eq. (6) bonus averaged {bonus:.3g} per step against a lane "
                       f"reward of {reward:.2f} per step ({abs(bonus) / max(reward, 1e-9):.3g} times as large){moved}; "
                       f"the final policy σ (mean over components and seeds) is {sigma:.2f}, from "
                       f"{np.exp(st['ppo_init_log_std']):.2f} at the start.")
    for method, e in m.items():
        on_road, done = e["on_road_rate"]["mean"], e["route_completion"]["mean"]
        if on_road is not None and on_road >= 0.5 and done < 0.5:
            out.append(f"{e['label']} keeps to the road without getting far: it stayed on the road in "
                       f"{_ci(e['on_road_rate'])} of the episodes but completed {_ci(e['route_completion'])} of the "
                       "route (its cars stop or crawl): not a success.")
    out += _past_the_paper(summary)
    out += _aims(summary)
    spawns = [k for _ in range(st["eval_repeats"]) for k in st["eval_spawn_indices"]]  # the order of the episodes
    where = []
    for e in m.values():
        failed = np.asarray([[1 - ok for ok in run] for run in e["success_per_episode"]])  # (seeds, episodes)
        often = [k for k in sorted(set(spawns)) if failed[:, [i for i, s in enumerate(spawns) if s == k]].mean() >= 0.5]
        if often:
            where.append(f"{e['label']}: {', '.join(map(str, often))}")
    if where:
        out.append("Spawn points from which the car fails (does not complete 0.9 of the route on the road) in at least "
                   "half of the seeds' episodes — " + "; ".join(where) + ".")
    fails = [e for e in m.values() if e["failure_frames"] is not None]
    if fails:
        where = "; ".join(f"{e['label']}: seed {e['failure_frames']['seed']} from spawn point "
                          f"{e['failure_frames']['spawn_index']} after {e['failure_frames']['distance']:.0f} m"
                          for e in fails)
        out.append(f"Where cars leave the road (the first such episode of one seed's final evaluation; its last "
                   f"frames, as the policy saw them, are in `pixels/camera.png`): {where}.")
    return out


def _past_the_paper(summary: dict) -> list:
    """Sentences on the methods past the paper, each against the method it changes (computed from the summary)."""
    m, seeds = summary["methods"], summary["seeds"]
    score, out = "route completion", []
    if "ibrl_calibrated" in m:
        e = m["ibrl_calibrated"]
        sigma = np.asarray(e["sigma_il"], dtype=float)  # (seeds, A)
        out.append(f"The calibrated σ_IL (per component, mean over seeds): {', '.join(f'{v:.3f}' for v in sigma.mean(0))} "
                   f"(range {sigma.min():.3f}–{sigma.max():.3f}), from the clone's held-out residual "
                   f"{', '.join(f'{v:.3f}' for v in np.mean(e['held_out_residual'], axis=0))} and σ_DART "
                   f"{np.mean(e['sigma_dart']):.3f}.")
    pairs = [("ibrl_calibrated", "ibrl"), ("ibrl_calibrated", "ppo"), ("guided_dapg", "ppo"), ("guided_dapg", "rri"),
             ("guided_kickstart", "ppo"), ("guided_kickstart", "rri"), ("dagger_geometric", "dagger"),
             ("dagger_geometric", "bc")]
    for a, b in pairs:
        if a in m and b in m:
            out.append(f"{m[a]['label']} against {m[b]['label']}: " + compare(
                m[a]["label"], m[a]["route_completion"], m[b]["label"], m[b]["route_completion"], score, seeds, 2))
    return out


def _aims(summary: dict) -> list:
    """The comparison's aims, each stated as met or not met by this run: route completion and success.

    The aims: DAgger >= 0.95 within 3 rounds from the small clone; RRI and IBRL >= 0.9 within the
    env-step budget with no expert label beyond the clone's.
    """
    m, st = summary["methods"], summary["settings"]
    out = []

    def verdict(e: dict, level: float) -> str:
        return "; ".join(f"{what} {_ci(e[key])}: {'met' if e[key]['mean'] >= level else 'not met'}"
                         for what, key in (("route completion", "route_completion"), ("success", "success_rate")))

    if "dagger" in m:
        out.append(f"Aim: DAgger ≥ 0.95 within 3 rounds from the small clone — after {st['dagger_rounds']} rounds, "
                   f"{verdict(m['dagger'], 0.95)}.")
    for method in ("rri", "ibrl"):
        if method in m:
            out.append(f"Aim: {m[method]['label']} ≥ 0.9 within the budget with no further labels — after "
                       f"{st['env_steps']:,} env steps, {verdict(m[method], 0.9)}.")
    return out
