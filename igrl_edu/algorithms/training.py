"""What every trainer shares: the result it returns, seeding, progress, Ctrl-C, saving.

A trainer returns a ``TrainResult`` (policy, history, config); it does not only log. Pressing
Ctrl-C (a ``KeyboardInterrupt``) during training stops it after the current step, and the
result still holds every finished epoch of the history and the last policy.

A trainer never changes the objects you pass in (a starting policy, a value function, RRI's or
IBRL's pi_IL): it trains copies and returns them in the ``TrainResult``.
"""
from __future__ import annotations

import contextlib
import random
import sys
import warnings
from dataclasses import dataclass, field
from typing import Any, Iterator, Optional

import numpy as np
import torch

from igrl_edu.policies import GaussianPolicy, ValueFunction, make_policy
from igrl_edu.runs.folder import write_run
from igrl_edu.seeding import nested_seed, stream_seed


@dataclass
class TrainResult:
    """What a trainer returns.

    Attributes:
        policy: the trained policy (the last one, also after Ctrl-C).
        history: one dict per finished epoch (see each algorithm for its keys).
        config: the config the run used.
        value_fn: the value function, for algorithms that learn one.
        interrupted: True when training was stopped by Ctrl-C.
        stage: the stage that was running when it stopped (multi-stage trainers: "cloning",
            "value_warmup", "rl"; None for an uninterrupted run).
        checkpoint: for trainers that can be resumed (PPO, RRI, IBRL), the snapshot after the
            last finished epoch (``igrl_edu.algorithms.checkpoint``); pass it as ``resume``.
    """

    policy: GaussianPolicy
    history: list = field(default_factory=list)
    config: Any = None
    value_fn: Optional[ValueFunction] = None
    interrupted: bool = False
    stage: Optional[str] = None
    checkpoint: Optional[dict] = field(default=None, repr=False)

    def column(self, key: str) -> np.ndarray:
        """One history field over epochs, as an array (e.g. ``result.column("reward_per_step")``)."""
        if self.history and key not in self.history[0]:
            raise KeyError(f"the history has no field {key!r}; its fields are {sorted(self.history[0])}")
        return np.asarray([row[key] for row in self.history])

    def save(self, out_dir: str, overwrite: bool = False, record: Optional[dict] = None) -> None:
        """Write the run into ``out_dir`` (a new or empty directory unless ``overwrite``).

        Files (``igrl_edu.runs.folder``): ``policy.pt`` (the policy;
        ``igrl_edu.policies.load_policy`` reads it), ``value.pt`` (the value function's weights,
        where there is one), ``trainer.pt`` (the snapshot to resume from, where the trainer
        makes one), ``history.json`` (the epochs, ``interrupted`` and ``stage``) and
        ``config.json`` (the config, plus ``record``: what the caller wants kept with it, e.g.
        the env id and versions). Each file is written to a temporary name and renamed, so an
        interrupted save leaves no half-written file.
        """
        write_run(out_dir, self, overwrite, record)


def seed_everything(seed: int) -> torch.Generator:
    """Seed torch, NumPy and Python from the run's streams; return a torch generator for minibatch shuffling.

    torch's global generator gets the run's ``"torch"`` stream (the networks' initial weights,
    then the actions sampled while collecting), NumPy's and Python's the ``"numpy"`` stream, the
    returned generator the ``"minibatches"`` stream (``igrl_edu.seeding``).
    """
    random.seed(nested_seed(seed, "numpy"))
    np.random.seed(nested_seed(seed, "numpy"))
    torch.manual_seed(stream_seed(seed, "torch"))
    gen = torch.Generator()
    gen.manual_seed(stream_seed(seed, "minibatches"))
    return gen


def _bar_class():
    """tqdm's progress bar for where the code runs: a widget in a notebook with ipywidgets, text elsewhere.

    This is tqdm.auto's choice, made without tqdm.auto where it would misfire: imported in a notebook
    without ipywidgets (a wheel installed without the ``[lessons]`` extra, a hosted notebook), it
    warns "IProgress not found" and falls back to the text bar; here the text bar comes without the
    warning. Outside a notebook (a terminal, a script) it is tqdm's text bar, without importing IPython.
    """
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    if shell is not None and "IPKernelApp" in shell.config:
        try:
            import ipywidgets  # noqa: F401  (the notebook bar is one of its widgets)
        except ImportError:
            pass
        else:
            from tqdm.auto import tqdm as notebook_bar

            return notebook_bar
    from tqdm.std import tqdm as text_bar

    return text_bar


#: The progress bar class every trainer and experiment uses (see ``_bar_class``).
tqdm = _bar_class()


def progress(total: int, desc: str, quiet: bool, first: int = 0):
    """A tqdm bar over epochs ``first .. total - 1`` (a widget in notebooks, text in a terminal)."""
    return tqdm(range(first, total), desc=desc, disable=quiet, leave=False, dynamic_ncols=True, initial=first, total=total)


@contextlib.contextmanager
def keep_on_interrupt(result: TrainResult, stage: Optional[str] = None) -> Iterator[TrainResult]:
    """Turn Ctrl-C into ``result.interrupted = True``; the history and policy are kept."""
    try:
        yield result
    except KeyboardInterrupt:
        result.interrupted = True
        result.stage = result.stage or stage
        warnings.warn(
            f"training interrupted after {len(result.history)} epochs; the result keeps the history and last policy",
            stacklevel=3,
        )


def resolve_device(device: str) -> torch.device:
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device='cuda' was asked for, but torch sees no CUDA GPU; use device='cpu'")
    return torch.device(device)


def policy_for(venv, network, init_log_std: Optional[float] = None) -> GaussianPolicy:
    """A new Gaussian policy for a vector env's spaces, built as ``network`` (a ``NetworkConfig``) says."""
    return make_policy(
        venv.single_observation_space, venv.single_action_space, network.arch, network.hidden, network.activation,
        network.init_log_std if init_log_std is None else init_log_std, network.obs_norm,
    )
