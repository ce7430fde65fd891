"""What every ``igrl`` command shares: the trainers it knows, the usage error, the checks of common
options, and the signals that stop it.

A ``UsageError`` is a problem the user can fix (an unknown id, a bad value, an unusable or
existing --out, a damaged file): ``main`` prints it as one line and exits with status 2.
SIGINT (Ctrl-C), SIGTERM and SIGHUP (a closed terminal) raise ``KeyboardInterrupt`` inside a
command (``signals_as_interrupts``), which saves what had finished; ``interrupted_status`` is then
the status to exit with (128 + the signal's number).

This module imports nothing heavy: ``igrl --help`` reads it.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
from dataclasses import dataclass
from typing import Optional, Sequence

from igrl_edu.runs.files import STOP_SIGNALS

EXIT_USAGE = 2


@dataclass(frozen=True)
class Trainer:
    """What ``igrl train NAME`` trains: a config class of ``igrl_edu.algorithms`` and how its options are named."""

    module: str  # the module in igrl_edu.algorithms
    config: str  # its config class
    help: str
    kind: str  # "clone" (Algorithm 1 on demonstrations), "dagger" (rounds), or "rl" (epochs x steps per epoch)
    network: str = "network"  # where the NetworkConfig sits in the config (its options are --network.*)
    flatten: tuple = ()  # nested configs whose fields are options without a prefix (RRI's and IBRL's ppo)
    skip: tuple = ()  # fields the command line does not offer (set from another option, or by the trainer)
    clones_first: bool = False  # rri, ibrl: Algorithm 1 first (the --clone.* options), unless --il-dir
    resumable: bool = False  # saves the trainer.pt snapshot that --resume goes on from


TRAINERS = {
    "il": Trainer("imitation", "ImitationConfig", "Algorithm 1: behaviour cloning of the expert's demonstrations (eq. 1)",
                  "clone"),
    "dagger": Trainer("dagger", "DAggerConfig", "DAgger: rounds of the learner driving and the expert labelling (Ross et al.)",
                      "dagger", network="imitation.network",
                      # round i re-fits with seed + i (the run's --seed); the best-round choice needs an evaluation hook
                      skip=("imitation.seed", "select_metric")),
    "pg": Trainer("policy_gradient", "PGConfig", "Algorithm 2: finite-horizon policy gradient (eq. 2-3)", "rl"),
    "ppo": Trainer("ppo", "PPOConfig", "PPO: the clipped objective of eq. (5) with GAE advantages (eq. 4)", "rl",
                   resumable=True),
    "rri": Trainer("rri", "RRIConfig", "RRI: PPO started from the clone's weights", "rl", network="ppo.network",
                   flatten=("ppo",), clones_first=True, resumable=True),
    "ibrl": Trainer("ibrl", "IBRLConfig", "IBRL: PPO on r + lambda log(pi_IL / pi_theta), eq. (6)", "rl",
                    network="ppo.network", flatten=("ppo",), clones_first=True, resumable=True),
}
ALGORITHMS = tuple(TRAINERS)
RESUMABLE = tuple(name for name, t in TRAINERS.items() if t.resumable)  # the trainers that save a trainer.pt snapshot
#: Expert pairs that 'il' (and the clone of rri/ibrl) learns from without --demonstrations: for
#: vector observations, and for images (each pair an image: 1000 of 3 x 88 x 200 are 0.2 GB).
DEFAULT_DEMONSTRATIONS = 5000
DEFAULT_IMAGE_DEMONSTRATIONS = 1000


class UsageError(Exception):
    """A problem with the command line's values or the files it names."""


# ---------------------------------------------------------------------------------------------
# Ctrl-C and SIGTERM
# ---------------------------------------------------------------------------------------------

_stopped_by: list = []  # the signals received by this command



def _on_signal(signum, frame):
    _stopped_by.append(signum)
    raise KeyboardInterrupt


def interrupted_status() -> int:
    """128 + the signal's number, as a shell reports it: 130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP."""
    return 128 + int(_stopped_by[-1] if _stopped_by else signal.SIGINT)


@contextlib.contextmanager
def signals_as_interrupts():
    """SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt (and are remembered for the exit status)."""
    previous = {s: signal.signal(s, _on_signal) for s in STOP_SIGNALS}
    del _stopped_by[:]
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def one_line_warning(message, category, filename, lineno, file=None, line=None):
    """``warnings.showwarning`` for the command line: one line, ``igrl: warning: ...``."""
    print(f"igrl: warning: {message}", file=sys.stderr)


# ---------------------------------------------------------------------------------------------
# Checks
# ---------------------------------------------------------------------------------------------


