"""The run folder: what ``TrainResult.save`` and ``igrl train`` write, and how it is read back.

    policy.pt      the policy (``igrl_edu.policies.load_policy`` reads it)
    value.pt       the value function's weights, where the trainer learns one
    trainer.pt     the snapshot to resume from, where the trainer makes one (PPO, RRI, IBRL)
    history.json   {"interrupted", "stage", "epochs": one dict per finished epoch}
    config.json    the config (``configs.config_to_dict``) and what the caller recorded beside it
                   (the env id and kwargs, the command, the versions: ``records.run_record``)
    clone/         rri and ibrl of ``igrl train`` without --il-dir: the clone, a run folder of its own

Every file is written atomically. Reading a file back that cannot be used raises a
``RecordError`` whose one line names the file and what was expected.
"""
from __future__ import annotations

import os
import zipfile
from typing import Any, Optional

from igrl_edu.runs.configs import config_to_dict
from igrl_edu.runs.files import RecordError, atomic, write_json
from igrl_edu.runs.records import version_note

POLICY_FILE = "policy.pt"
VALUE_FILE = "value.pt"
TRAINER_FILE = "trainer.pt"
HISTORY_FILE = "history.json"
CONFIG_FILE = "config.json"
#: rri/ibrl of ``igrl train`` without --il-dir: the clone is saved in OUT/clone, a run of its own.
CLONE_DIR = "clone"


def write_run(out_dir: str, result: Any, overwrite: bool = False, record: Optional[dict] = None) -> None:
    """Write a trainer's result (``TrainResult``) into ``out_dir``, a new or empty directory unless ``overwrite``.

    ``record``: what the caller wants kept in config.json beside the config (and beside
    ``torch_threads``, this process's torch thread count, unless ``record`` names the run's own).
    """
    import torch

    from igrl_edu.policies import save_policy

    if os.path.exists(out_dir) and (not os.path.isdir(out_dir) or (os.listdir(out_dir) and not overwrite)):
        raise FileExistsError(f"{out_dir!r} already exists and is not empty; choose a new directory "
                              "(or pass overwrite=True)")
    os.makedirs(out_dir, exist_ok=True)
    atomic(os.path.join(out_dir, POLICY_FILE), lambda f: save_policy(result.policy, f))
    if result.value_fn is not None:
        atomic(os.path.join(out_dir, VALUE_FILE), lambda f: torch.save(
            {k: v.detach().cpu() for k, v in result.value_fn.state_dict().items()}, f))
    if result.checkpoint is not None:
        atomic(os.path.join(out_dir, TRAINER_FILE), lambda f: torch.save(result.checkpoint, f))
    write_json(os.path.join(out_dir, HISTORY_FILE),
               {"interrupted": result.interrupted, "stage": result.stage, "epochs": result.history})
    # the thread count the run was made with: the same seed gives the same curve only with the same count
    write_json(os.path.join(out_dir, CONFIG_FILE), {**config_to_dict(result.config),
                                                    "torch_threads": torch.get_num_threads(), **(record or {})})


def write_stopped(out_dir: str, config: Any, record: dict, stage: str) -> None:
    """A run stopped before its trainer returned: its config and a history that says where (no policy)."""
    write_json(os.path.join(out_dir, HISTORY_FILE), {"interrupted": True, "stage": stage, "epochs": []})
    write_json(os.path.join(out_dir, CONFIG_FILE), {**config_to_dict(config), **record})


def read_policy(path: str, what: str = "a policy.pt written by 'igrl train'", saved: Optional[dict] = None):
    """Load the policy in ``path``; a ``RecordError`` that says why not otherwise.

    ``saved``: the run's config.json, to say which igrl_edu wrote the file when this one cannot read it.
    """
    from igrl_edu.policies import load_policy

    if not os.path.isfile(path):
        raise RecordError(f"{path!r} not found; expected {what}")
    if os.path.getsize(path) == 0:
        raise RecordError(f"{path!r} is empty (a save or copy that did not finish?); expected {what}")
    if not zipfile.is_zipfile(path):
        raise RecordError(f"{path!r} is not a complete torch file (truncated, or not written by torch.save); expected {what}")
    try:
        return load_policy(path)
    except Exception as err:  # noqa: BLE001 -- any failure to rebuild the policy is the file's, said in one line
        note = version_note(saved) if saved is not None else None
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        if isinstance(err, KeyError):
            reason = f"it has no entry {err}"
        raise RecordError(f"cannot load {path!r}: {reason}{'; the run was ' + note if note else ''}; expected {what}") from None


def read_snapshot(path: str) -> dict:
    """The trainer.pt snapshot in ``path`` (tensors and plain values only); a ``RecordError`` if it cannot be read."""
    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 -- a damaged snapshot, said in one line
        raise RecordError(f"cannot read {path!r} ({str(err).splitlines()[0]}); "
                          "expected the trainer.pt snapshot that 'igrl train' saves") from err
