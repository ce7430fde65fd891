"""The tasks of ``igrl reproduce`` on Ray (``--executor ray``): one Ray task per task, on a cluster or on this machine.

Ray is optional (``pip install ".[cluster]"``): it is imported here only, when a ``RayExecutor``
is made. Each task asks Ray for 1 CPU and, on a GPU, ``gpus_per_task`` GPUs (a fraction: several
tasks share one GPU). Ray runs it on a node with those resources free; its result comes back to
this process (the driver), which saves it at once, so a cluster run that is stopped resumes as a
local one does. Every node needs the same igrl_edu (and Ray and Python) as the driver.
"""
from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import threading
import time
from collections import deque
from typing import Iterator, Optional

from igrl_edu.reproduce.executors.base import Executor, ExecutorUnavailable, Finished, run_task_safely
from igrl_edu.runs.files import signals_ignored

#: What ``--executor ray`` says where Ray is not installed.
RAY_MISSING = 'the ray executor needs Ray, which is not installed: pip install ".[cluster]"'
RETRIES = 3  # a task whose worker process or node died is run again this many times (Ray's default)
#: Seconds to wait for a TCP connection to ``address`` before ``ray.init`` is tried at all.
PROBE_TIMEOUT_S = 10.0
#: Seconds ``ray.init`` may take to join the cluster at ``address`` (``--connect-timeout``): Ray's own
#: client retries "Failed to connect to GCS" for ever, and would never return nor raise.
CONNECT_TIMEOUT_S = 60.0
#: What to check when no cluster answers at an address.
WHAT_TO_CHECK = ("check that the cluster's head node runs ('ray status' there), that HOST:PORT is its GCS "
                 "address ('ray start --head --port=6379' listens on 6379; the dashboard's 8265 is not it) and that "
                 "no firewall is in between; or leave --address out to run Ray on this machine")


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ExecutorUnavailable(RAY_MISSING) from None
    return ray


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _ray_task(fn, task, version: str, threads: int = 1):
    """One Ray task, on the node Ray chose: ``fn(task)`` with ``threads`` torch threads, as a local worker runs it."""
    import torch

    import igrl_edu

    if igrl_edu.__version__ != version:  # another igrl_edu would compute other numbers under the same task name
        return None, (f"the node {os.uname().nodename} has igrl_edu {igrl_edu.__version__} and the driver {version}; "
                      "install the same igrl_edu on every node")
    torch.set_num_threads(threads)
    done = run_task_safely(fn, task)
    return done.result, done.error


def split_address(address: str) -> tuple:
    """("host", port) of "HOST:PORT" ("[::1]:6379" too); an ``ExecutorUnavailable`` if it is not one."""
    host, sep, port = address.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ExecutorUnavailable(f"--address {address}: expected HOST:PORT (the head node's, e.g. 10.0.0.5:6379) or auto")
    return host, int(port)


def check_listening(address: str, ray=None, timeout: float = PROBE_TIMEOUT_S) -> None:
    """Fail at once, in one line, where nothing accepts a connection at ``address`` ("auto": the
    cluster that ``ray start`` recorded on this machine), instead of letting Ray retry for ever."""
    target = address
    if address == "auto":
        try:  # where Ray itself would look: RAY_ADDRESS, or the cluster 'ray start' recorded here
            from ray._private.services import canonicalize_bootstrap_address_or_die

            target = canonicalize_bootstrap_address_or_die("auto")
        except ImportError:  # another Ray: let ray.init find it (and _init_within bound the wait)
            return
        except Exception as err:  # noqa: BLE001 -- Ray's own "no running Ray instance" ConnectionError
            raise ExecutorUnavailable(f"--address auto: no Ray cluster found on this machine ({_first_line(err)}); "
                                      "start one with 'ray start --head', or leave --address out") from None
    host, port = split_address(target)
    try:
        connection = socket.create_connection((host, port), timeout=timeout)
    except socket.gaierror as err:
        raise ExecutorUnavailable(f"--address {address}: cannot resolve the host {host!r} ({err.strerror}); "
                                  f"{WHAT_TO_CHECK}") from None
    except (socket.timeout, TimeoutError):
        raise ExecutorUnavailable(f"--address {address}: no Ray cluster answers there (no connection within "
                                  f"{timeout:g} s); {WHAT_TO_CHECK}") from None
    except ConnectionRefusedError:
        raise ExecutorUnavailable(f"--address {address}: no Ray cluster answers there (connection refused); "
                                  f"{WHAT_TO_CHECK}") from None
    except OSError as err:
        raise ExecutorUnavailable(f"--address {address}: no Ray cluster answers there ({err.strerror or err}); "
                                  f"{WHAT_TO_CHECK}") from None
    with connection:
        if os.environ.get("RAY_USE_TLS", "0").lower() in ("0", "false", ""):  # a TLS cluster: ray.init's to judge
            _check_grpc(connection, address, timeout)


