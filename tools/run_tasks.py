"""Run some tasks of ``igrl reproduce`` into a results folder's ``tasks/``, and summarise the sigma_IL sweep.

``igrl reproduce`` saves each finished (experiment, method, seed) as ``DIR/tasks/<key>.json``
and runs only the tasks without one. This tool runs a chosen set of them the same way (the same
``driver.run_task``, the same file), so that they can be added to a folder whose other tasks
ran elsewhere, or run a study whose methods are not the comparison's (the from-pixels sigma_IL
sweep, ``PixelPreset.sigma_sweep``, ``sigma_methods``: IBRL with pi_IL's sigma fixed per run). A task already saved
in DIR is skipped. Then ``igrl reproduce`` on DIR (a folder of the same settings, or of settings
that only add methods) writes the report from every saved task.

    OMP_NUM_THREADS=1 python tools/run_tasks.py --methods ibrl_calibrated guided_dapg --seeds 10 --out DIR
    OMP_NUM_THREADS=1 python tools/run_tasks.py --sigma-sweep --seeds 5 --out DIR-sigma
    python tools/run_tasks.py --sigma-sweep --seeds 5 --out DIR-sigma --summarise [--calibrated DIR]
    python tools/run_tasks.py --methods ppo ibrl_calibrated --seeds 10 --out DIR --table [OTHER_DIR ...]
"""
from __future__ import annotations

import argparse
import concurrent.futures as futures
import os
import sys
import time

import numpy as np

from igrl_edu.experiments.stats import format_ci, mean_ci
from igrl_edu.reproduce import driver
from igrl_edu.reproduce.registry import EXPERIMENTS
from igrl_edu.reproduce.store import ResultStore


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)


def run(tasks: list, out: str, workers: int) -> None:
    store = ResultStore(out)
    os.makedirs(store.tasks_dir, exist_ok=True)
    todo = [t for t in tasks if store.load(t) is None]
    print(f"{len(tasks) - len(todo)} of {len(tasks)} tasks already in {store.tasks_dir}; running {len(todo)} "
          f"on {workers} worker(s)", flush=True)
    # seed after seed, the methods in the order given: a run cut short leaves the first seeds of every method
    order = {m: i for i, m in enumerate(dict.fromkeys(t.method for t in tasks))}
    todo.sort(key=lambda t: (t.seed, order[t.method]))
    start = time.perf_counter()
    with futures.ProcessPoolExecutor(workers, initializer=_init_worker) as pool:
        running = {pool.submit(driver.run_task, t): t for t in todo}
        for done in futures.as_completed(running):
            task = running[done]
            store.save(task, done.result())
            print(f"  {task.key} done ({done.result()['cpu_time']:.0f} CPU-s; "
                  f"{time.perf_counter() - start:.0f} s since the start)", flush=True)


def sweep_table(out: str, preset_name: str, seeds: int, calibrated: str = None) -> str:
    """Markdown: route completion (mean, 95 % t-interval) per sigma_IL of the sweep, and where the rule's sigma lands."""
    from igrl_edu.experiments.from_pixels.preset import sigma_method

    preset = EXPERIMENTS["pixels"].PRESETS[preset_name]
    store = ResultStore(out)
    from igrl_edu.experiments.stats import rate_ci

    def rate(rs, key):
        m, lo, hi = rate_ci(np.array([r[key] for r in rs], dtype=float))
        return f"{m:.2f} [{lo:.2f}, {hi:.2f}]"

    def bonus(rs):
        return f"{np.mean([r['train_bonus_per_step'][0] for r in rs]):.3g}"

    lines = ["| sigma_IL (every component) | seeds | route completion | success | stayed on road | "
             "eq. (6) bonus per step, first epoch | final sigma_theta |", "|---|---|---|---|---|---|---|"]
    for s in preset.sigma_sweep:
        rs = [store.load(driver.Task("pixels", sigma_method(s), k, preset_name)) for k in range(seeds)]
        rs = [r for r in rs if r is not None]
        if not rs:
            lines.append(f"| {s:g} | 0 | not run | | | | |")
            continue
        cells = [rate(rs, key) for key in ("route_completion", "success_rate", "on_road_rate")] + [bonus(rs)]
        std = np.mean([r["policy_std"] for r in rs], axis=0)
        lines.append(f"| {s:g} | {len(rs)} | " + " | ".join(cells) + f" | {', '.join(f'{v:.2f}' for v in std)} |")
    if calibrated:
        cal = ResultStore(calibrated)
        rs = [cal.load(driver.Task("pixels", "ibrl_calibrated", k, preset_name)) for k in range(seeds)]
        rs = [r for r in rs if r is not None]
        if rs:
            sig = np.array([r["sigma_il"] for r in rs])
            std = np.mean([r["policy_std"] for r in rs], axis=0)
            cells = [rate(rs, key) for key in ("route_completion", "success_rate", "on_road_rate")] + [bonus(rs)]
            lines.append(f"| the rule (ibrl_calibrated): {', '.join(f'{v:.3f}' for v in sig.mean(0))} (steer, brake, "
                         f"throttle; mean of {len(rs)} seeds) | {len(rs)} | " + " | ".join(cells)
                         + f" | {', '.join(f'{v:.2f}' for v in std)} |")
    return "\n".join(lines)


