"""``igrl reproduce``: run every task of the experiments, save each result as it arrives, then write the report.

Every (experiment, method, seed) is one ``Task``. An executor (``executors``: worker processes
on this machine by default, or Ray tasks on a cluster) runs the tasks, the longest first
(each experiment's ``estimated_seconds``) so that the workers finish together, and each result
is written to the results folder (``store``), by this process, the moment it arrives. Once
every task is saved, ``report`` gathers them into, per experiment, ``DIR/<experiment>/summary.json``
and figures, and into ``DIR/report.md``.

Stopping and going on. An interrupted reproduction (Ctrl-C, SIGTERM) keeps every finished task
and raises ``Interrupted``; the same call on the same DIR runs only the missing tasks and then
writes the report. Each task is seeded on its own, so the numbers of a resumed run are those of
an uninterrupted one. A DIR that holds a reproduction with other settings, or files that are not
a reproduction, is refused (``store.ResultsExist``) unless ``force=True``, which replaces the old
results.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import torch

from igrl_edu.reproduce.executors import ExecutorUnavailable, check_available, make_executor
from igrl_edu.reproduce.executors.base import Executor
from igrl_edu.reproduce.executors.local import ProcessExecutor, SerialExecutor
from igrl_edu.reproduce.registry import EXPERIMENTS
from igrl_edu.reproduce.report import write_report
from igrl_edu.reproduce.store import TASKS_DIR, ResultStore, settings_of
from igrl_edu.runs.files import signals_ignored
from igrl_edu.runs.records import run_record

#: Seeds per method at most: far past what an interval needs (t_{0.975} at df 999 is 1.962, the
#: normal's 1.960), and a bound on the tasks planned, which are listed before any runs.
MAX_SEEDS = 1000


class Interrupted(Exception):
    """The reproduction was stopped (Ctrl-C or SIGTERM); ``saved`` of ``total`` tasks are on disk."""

    def __init__(self, saved: int, total: int, out_dir: str):
        self.saved, self.total, self.out_dir = saved, total, out_dir
        super().__init__(f"interrupted: {saved} of {total} tasks are saved in {os.path.join(out_dir, TASKS_DIR)}")



# ---------------------------------------------------------------------------------------------
# Tasks
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """One run: a method of an experiment with one seed, at a preset, on a device."""

    experiment: str  # a key of registry.EXPERIMENTS: "fake-carla", "real-carla" or "pixels"
    method: str  # one of the experiment's methods(preset)
    seed: int
    preset: str  # a key of the experiment's PRESETS
    device: str = "cpu"

    @property
    def key(self) -> str:
        """The task's name in the results folder, e.g. ``fake-carla-ibrl-seed3``."""
        return f"{self.experiment}-{self.method}-seed{self.seed}"


def estimated_seconds(task: Task) -> float:
    """A task's rough cost, as its experiment estimates it (only the order matters)."""
    experiment = EXPERIMENTS[task.experiment]
    return experiment.estimated_seconds(task.method, experiment.PRESETS[task.preset])


def tasks_for(experiments: Sequence[str], seeds: int, preset: str = "quick", device: str = "cpu") -> list:
    """Every task of the experiments, the longest first (``estimated_seconds``), then by key."""
    tasks = [Task(name, m, s, preset, device) for name in experiments
             for m in EXPERIMENTS[name].methods(EXPERIMENTS[name].PRESETS[preset]) for s in range(seeds)]
    return sorted(tasks, key=lambda t: (-estimated_seconds(t), t.experiment, t.method, t.seed))


def run_task(task: Task) -> dict:
    """Run one task (in a worker process; top-level so that it can be pickled). JSON-ready result."""
    experiment = EXPERIMENTS[task.experiment]
    out = experiment.run_method(task.method, task.seed, experiment.PRESETS[task.preset], task.device)
    out["experiment"] = task.experiment
    return out


# ---------------------------------------------------------------------------------------------
# The reproduction
# ---------------------------------------------------------------------------------------------


