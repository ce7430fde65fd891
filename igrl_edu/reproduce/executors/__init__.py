"""Where the tasks of ``igrl reproduce`` run: the executors, and which one ``--executor NAME`` means.

``base``: the interface (``Executor``: submit, results, shutdown; ``Finished``). ``local``:
``SerialExecutor`` (in this process, one task after the other) and ``ProcessExecutor`` (worker
processes on this machine, one torch thread each). ``ray``: ``RayExecutor`` (one Ray task per
task, on a Ray cluster or a Ray instance on this machine; ``pip install ".[cluster]"``).
``EXECUTORS`` maps the names that ``igrl reproduce --executor`` accepts to a factory
``(workers, threads, in_process, device, n_tasks, **options) -> Executor``.
"""
from __future__ import annotations

from typing import Optional

from igrl_edu.reproduce.executors.base import Executor, ExecutorUnavailable
from igrl_edu.reproduce.executors.local import local_executor
from igrl_edu.reproduce.executors.ray import CONNECT_TIMEOUT_S, RAY_MISSING, RayExecutor


def ray_executor(workers: Optional[int], threads: int = 1, in_process: bool = True, device: str = "cpu",
                 n_tasks: int = 1, address: Optional[str] = None, gpus_per_task: float = 1.0,
                 connect_timeout: float = CONNECT_TIMEOUT_S) -> Executor:
    """Ray (``executors.ray``): each task asks for 1 CPU and, with ``device`` "cuda", ``gpus_per_task`` GPUs,
    and runs ``threads`` torch threads. ``in_process`` is the local executor's.
    """
    return RayExecutor(address, gpus_per_task if device == "cuda" else 0.0, workers, threads=threads,
                       connect_timeout=connect_timeout)


#: ``igrl reproduce --executor NAME``: factories ``(workers, threads, in_process, device, n_tasks, **options) -> Executor``.
EXECUTORS = {"local": local_executor, "ray": ray_executor}


#: The package an executor needs beyond the core install, and how to install it.
NEEDS = {"ray": ("ray", RAY_MISSING)}


def check_available(name: str) -> None:
    """Fail now, before anything is written, if ``name`` is no executor or its package is missing."""
    import importlib.util

    if name not in EXECUTORS:
        raise ValueError(f"executor must be one of {tuple(EXECUTORS)}; got {name!r}")
    package, missing = NEEDS.get(name, (None, None))
    if package is not None and importlib.util.find_spec(package) is None:
        raise ExecutorUnavailable(missing)


def make_executor(name: str, workers: Optional[int] = None, threads: int = 1, in_process: bool = True,
                  device: str = "cpu", n_tasks: int = 1, **options) -> Executor:
    """The executor ``name`` (a key of ``EXECUTORS``); ``options`` are its own (ray: address, gpus_per_task)."""
    check_available(name)
    return EXECUTORS[name](workers, threads, in_process, device, n_tasks, **options)
