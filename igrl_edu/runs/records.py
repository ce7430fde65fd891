"""What a run records about itself: the software that made it, the device, the torch threads, the command line.

``igrl train`` and ``igrl reproduce`` keep this (``run_record``) beside their results, so that a
result explains itself; ``version_note`` says when a saved run was written by another igrl_edu.
"""
from __future__ import annotations

import platform
import shlex
import sys
from typing import Optional, Sequence


def versions() -> dict:
    """The versions of igrl_edu, its dependencies and Python."""
    import gymnasium
    import numpy
    import pymunk
    import torch

    import igrl_edu

    return {
        "igrl_edu": igrl_edu.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "pymunk": pymunk.version,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
    }


def device_name(device: str) -> str:
    """``"cpu"``, or ``"cuda (<GPU name>)"``."""
    if device == "cuda":
        import torch

        return f"cuda ({torch.cuda.get_device_name(0)})"
    return device


def command_line(argv: Optional[Sequence[str]] = None) -> str:
    """The command as typed, ``igrl ...`` (``argv``: the arguments after ``igrl``; default sys.argv[1:])."""
    return shlex.join(["igrl", *(sys.argv[1:] if argv is None else argv)])


def run_record(device: str, argv: Optional[Sequence[str]] = None, threads: Optional[int] = None) -> dict:
    """What every saved run keeps about how it was made: the command, the versions, the device, and the
    torch thread count (``threads``, default this process's: results differ in the last digits between
    counts, so the same seed gives the same curve only with the same count)."""
    import torch

    return {"command": command_line(argv), "versions": versions(), "device": device_name(device),
            "torch_threads": int(torch.get_num_threads() if threads is None else threads)}


def version_note(saved: dict) -> Optional[str]:
    """None when ``saved`` (a config.json) was written by this igrl_edu; else "written by ..., this is ..."."""
    import igrl_edu

    recorded = saved.get("versions")
    theirs = recorded.get("igrl_edu") if isinstance(recorded, dict) else None
    if theirs == igrl_edu.__version__:
        return None
    made_by = f"igrl_edu {theirs}" if theirs else "an igrl_edu that recorded no version (0.1.0 or older)"
    return f"written by {made_by}; this is igrl_edu {igrl_edu.__version__}"
