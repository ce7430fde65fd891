"""The results folder of ``igrl reproduce`` (DIR, ``--out``): what it holds, and whether a run may go on in it.

    run.json                    what DIR holds: the settings (experiments, preset and its values,
                                seeds, device, igrl_edu version), the task keys, and one entry per
                                session (command, versions, workers, tasks run, seconds)
    tasks/<key>.json            one finished task, e.g. tasks/fake-carla-ibrl-seed3.json: its
                                curves and final numbers (written atomically as it finishes)
    <experiment>/summary.json   and the experiment's figures (its ``FIGURES``)
    report.md                   written once every task is saved

A DIR that holds a reproduction with other settings is refused (``ResultsExist``) unless forced,
which removes the files that reproduction's run.json accounts for (its task files, its
experiments' summaries and figures, the report) and nothing else; a DIR that holds files but no
run.json is always refused. One reproduction at a time writes to DIR (``locked``: an advisory
lock on DIR itself). Each task file carries the SHA-256 of its result: a record that was edited,
emptied or damaged is not used, and its task runs again (``damaged`` says which and why).
One difference is not "other settings": a preset that only ADDS methods (and the preset values
that only they read, keys the old settings do not have) extends the run in DIR (``extends``):
every saved task is kept, only the new methods' tasks run, and run.json takes the new settings.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from dataclasses import asdict
from typing import Optional, Sequence

from igrl_edu.reproduce.registry import EXPERIMENTS
from igrl_edu.runs.files import RecordError, json_safe, read_json, write_json

RUN_FILE = "run.json"
TASKS_DIR = "tasks"
SUMMARY_FILE = "summary.json"
REPORT_FILE = "report.md"


class ResultsExist(ValueError):
    """The results folder holds something this reproduction must not overwrite."""


def experiment_files(name: str) -> tuple:
    """The files a reproduction writes for one experiment (``ResultStore.clear`` removes these and nothing else)."""
    return (SUMMARY_FILE,) + tuple(EXPERIMENTS[name].FIGURES)


def settings_of(experiments: Sequence[str], preset: str, seeds: int, device: str) -> dict:
    """What must agree for two runs to share a results folder."""
    import igrl_edu

    presets = {e: EXPERIMENTS[e].preset_values(EXPERIMENTS[e].PRESETS[preset]) for e in experiments}
    return {"experiments": list(experiments), "preset": preset, "seeds": seeds, "device": device,
            "preset_values": {e: presets[e] for e in experiments}, "igrl_edu": igrl_edu.__version__}


def extends(theirs: dict, ours: dict) -> bool:
    """Whether settings ``ours`` are settings ``theirs`` with methods added, and nothing else changed.

    Per experiment, ``ours`` may list more methods (the old ones first, in their order) and hold
    preset values under keys ``theirs`` lacks (what the new methods read); every other value,
    of every experiment and of the run (seeds, device, version), must be equal. Equal settings
    are not an extension.
    """
    if theirs == ours or set(theirs) != set(ours):
        return False
    if any(theirs[k] != ours[k] for k in ours if k != "preset_values"):
        return False
    old, new = theirs.get("preset_values") or {}, ours.get("preset_values") or {}
    if set(old) != set(new):
        return False
    for exp, values in new.items():
        before = old[exp]
        if set(before) - set(values):
            return False
        methods_before, methods_now = list(before.get("methods", [])), list(values.get("methods", []))
        if methods_now[:len(methods_before)] != methods_before:
            return False
        if any(before[k] != values[k] for k in before if k != "methods"):
            return False
    return True


def _differences(theirs: dict, ours: dict) -> str:
    parts = []
    for key in ours:
        a, b = theirs.get(key), ours[key]
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            for exp in b:
                changed = [k for k in b[exp] if (a.get(exp) or {}).get(k) != b[exp][k]]
                parts += [f"{exp} {k} {(a.get(exp) or {}).get(k)!r} there, {b[exp][k]!r} here" for k in changed[:3]]
        else:
            parts.append(f"{key} {a!r} there, {b!r} here")
    return "; ".join(parts)


def result_digest(result: dict) -> str:
    """The SHA-256 of a task's result, as its canonical JSON (sorted keys, NaN as null) spells it."""
    return hashlib.sha256(json.dumps(json_safe(result), sort_keys=True).encode("utf-8")).hexdigest()


