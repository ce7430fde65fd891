"""A run's history as TensorBoard event files (``--tensorboard DIR`` of ``igrl train`` and ``igrl reproduce``).

TensorBoard is optional (``pip install ".[tensorboard]"``), as in Stable-Baselines3 and CleanRL: it
is imported here only, when events are written or read. What is written is a trainer's
``TrainResult.history``, after training (the trainers have no per-epoch hook): one scalar per
history field and finished epoch, tagged ``train/<field>``; list fields get one tag per component,
``train/policy_std/steer``. Fields that are not numbers (``phase``), the step and the clock
(``epoch``, ``env_steps``, ``wall_time``) and non-finite values (``episode_return`` of an epoch in
which no episode ended is NaN) are not written.

Two tags are not history fields. ``time/env_steps_per_second`` is the run's throughput so far,
env steps / wall time, as SB3's ``time/fps`` and CleanRL's ``charts/SPS`` (rows with ``env_steps``
only: RL and DAgger). ``train/bonus_per_step`` (the eq. (6) bonus) is left out of a run that had
none, a plain PPO or RRI run, whose history holds a zero in every epoch: only IBRL has a bonus to show.

The step of a row is its ``env_steps`` (RL: the x-axis of SB3 and CleanRL) or else its ``epoch``
(cloning); its time is the run's clock (``wall_time``), so that TensorBoard's "relative" axis is
training time. A history is written whole each time, with ``purge_step`` at its first step:
TensorBoard then shows each step once even when a resumed run writes again into the same folder.

    tensorboard --logdir DIR
"""
from __future__ import annotations

import glob
import math
import os
import time
from typing import Optional, Sequence

TENSORBOARD_MISSING = 'writing TensorBoard event files needs TensorBoard, which is not installed: pip install ".[tensorboard]"'
PREFIX = "train"  # the tags' group in TensorBoard: train/reward_per_step, ...
NOT_SCALARS = ("epoch", "env_steps", "wall_time")  # the step and the clock of a row, not curves
THROUGHPUT_TAG = "time/env_steps_per_second"  # SB3's time/fps, CleanRL's charts/SPS
BONUS_FIELD = "bonus_per_step"  # written only where some epoch had a bonus (IBRL)


class TensorBoardMissing(ValueError):
    """``--tensorboard`` without the tensorboard package; the message says how to install it."""


def require_tensorboard() -> None:
    """Raise ``TensorBoardMissing`` unless event files can be written and read here."""
    try:
        import tensorboard  # noqa: F401
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        raise TensorBoardMissing(TENSORBOARD_MISSING) from None


def scalars(row: dict, names: Optional[Sequence[str]] = None, leave_out: Sequence[str] = ()) -> dict:
    """The tags and values one history row gives: ``{"reward_per_step": 0.4, "policy_std/steer": 0.9, ...}``.

    ``names``: what to call the components of list fields (default 0, 1, ...); ``leave_out``: fields not written.
    """
    out = {}
    for key, value in row.items():
        if key in NOT_SCALARS or key in leave_out:
            continue
        if isinstance(value, (list, tuple)):
            labels = names if names is not None and len(names) == len(value) else [str(i) for i in range(len(value))]
            out.update({f"{key}/{label}": v for label, v in zip(labels, value) if _is_number(v)})
        elif _is_number(value):
            out[key] = value
    return {tag: float(v) for tag, v in out.items() if math.isfinite(v)}


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def throughput(row: dict) -> Optional[float]:
    """Env steps per second of wall time up to this row (None without env steps or time)."""
    steps, seconds = row.get("env_steps"), row.get("wall_time")
    if not (_is_number(steps) and _is_number(seconds)) or seconds <= 0:
        return None
    return float(steps) / float(seconds)


def unused_fields(history: Sequence[dict]) -> tuple:
    """Fields of the history that say nothing: the bonus of a run that had none (zero in every row)."""
    bonus = [row[BONUS_FIELD] for row in history if BONUS_FIELD in row]
    return (BONUS_FIELD,) if bonus and all(b == 0 for b in bonus) else ()


def step_of(row: dict) -> int:
    """A row's TensorBoard step: ``env_steps`` where the row has it, else ``epoch``."""
    return int(row["env_steps"] if "env_steps" in row else row["epoch"])


def write_history(log_dir: str, history: Sequence[dict], names: Optional[Sequence[str]] = None,
                  prefix: str = PREFIX) -> int:
    """Write the history's scalars as one TensorBoard run in ``log_dir``; returns how many were written."""
    require_tensorboard()
    from torch.utils.tensorboard import SummaryWriter

    if not history:
        return 0
    # the clock: the last row is now, the others as much earlier as the run's wall_time says
    end = history[-1].get("wall_time", 0.0)
    start = time.time() - end
    written = 0
    leave_out = unused_fields(history)
    writer = SummaryWriter(log_dir, purge_step=step_of(history[0]))
    try:
        for row in history:
            step, walltime = step_of(row), start + row.get("wall_time", end)
            for tag, value in scalars(row, names, leave_out).items():
                writer.add_scalar(f"{prefix}/{tag}", value, step, walltime=walltime)
                written += 1
            fps = throughput(row)
            if fps is not None:
                writer.add_scalar(THROUGHPUT_TAG, fps, step, walltime=walltime)
                written += 1
    finally:
        writer.close()
    return written


def has_events(log_dir: str) -> bool:
    """Whether ``log_dir`` holds TensorBoard event files."""
    return bool(glob.glob(os.path.join(glob.escape(log_dir), "events.out.tfevents.*")))


def read_scalars(log_dir: str) -> dict:
    """The scalars of the run in ``log_dir`` as TensorBoard shows them: ``{tag: [(step, value), ...]}``."""
    require_tensorboard()
    from tensorboard.backend.event_processing import event_accumulator

    acc = event_accumulator.EventAccumulator(log_dir, size_guidance={event_accumulator.SCALARS: 0})  # 0: keep all
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
