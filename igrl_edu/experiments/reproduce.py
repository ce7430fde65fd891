"""``igrl reproduce``: the paper's Figure 2, Section 5.1 table and Figure 3, over several seeds.

Every (experiment, method, seed) is one task; tasks run in parallel worker processes (one
torch thread each) and their results are gathered into, per experiment,
``DIR/<experiment>/summary.json`` and figures, and into ``DIR/report.md``.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import platform
import time
from typing import Callable, Optional, Sequence

import torch

from igrl_edu.experiments import fake_carla, real_carla, report

EXPERIMENTS = ("fake-carla", "real-carla")


def tasks_for(experiments: Sequence[str], seeds: int) -> list:
    """The list of tasks, the slowest kinds first so that workers finish together."""
    tasks = []
    if "fake-carla" in experiments:
        for method in ("rri", "ibrl", "ppo", "bc"):
            tasks += [{"experiment": "fake-carla", "method": method, "seed": s} for s in range(seeds)]
    if "real-carla" in experiments:
        tasks += [{"experiment": "real-carla", "method": "ppo", "seed": s} for s in range(seeds)]
    return tasks


def run_task(task: dict) -> dict:
    """Run one task (in a worker process). Top-level so that it can be pickled."""
    torch.set_num_threads(task.get("threads", 1))
    if task["experiment"] == "fake-carla":
        preset = fake_carla.PRESETS[task["preset"]]
        out = fake_carla.run_method(task["method"], task["seed"], preset, task["device"])
    else:
        preset = real_carla.PRESETS[task["preset"]]
        out = real_carla.run_seed(task["seed"], preset, task["device"])
    out["experiment"] = task["experiment"]
    return out


def default_workers(device: str, n_tasks: int) -> int:
    if device == "cuda":
        return 1  # one process owns the GPU
    return max(1, min(os.cpu_count() or 1, n_tasks))


def reproduce(
    experiments: Sequence[str] = EXPERIMENTS,
    preset: str = "quick",
    seeds: int = 5,
    device: str = "cpu",
    out_dir: str = "results",
    workers: Optional[int] = None,
    log: Callable[[str], None] = print,
) -> dict:
    """Run the experiments and write summaries, figures and the report. Returns the summaries."""
    experiments = list(experiments)
    for e in experiments:
        if e not in EXPERIMENTS:
            raise ValueError(f"experiment must be one of {EXPERIMENTS} or 'all'; got {e!r}")
    if preset not in fake_carla.PRESETS:
        raise ValueError(f"preset must be one of {sorted(fake_carla.PRESETS)}; got {preset!r}")
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1; got {seeds}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for, but torch sees no CUDA GPU")
    tasks = tasks_for(experiments, seeds)
    for t in tasks:
        t.update(preset=preset, device=device)
    n_workers = workers or default_workers(device, len(tasks))
    if device == "cuda":
        for t in tasks:
            t["threads"] = max(1, (os.cpu_count() or 1) // 2)
    log(f"running {len(tasks)} runs ({', '.join(experiments)}; preset {preset}; {seeds} seeds) on {n_workers} worker(s)")
    start = time.perf_counter()
    results = []
    if n_workers == 1:
        for i, t in enumerate(tasks):
            results.append(run_task(t))
            log(f"  [{i + 1}/{len(tasks)}] {t['experiment']} {t['method']} seed {t['seed']} done")
    else:
        ctx = mp.get_context("spawn")  # no torch state shared with forked children
        with ctx.Pool(n_workers) as pool:
            for i, res in enumerate(pool.imap_unordered(run_task, tasks)):
                results.append(res)
                log(f"  [{i + 1}/{len(tasks)}] {res['experiment']} {res['method']} seed {res['seed']} done "
                    f"({res['wall_time']:.0f} s)")
    total = time.perf_counter() - start
    machine = {
        "device": device,
        "cpu_count": os.cpu_count(),
        "workers": n_workers,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "gpu": torch.cuda.get_device_name(0) if device == "cuda" else None,
    }
    summaries = {}
    os.makedirs(out_dir, exist_ok=True)
    for exp in experiments:
        runs = sorted((r for r in results if r["experiment"] == exp), key=lambda r: (r["method"], r["seed"]))
        exp_dir = os.path.join(out_dir, exp)
        os.makedirs(exp_dir, exist_ok=True)
        settings = (fake_carla.preset_dict(fake_carla.PRESETS[preset]) if exp == "fake-carla"
                    else real_carla.preset_dict(real_carla.PRESETS[preset]))
        summary = report.summarise(exp, runs, settings, seeds, machine)
        with open(os.path.join(exp_dir, "summary.json"), "w") as f:
            json.dump(summary, f, indent=1)
        report.figures(exp, summary, exp_dir)
        summaries[exp] = summary
    summaries_total = {"total_wall_time": total, "machine": machine}
    with open(os.path.join(out_dir, "report.md"), "w") as f:
        f.write(report.markdown(summaries, summaries_total))
    log(f"wrote report.md, summary.json and the figures in {total:.0f} s")
    return summaries