def _first(curve: list, threshold: float, key: str = "env_steps"):
    """``key`` at the first evaluation with route completion >= threshold; None if never (censored)."""
    return next((p[key] for p in curve if p["route_completion"] >= threshold), None)


def _auc(curve: list) -> float:
    """Area under route completion against env steps (trapezoids), over the budget: 1 = complete from the start."""
    x = np.array([p["env_steps"] for p in curve], dtype=float)
    y = np.array([p["route_completion"] for p in curve], dtype=float)
    return float(np.trapezoid(y, x) / x[-1]) if len(x) > 1 and x[-1] > 0 else float("nan")


def rows(dirs: list, methods: list, preset_name: str, seeds: int) -> str:
    """Markdown rows of ``methods`` from the tasks saved in ``dirs``: route completion (mean and 95 % t-interval
    clipped to [0, 1]), success, stayed on road, env steps to route completion 0.5 and 0.9 (expert labels for
    DAgger and BC; median over seeds, a seed that never got there counted as later than the budget: "> budget"
    when the median is censored), area under the RL learning curve, expert labels."""
    from igrl_edu.experiments.stats import median_with_censored, rate_ci

    lines = ["| method | seeds | expert labels | route completion | success | stayed on road | env steps to 0.5 | "
             "env steps to 0.9 | area under the curve |", "|---|---|---|---|---|---|---|---|---|"]
    stores = [ResultStore(d) for d in dirs]
    for method in methods:
        rs = []
        for k in range(seeds):
            task = driver.Task("pixels", method, k, preset_name)
            found = next((r for r in (st.load(task) for st in stores) if r is not None), None)
            if found is not None:
                rs.append(found)
        if not rs:
            lines.append(f"| {method} | 0 | | not run | | | | | |")
            continue

        def rate(key):
            m, lo, hi = rate_ci(np.array([r[key] for r in rs], dtype=float))
            return f"{m:.2f} [{lo:.2f}, {hi:.2f}]"

        rl = all(r["curve"][0]["env_steps"] == 0 and r["env_steps"] > 0 and "round" not in r["curve"][0] for r in rs)
        key = "env_steps" if rl else "expert_labels"  # DAgger and BC: along expert labels
        budget = max(p[key] for r in rs for p in r["curve"])

        def steps(th):
            per = [_first(r["curve"], th, key) for r in rs]
            med = median_with_censored(per)
            hit = sum(v is not None for v in per)
            unit = "" if rl else " labels"
            return (f"{med:,.0f}{unit}" if med is not None else f"> {budget:,}{unit}") + f" ({hit}/{len(rs)})"

        auc = [_auc(r["curve"]) for r in rs]
        auc_cell = format_ci(*map(float, mean_ci(np.array(auc))), 2) if rl else "–"
        lines.append(f"| {method} | {len(rs)} | {np.mean([r['expert_labels'] for r in rs]):,.0f} | "
                     f"{rate('route_completion')} | {rate('success_rate')} | {rate('on_road_rate')} | {steps(0.5)} | "
                     f"{steps(0.9)} | {auc_cell} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", default="pixels")
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--methods", nargs="*", default=[])
    parser.add_argument("--sigma-sweep", action="store_true", help="the preset's sigma_IL sweep (ibrl_sigma<s>)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", required=True)
    parser.add_argument("--summarise", action="store_true", help="print the sweep's table and stop")
    parser.add_argument("--calibrated", default=None, help="a folder with ibrl_calibrated's tasks (the rule's row)")
    parser.add_argument("--table", nargs="*", default=None, metavar="DIR",
                        help="print markdown rows of --methods from the tasks in --out and these folders, and stop")
    args = parser.parse_args(argv)
    if args.table is not None:
        print(rows([args.out] + list(args.table), list(args.methods), args.preset, args.seeds))
        return 0
    if args.summarise:
        print(sweep_table(args.out, args.preset, args.seeds, args.calibrated))
        return 0
    methods = list(args.methods)
    if args.sigma_sweep:
        preset = EXPERIMENTS[args.experiment].PRESETS[args.preset]
        methods += list(preset.sigma_methods)
    if not methods:
        print("nothing to run: name --methods or --sigma-sweep", file=sys.stderr)
        return 2
    tasks = [driver.Task(args.experiment, m, s, args.preset, args.device) for m in methods
             for s in range(args.first_seed, args.seeds)]
    run(tasks, args.out, args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