def check_seed(seed: int, option: str = "--seed") -> None:
    from igrl_edu.algorithms.config import MAX_SEED

    if not 0 <= seed <= MAX_SEED:
        raise UsageError(f"{option} must be an integer in [0, {MAX_SEED}] (2**32 - 1); got {seed}")


def check_positive(args, names: Sequence[str]) -> None:
    for name in names:
        value = getattr(args, name, None)
        if value is not None and value < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be an integer >= 1; got {value}")


def check_out(path: Optional[str], option: str = "--out") -> None:
    """An empty ``--out ""`` (what an unset ``"$OUT"`` gives) names no directory: refused, never the current one."""
    if path is not None and not path.strip():
        raise UsageError(f"{option} {path!r} names no directory (an unset shell variable?); give a directory name")


#: torch threads of a command without --threads: the networks are small, and one thread is faster
#: than several when other work shares the cores (and gives the same numbers on every machine).
DEFAULT_THREADS = 1


def set_threads(threads: Optional[int], default: int = DEFAULT_THREADS) -> int:
    """``--threads N`` (default 1) as torch's thread count; returns it."""
    import torch

    if threads is None:
        threads = default
    if threads < 1:
        raise UsageError(f"--threads must be an integer >= 1; got {threads}")
    torch.set_num_threads(threads)
    return threads


def check_env_id(env_id: str) -> None:
    import gymnasium as gym

    import igrl_edu  # noqa: F401  (registers the ids)

    if env_id not in gym.registry:
        ours = sorted(k for k in gym.registry if k.startswith("igrl_edu/"))
        raise UsageError(f"unknown environment id {env_id!r}; expected a registered gymnasium id such as {', '.join(ours)} or Pendulum-v1")


def parse_env_kwargs(text: str) -> dict:
    try:
        kwargs = json.loads(text)
    except RecursionError:  # nested deeper than Python's parser goes
        raise UsageError(f"--env-kwargs is nested too deeply to read ({len(text)} characters); expected a JSON object "
                         "of keyword arguments such as '{\"image_shape\": [3, 11, 25]}'") from None
    except json.JSONDecodeError as err:
        raise UsageError(f"--env-kwargs must be a JSON object such as '{{\"image_shape\": [3, 11, 25]}}'; got {text!r}") from err
    if not isinstance(kwargs, dict):
        raise UsageError(f"--env-kwargs must be a JSON object; got {text!r}")
    return kwargs


def env_spaces(env_id: str, env_kwargs: dict):
    """Make the env once, before anything is written: its spaces, or a one-line error about --env-kwargs."""
    import gymnasium as gym

    try:
        env = gym.make(env_id, **env_kwargs)
    except (ValueError, TypeError, gym.error.Error) as err:
        shown = json.dumps(env_kwargs)
        raise UsageError(f"{env_id} cannot be made with --env-kwargs {shown}: {err}") from err
    spaces = env.observation_space, env.action_space
    env.close()
    return spaces


def prepare_out(path: str) -> bool:
    """Make ``path`` (new or empty) and check it is writable; True if this call created it."""
    if os.path.exists(path) and (not os.path.isdir(path) or os.listdir(path)):
        raise UsageError(f"--out {path!r} already exists and is not empty; choose a new directory (nothing is overwritten)")
    created = not os.path.exists(path)
    try:
        os.makedirs(path, exist_ok=True)
        probe = os.path.join(path, ".write-test")
        with open(probe, "w"):
            pass
        os.remove(probe)
    except OSError as err:
        raise UsageError(f"--out {path!r} is not writable ({err.strerror}); expected a directory you can create") from err
    return created


def remove_if_empty(path: str, created: bool) -> None:
    if created and os.path.isdir(path) and not os.listdir(path):
        os.rmdir(path)


def check_events_dir(path: str, new: bool) -> None:
    """``--tensorboard DIR``: TensorBoard installed, and DIR a directory that can be written (``new``: and empty)."""
    from igrl_edu.runs.tensorboard import TensorBoardMissing, require_tensorboard

    try:
        require_tensorboard()
    except TensorBoardMissing as err:
        raise UsageError(str(err)) from err
    if os.path.exists(path) and not os.path.isdir(path):
        raise UsageError(f"--tensorboard {path!r} is a file; expected a directory for the event files")
    if new and os.path.isdir(path) and os.listdir(path):
        raise UsageError(f"--tensorboard {path!r} is not empty; choose a new directory for this run "
                         "(tensorboard --logdir on their parent compares runs)")
    existing = os.path.abspath(path)
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    if not os.access(existing, os.W_OK):
        raise UsageError(f"--tensorboard {path!r} is not writable ({existing!r} is not); expected a directory you can create")
