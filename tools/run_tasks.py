"""Run some tasks of ``igrl reproduce`` into a results folder's ``tasks/``, and summarise the sigma_IL sweep.

``igrl reproduce`` saves each finished (experiment, method, seed) as ``DIR/tasks/<key>.json``
and runs only the tasks without one. This tool runs a chosen set of them the same way (the same
``driver.run_task``, the same file), so that they can be added to a folder whose other tasks
ran elsewhere, or run a study whose methods are not the comparison's (the from-pixels sigma_IL
sweep, ``PixelPreset.sigma_sweep``: IBRL with pi_IL's sigma fixed per run). A task already saved
in DIR is skipped. Then ``igrl reproduce`` on DIR (a folder of the same settings, or of settings
that only add methods) writes the report from every saved task.

    OMP_NUM_THREADS=1 python tools/run_tasks.py --methods ibrl_calibrated guided_dapg --seeds 10 --out DIR
    OMP_NUM_THREADS=1 python tools/run_tasks.py --sigma-sweep --seeds 5 --out DIR-sigma
    python tools/run_tasks.py --sigma-sweep --seeds 5 --out DIR-sigma --summarise [--calibrated DIR]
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
    todo.sort(key=lambda t: (-driver.estimated_seconds(t), t.method, t.seed))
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
    lines = ["| sigma_IL (every component) | seeds | route completion | success | on the road | final sigma_theta |",
             "|---|---|---|---|---|---|"]
    for s in preset.sigma_sweep:
        rs = [store.load(driver.Task("pixels", sigma_method(s), k, preset_name)) for k in range(seeds)]
        rs = [r for r in rs if r is not None]
        if not rs:
            lines.append(f"| {s:g} | 0 | not run | | | |")
            continue
        cells = []
        for key in ("route_completion", "success_rate", "on_road_rate"):
            m, h = mean_ci(np.array([r[key] for r in rs], dtype=float))
            cells.append(format_ci(float(m), float(h), 2))
        std = np.mean([r["policy_std"] for r in rs], axis=0)
        lines.append(f"| {s:g} | {len(rs)} | " + " | ".join(cells) + f" | {', '.join(f'{v:.2f}' for v in std)} |")
    if calibrated:
        cal = ResultStore(calibrated)
        rs = [cal.load(driver.Task("pixels", "ibrl_calibrated", k, preset_name)) for k in range(seeds)]
        rs = [r for r in rs if r is not None]
        if rs:
            sig = np.array([r["sigma_il"] for r in rs])
            m, h = mean_ci(np.array([r["route_completion"] for r in rs], dtype=float))
            lines.append(f"| the rule: {', '.join(f'{v:.3f}' for v in sig.mean(0))} (steer, brake, throttle; "
                         f"mean of {len(rs)} seeds, range {sig.min():.3f}-{sig.max():.3f}) | {len(rs)} | "
                         f"{format_ci(float(m), float(h), 2)} | | | |")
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
    args = parser.parse_args(argv)
    if args.summarise:
        print(sweep_table(args.out, args.preset, args.seeds, args.calibrated))
        return 0
    methods = list(args.methods)
    if args.sigma_sweep:
        preset = EXPERIMENTS[args.experiment].PRESETS[args.preset]
        methods += list(preset.study_methods)
    if not methods:
        print("nothing to run: name --methods or --sigma-sweep", file=sys.stderr)
        return 2
    tasks = [driver.Task(args.experiment, m, s, args.preset, args.device) for m in methods
             for s in range(args.first_seed, args.seeds)]
    run(tasks, args.out, args.workers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