#: The client preface of HTTP/2 (RFC 9113, sec. 3.4), which gRPC, and so Ray's GCS, speaks.
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
HTTP2_SETTINGS = 0x4  # the frame type a server must send first


def _check_grpc(connection: socket.socket, address: str, timeout: float) -> None:
    """The server at ``connection`` answers HTTP/2's client preface with a SETTINGS frame, as Ray's
    GCS (a gRPC server) does; a port of something else stays silent or answers otherwise, and
    Ray's own client would retry it for ever, logging from a thread of its own."""
    try:
        connection.settimeout(timeout)
        connection.sendall(HTTP2_PREFACE)
        header = b""
        while len(header) < 9:  # a frame header: length (3 bytes), type, flags, stream id (4)
            chunk = connection.recv(9 - len(header))
            if not chunk:
                break
            header += chunk
    except (socket.timeout, TimeoutError):
        raise ExecutorUnavailable(f"--address {address}: no Ray cluster answered within {timeout:g} s (something "
                                  f"accepts connections there, but does not speak gRPC as Ray's GCS does); "
                                  f"{WHAT_TO_CHECK}") from None
    except OSError:  # reset or closed on the preface: not gRPC
        header = b""
    if len(header) < 9 or header[3] != HTTP2_SETTINGS:
        raise ExecutorUnavailable(f"--address {address}: what answers there is no Ray cluster (it does not speak "
                                  f"gRPC as Ray's GCS does); {WHAT_TO_CHECK}")