def _nan_for_null(obj):
    """A result read back: in a list of numbers (a curve), null stands for the NaN written there."""
    if isinstance(obj, dict):
        return {k: _nan_for_null(v) for k, v in obj.items()}
    if isinstance(obj, list):
        numbers = any(isinstance(v, (int, float)) and not isinstance(v, bool) for v in obj)
        return [float("nan") if v is None and numbers else _nan_for_null(v) for v in obj]
    return obj


class ResultStore:
    """The results folder: run.json, one file per finished task, the summaries and the report.

    A task is anything with a ``key`` (its file name) that ``dataclasses.asdict`` takes (``driver.Task``).
    """

    def __init__(self, out_dir: str):
        self.out_dir = out_dir
        self.tasks_dir = os.path.join(out_dir, TASKS_DIR)
        self.run_path = os.path.join(out_dir, RUN_FILE)
        self.created = False  # prepare() made DIR (discard() removes it again)
        self.damaged: dict = {}  # task file -> why its record is not used (load() fills it)
        self._lock_fd: Optional[int] = None

    @contextlib.contextmanager
    def locked(self):
        """Hold DIR (made here if it does not exist) for this reproduction alone; a ``ResultsExist``
        at once where another holds it. The lock goes with the process, however it ends."""
        out = self.out_dir
        if os.path.exists(out) and not os.path.isdir(out):
            raise ResultsExist(f"--out {out!r} is a file; expected a directory for the results")
        self.created = not os.path.exists(out)
        os.makedirs(out, exist_ok=True)
        fd = os.open(out, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ResultsExist(f"--out {out!r} is in use by another igrl reproduce that is writing there now; "
                               "wait for it to end, or choose another --out") from None
        self._lock_fd = fd
        try:
            yield self
        finally:
            self._lock_fd = None
            os.close(fd)  # releases the lock

    def task_path(self, task) -> str:
        return os.path.join(self.tasks_dir, f"{task.key}.json")

    def prepare(self, settings: dict, tasks: Sequence, resume: bool, force: bool) -> bool:
        """Make DIR ready for these settings; True when it already held a run of them (resumed).

        A run of the same settings is always resumed; ``resume`` demands one; ``force`` replaces
        another reproduction (the files its run.json accounts for). DIR with files but no
        run.json is refused, ``force`` or not.
        """
        out = self.out_dir
        if os.path.exists(out) and not os.path.isdir(out):
            raise ResultsExist(f"--out {out!r} is a file; expected a directory for the results")
        occupied = os.path.isdir(out) and bool(os.listdir(out))
        run = self._read_run() if occupied else None
        compatible = run is not None and run.get("settings") == settings
        if occupied and run is None:  # --force or not: what it holds is no reproduction's to remove
            raise ResultsExist(f"--out {out!r} is not empty and holds no reproduction (no readable {RUN_FILE})"
                               f"{self._describe_foreign()}; choose another --out (nothing there is removed, "
                               "not even with --force)")
        if not force and run is not None and extends(run.get("settings") or {}, settings):
            # methods added: the saved tasks stay (their settings are unchanged), the new ones run
            write_json(self.run_path, {**run, "settings": settings, "tasks": [t.key for t in tasks],
                                       "extended_from": run.get("settings")})
            compatible = True
        if force and run is not None:
            self.clear(run)
        elif occupied and not compatible:
            raise ResultsExist(f"--out {out!r} holds a reproduction with other settings "
                               f"({_differences(run.get('settings') or {}, settings)}); choose another --out, "
                               "or pass --force to replace it (only the files its run.json lists are removed)")
        if resume and not (compatible and not force):
            raise ResultsExist(f"--resume: --out {out!r} holds no reproduction of these settings to resume")
        resumed = compatible and not force
        self.created = self.created or not os.path.exists(out)
        os.makedirs(self.tasks_dir, exist_ok=True)
        if not resumed:
            write_json(self.run_path, {"settings": settings, "tasks": [t.key for t in tasks], "sessions": []})
        return resumed

    def _read_run(self) -> Optional[dict]:
        try:
            return read_json(self.run_path, "the run.json of igrl reproduce")
        except RecordError:
            return None

    def _describe_foreign(self) -> str:
        for exp in EXPERIMENTS:
            try:
                s = read_json(os.path.join(self.out_dir, exp, SUMMARY_FILE), "a summary")
                return f" (it holds an earlier report: preset {s['settings']['name']}, {s['seeds']} seeds)"
            except (RecordError, KeyError, TypeError):
                continue
        return ""

    def clear(self, run: Optional[dict] = None) -> None:
        """Remove the files that the reproduction of ``run`` (its run.json; default DIR's own) wrote
        and accounts for: its report, its experiments' summaries and figures, its listed task
        files, run.json itself. Nothing else in DIR is touched."""
        run = self._read_run() if run is None else run
        if run is None:
            return
        named = (run.get("settings") or {}).get("experiments") or []
        experiments = [e for e in named if isinstance(e, str) and e in EXPERIMENTS]
        keys = [k for k in run.get("tasks") or [] if isinstance(k, str) and os.path.basename(k) == k]
        names = [REPORT_FILE] + [os.path.join(e, f) for e in experiments for f in experiment_files(e)]
        names += [os.path.join(TASKS_DIR, f"{k}.json") for k in keys] + [RUN_FILE]
        for name in names:
            path = os.path.join(self.out_dir, name)
            if os.path.isfile(path) and not os.path.islink(path):
                os.remove(path)

    def discard(self) -> None:
        """Undo ``prepare`` of a new run that ran nothing: run.json and the empty tasks/ go, and DIR
        itself where ``prepare`` made it."""
        self.clear()
        with contextlib.suppress(OSError):
            os.rmdir(self.tasks_dir)
        if self.created:
            with contextlib.suppress(OSError):
                os.rmdir(self.out_dir)

    def save(self, task, result: dict) -> None:
        write_json(self.task_path(task), {"task": asdict(task), "result": result, "sha256": result_digest(result)})
        self.damaged.pop(self.task_path(task), None)

    def load(self, task) -> Optional[dict]:
        """The saved result of ``task``, or None where there is none; a file that is there but cannot
        be used (not JSON, another task's, a result that does not match its SHA-256) gives None
        too, and ``damaged[path]`` says why."""
        path = self.task_path(task)
        if not os.path.exists(path):
            return None
        why = None
        try:
            saved = read_json(path, "a task result of igrl reproduce")
        except RecordError as err:
            saved, why = {}, str(err).split("; expected")[0].replace(repr(path), "it")
        result = saved.get("result")
        if why is None and saved.get("task") != asdict(task):
            why = "it holds no record of this task" if "task" not in saved else "it holds another task's record"
        elif why is None and (not isinstance(result, dict) or saved.get("sha256") != result_digest(result)):
            why = "its result does not match the SHA-256 saved with it (edited or damaged)"
        if why is not None:
            self.damaged[path] = why
            return None
        return _nan_for_null(result)

    def add_session(self, session: dict) -> None:
        run = self._read_run() or {}
        run.setdefault("sessions", []).append(session)
        write_json(self.run_path, run)

    def sessions(self) -> list:
        return (self._read_run() or {}).get("sessions", [])