def reproduce(
    experiments: Sequence[str] = tuple(EXPERIMENTS),
    preset: str = "quick",
    seeds: int = 5,
    device: str = "cpu",
    out_dir: str = "results",
    workers: Optional[int] = None,
    log: Callable[[str], None] = print,
    *,
    resume: bool = False,
    force: bool = False,
    executor: Union[str, Executor] = "local",
    executor_options: Optional[dict] = None,
    in_process: bool = True,
    tensorboard: Optional[str] = None,
    argv: Optional[Sequence[str]] = None,
    threads: Optional[int] = None,
) -> dict:
    """Run the experiments' missing tasks, then write summaries, figures and the report. Returns the summaries.

    Args:
        workers: tasks at once (default: the local executor's one per CPU core, one on a GPU; Ray's
            as many as the cluster's resources allow).
        resume: insist that ``out_dir`` holds a run of these settings to go on with (an error
            otherwise). Without it such a run is resumed too; either way only the tasks without a
            saved result run.
        force: replace the results of another run in ``out_dir`` instead of refusing.
        executor: a name of ``executors.EXECUTORS`` or an ``Executor``.
        executor_options: the named executor's own options (ray: ``address``, ``gpus_per_task``).
        in_process: with one worker, run the tasks in this process (False: in one worker process).
        tensorboard: a folder for TensorBoard event files, one run per task,
            ``<experiment>/<method>/seed<k>`` (``reproduce.events``), each written as its task's
            result arrives.
        argv: the command line to record (default: this process's).
        threads: torch threads of each task (default: 1 on the CPU, where the networks are small and
            the workers already share the cores; half the cores on a GPU). Recorded with the
            session: results differ in the last digits between thread counts.

    Raises:
        ResultsExist: ``out_dir`` holds something else (``store``).
        ExecutorUnavailable: the executor cannot start (Ray not installed, no cluster at the address).
        Interrupted: Ctrl-C (or SIGTERM, where the caller turns it into a KeyboardInterrupt);
            every task that finished is saved.
    """
    experiments = list(experiments)
    for e in experiments:
        if e not in EXPERIMENTS:
            raise ValueError(f"experiment must be one of {tuple(EXPERIMENTS)} or 'all'; got {e!r}")
    for e in experiments:
        if preset not in EXPERIMENTS[e].PRESETS:
            raise ValueError(f"preset must be one of {sorted(EXPERIMENTS[e].PRESETS)}; got {preset!r}")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS:
        raise ValueError(f"seeds must be an integer in [1, {MAX_SEEDS}]; got {seeds!r}")
    if isinstance(executor, str):
        check_available(executor)
    runs_here = executor == "local" or isinstance(executor, (SerialExecutor, ProcessExecutor))
    if device == "cuda" and runs_here and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for, but torch sees no CUDA GPU")
    if tensorboard is not None:
        from igrl_edu.reproduce import events
        from igrl_edu.runs.tensorboard import has_events, require_tensorboard

        require_tensorboard()
    tasks = tasks_for(experiments, seeds, preset, device)
    store = ResultStore(out_dir)
    with store.locked():  # one reproduction at a time in out_dir
        resumed = store.prepare(settings_of(experiments, preset, seeds, device), tasks, resume, force)
        todo = [t for t in tasks if store.load(t) is None]
        for path, why in sorted(store.damaged.items()):
            log(f"{path}: {why}; running that task again")
        if tensorboard is not None:  # the tasks saved by an earlier session, where this folder has no events of them
            for t in tasks:
                if t not in todo and not has_events(events.task_events_dir(tensorboard, t)):
                    events.write_events(tensorboard, t, store.load(t), log)
        saved = len(tasks) - len(todo)
        what = f"{len(tasks)} tasks ({', '.join(experiments)}; preset {preset}; {seeds} seeds)"
        if resumed and not todo:
            log(f"{out_dir} holds all {what}; writing the report")
        if threads is None:
            threads = max(1, (os.cpu_count() or 1) // 2) if device == "cuda" else 1
        session = {**run_record(device if runs_here else "cpu", argv, threads), "tasks_run": 0, "interrupted": False}
        before = sorted({s.get("torch_threads") for s in store.sessions() if s.get("tasks_run")} - {None, threads})
        if resumed and todo and before:
            log(f"note: the saved tasks ran with {' or '.join(map(str, before))} torch thread(s) and these run with "
                f"{threads}; their numbers differ in the last digits from a run with one count (--threads {before[0]} to match)")
        if not runs_here:  # run_record names this machine's GPU; a cluster's are its nodes' ("gpus", below)
            session["device"] = device
        start = time.perf_counter()
        failures, recorded = [], not todo  # recorded: this session is in run.json
        try:
            if todo:
                try:
                    ex = executor if isinstance(executor, Executor) else make_executor(
                        executor, workers, threads, in_process, device, len(todo), **(executor_options or {}))
                except ExecutorUnavailable:  # a new run leaves no folder behind that would pin its settings
                    if not resumed:
                        store.discard()
                    raise
                with ex:
                    session.update(ex.where())
                    on = _describe(session)
                    if resumed:
                        log(f"resuming {out_dir}: {saved} of {what} already saved; running the other {len(todo)} on {on}")
                    else:
                        log(f"running {what} on {on}; each result is saved (in tasks/) as it finishes")
                    for t in todo:
                        ex.submit(run_task, t)
                    for done in ex.results():
                        if done.error is not None:
                            failures.append(done)
                            log(f"  {done.task.key} failed")
                            continue
                        store.save(done.task, done.result)
                        saved += 1
                        session["tasks_run"] += 1
                        log(f"  [{saved}/{len(tasks)}] {done.task.experiment} {done.task.method} seed {done.task.seed} "
                            f"done ({done.result['wall_time']:.0f} s)")
                        if tensorboard is not None:
                            events.write_events(tensorboard, done.task, done.result, log)
                with signals_ignored():
                    store.add_session({**session, "seconds": time.perf_counter() - start})
                    recorded = True
            if failures:
                keys = ", ".join(f.task.key for f in failures)
                raise RuntimeError(f"{len(failures)} of {len(tasks)} tasks failed ({keys}); the {saved} others are saved in "
                                   f"{store.tasks_dir}, and the same command runs only the missing ones. "
                                   f"The first failure:\n{failures[0].error}")
            return write_report(store, experiments, tasks, preset, seeds, device, log)
        except KeyboardInterrupt:  # while tasks ran, or while the report was written: every saved task stays
            with signals_ignored():
                if not recorded:
                    store.add_session({**session, "interrupted": True, "seconds": time.perf_counter() - start})
            raise Interrupted(saved, len(tasks), out_dir) from None


def _describe(session: dict) -> str:
    """Where a session ran its tasks, for the log: "2 worker(s)", or the Ray cluster."""
    if session.get("executor") != "ray":
        return f"{session.get('workers')} worker(s)"
    address = session.get("address")
    where = ("Ray on this machine" if not address else "the Ray cluster of this machine" if address == "auto"
             else f"the Ray cluster at {address}")
    gpus = f", GPUs: {', '.join(session['gpus'])}" if session.get("gpus") else ""
    n = session["workers"]
    return f"{where} ({session['cpu_count']} CPUs{gpus}; {n} task{'s' if n != 1 else ''} at a time)"