class _NotMainThreadWarning(logging.Filter):
    """Drops Ray's "SIGTERM handler is not set ..." warning: _init_within joins from a thread on
    purpose, and the command keeps its own SIGTERM handler anyway."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "SIGTERM handler is not set" not in record.getMessage()


def _init_within(ray, timeout: float, address: str, options: dict) -> None:
    """``ray.init(address=...)`` in a thread of its own, given ``timeout`` seconds to join the cluster.

    Something that accepts connections but is no Ray cluster (another service's port) would keep
    ``ray.init`` retrying for ever, with no exception to catch and no Ctrl-C handled meanwhile.
    After the timeout the thread is left to the process's exit (it is a daemon), and the
    command says in one line what to check.
    """
    outcome: list = []

    def join():
        try:
            ray.init(address=address, **options)
            outcome.append(None)
        except BaseException as err:  # noqa: BLE001 -- handed to the caller's thread
            outcome.append(err)

    worker_log = logging.getLogger("ray._private.worker")
    quiet = _NotMainThreadWarning()
    worker_log.addFilter(quiet)
    try:
        thread = threading.Thread(target=join, name="ray-init", daemon=True)
        thread.start()
        deadline = time.monotonic() + timeout
        while thread.is_alive() and time.monotonic() < deadline:
            thread.join(0.2)  # short waits, so that Ctrl-C is handled while it connects
    finally:
        worker_log.removeFilter(quiet)
    if not outcome:
        raise ExecutorUnavailable(f"--address {address}: no Ray cluster answered within {timeout:g} s (something "
                                  f"accepts connections there, but not as Ray's GCS does); {WHAT_TO_CHECK}")
    if outcome[0] is not None:
        raise outcome[0]


class RayExecutor(Executor):
    """Each submitted task one Ray task asking for 1 CPU and ``gpus_per_task`` GPUs.

    Args:
        address: None starts a Ray instance on this machine (``init_options`` go to ``ray.init``:
            ``num_cpus``, ``object_store_memory``, ...) and stops it at shutdown. "HOST:PORT" (the
            head node's) or "auto" (the cluster that ``ray start`` started on this machine)
            connects to a running cluster; shutdown disconnects, and Ray ends whatever tasks this
            driver left running. A Ray that this process already initialised (``ray.init`` in a
            notebook) is used as it is and left running.
        gpus_per_task: GPUs each task asks for, in [0, 1]: 0 on the CPU, 1 a GPU of its own, 0.5
            two tasks to a GPU.
        workers: at most this many tasks submitted to Ray at once; None: all of them, and Ray
            starts each as resources free up (in the order submitted, for tasks that ask alike).
        threads: torch threads of each task (1: the networks are small).
        connect_timeout: seconds to wait for the cluster at ``address`` to answer; then an
            ``ExecutorUnavailable`` that says what to check (nothing listening there fails at once).

    A task that raises comes back with its traceback; one whose worker or node died is run again
    up to ``RETRIES`` times, then comes back as failed.
    """

    def __init__(self, address: Optional[str] = None, gpus_per_task: float = 0.0, workers: Optional[int] = None,
                 threads: int = 1, connect_timeout: float = CONNECT_TIMEOUT_S, **init_options):
        if isinstance(gpus_per_task, bool) or not isinstance(gpus_per_task, (int, float)) or not 0 <= gpus_per_task <= 1:
            raise ValueError(f"gpus per task must be a number in [0, 1] (a fraction shares a GPU); got {gpus_per_task!r}")
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ValueError(f"workers must be an integer >= 1 or None; got {workers!r}")
        import igrl_edu

        self._ray = _import_ray()
        self.address, self.gpus_per_task, self.workers, self.threads = address, float(gpus_per_task), workers, threads
        self.connect_timeout = float(connect_timeout)
        self._version = igrl_edu.__version__
        self._queue: deque = deque()
        self._running: dict = {}  # ObjectRef -> task
        self._started = not self._ray.is_initialized()  # this executor started (or connected) Ray: it stops it
        if self._started:
            self._init(init_options)
        self._resources = self._ray.cluster_resources()
        if self.gpus_per_task and self._resources.get("GPU", 0) < self.gpus_per_task:
            self.shutdown()
            raise ExecutorUnavailable(f"--device cuda: the Ray cluster on {self.address or 'this machine'} has no GPU "
                                      f"({self._resources.get('CPU', 0):g} CPUs); start its nodes with 'ray start ... --num-gpus N'")
        self._remote = self._ray.remote(_ray_task).options(num_cpus=1, num_gpus=self.gpus_per_task, max_retries=RETRIES)

    def _init(self, init_options: dict) -> None:
        # ray.init replaces the caller's SIGTERM handler with one that exits at once: keep the
        # caller's (igrl's saves what finished before it exits).
        main = threading.current_thread() is threading.main_thread()
        previous = signal.getsignal(signal.SIGTERM) if main else None
        quiet = dict(include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
        try:
            if self.address is None:
                self._ray.init(address="local", **quiet, **init_options)  # a new instance, never a cluster found by chance
            else:
                check_listening(self.address, self._ray, timeout=min(PROBE_TIMEOUT_S, self.connect_timeout))
                _init_within(self._ray, self.connect_timeout, self.address, quiet)
        except ExecutorUnavailable:
            raise
        except Exception as err:  # noqa: BLE001 -- Ray raises plain Exception too (a node that timed out starting)
            if self._ray.is_initialized():
                self._ray.shutdown()
            if self.address is None:
                raise ExecutorUnavailable(f"Ray could not start on this machine ({_first_line(err)})") from None
            raise ExecutorUnavailable(f"--address {self.address}: cannot connect to a Ray cluster there ({_first_line(err)}); "
                                      "start one with 'ray start --head', or leave --address out to run Ray on this machine") from None
        finally:
            if main:
                signal.signal(signal.SIGTERM, previous)

    def where(self) -> dict:
        """The cluster as this driver saw it at the start: its CPUs, its GPUs' types, and how many tasks fit at once."""
        cpus, n_gpus = int(self._resources.get("CPU", 0)), self._resources.get("GPU", 0)
        gpus = sorted(k.split(":", 1)[1] for k in self._resources if k.startswith("accelerator_type:"))
        if not gpus and n_gpus:
            gpus = [f"{n_gpus:g} GPUs"]
        fit = min(cpus, int(n_gpus / self.gpus_per_task + 1e-9)) if self.gpus_per_task else cpus
        return {"executor": "ray", "address": self.address, "cpu_count": cpus,
                "workers": min(fit, self.workers or fit), "gpus": gpus}

    def submit(self, fn, task) -> None:
        self._queue.append((fn, task))

    def _dispatch(self) -> None:
        while self._queue and (self.workers is None or len(self._running) < self.workers):
            fn, task = self._queue.popleft()
            self._running[self._remote.remote(fn, task, self._version, self.threads)] = task

    def results(self) -> Iterator[Finished]:
        ray = self._ray
        while True:
            self._dispatch()
            if not self._running:
                return
            # a timeout, so that Ctrl-C (a Python signal handler) is handled within a second
            ready, _ = ray.wait(list(self._running), num_returns=1, timeout=1.0)
            for ref in ready:
                task = self._running.pop(ref)
                try:
                    result, error = ray.get(ref)
                except ray.exceptions.RayError as err:  # its worker or node died, and so did the retries
                    yield Finished(task, error=f"the Ray task failed ({_first_line(err)})")
                    continue
                yield Finished(task, result, error)

    def shutdown(self, cancel: bool = False) -> None:
        self._queue.clear()
        with signals_ignored():
            # When this executor started or connected Ray, ray.shutdown() ends this driver's job and
            # Ray stops its tasks; cancelling them one by one first can race with a task that is
            # just finishing (a fatal check in Ray's task manager). Only in a Ray that the caller
            # initialised, and that stays up, are the running tasks cancelled.
            if cancel and not self._started:
                for ref in self._running:
                    with contextlib.suppress(Exception):  # finished meanwhile, or its node is gone
                        self._ray.cancel(ref, force=True)
            self._running = {}
            if self._started and self._ray.is_initialized():
                self._ray.shutdown()
            self._started = False
