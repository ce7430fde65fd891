"""Snapshots of a training run at an epoch boundary, so that it can be continued exactly.

A snapshot holds everything the next epoch depends on: the weights of pi and V, the optimizer's
state, every random generator (Python, NumPy, torch, the minibatch shuffler), and the runner --
each environment's exact state (``get_state`` of igrl_edu's worlds and of the wrappers that keep
state, such as the frame stack), its time-limit counter, the
current observations and the running episode returns. Restoring it and training on gives, on the
CPU, the same epochs as a run that was never stopped.

Wrappers that keep state between steps (the frame stack of the camera tasks) are saved with the
world: each has ``get_state``/``set_state`` for its own state. A wrapper that might keep state and
has neither is refused when the run is resumed (a resumed run would differ from the first step
on); gymnasium's transforms and input checks keep none and need none. Environments without
``get_state`` (e.g. gymnasium's Pendulum) cannot be put back mid-episode: a resumed run starts
fresh episodes there (with a warning), and its later epochs differ.

Snapshots contain tensors, numbers, strings, lists and dicts only, so that ``torch.load`` with
``weights_only=True`` reads them (NumPy arrays are stored as tensors and given back as arrays).
"""
from __future__ import annotations

import copy
import random
import warnings
from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import SyncVectorEnv, VectorWrapper

SNAPSHOT_VERSION = 2  # 2: the envs' wrappers are saved with their worlds


# ---------------------------------------------------------------------------------------------
# Values that torch.load(weights_only=True) can read back
# ---------------------------------------------------------------------------------------------


def to_saveable(obj: Any) -> Any:
    """NumPy arrays and scalars -> tensors and Python numbers, recursively (tuples become lists)."""
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": torch.from_numpy(np.ascontiguousarray(obj).copy())}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu().clone()
    if isinstance(obj, dict):
        return {k: to_saveable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_saveable(v) for v in obj]
    return obj


def from_saveable(obj: Any) -> Any:
    """The inverse of ``to_saveable`` (lists stay lists)."""
    if isinstance(obj, dict):
        if set(obj) == {"__ndarray__"}:
            return obj["__ndarray__"].numpy()
        return {k: from_saveable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_saveable(v) for v in obj]
    return obj


# ---------------------------------------------------------------------------------------------
# Random generators
# ---------------------------------------------------------------------------------------------


def rng_state(generator: Optional[torch.Generator] = None) -> dict:
    """The state of Python's, NumPy's and torch's global generators, and of ``generator``."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, gauss_next = random.getstate()
    return {
        "python": {"version": version, "internal": list(internal), "gauss_next": gauss_next},
        "numpy": {"kind": kind, "keys": keys, "pos": pos, "has_gauss": has_gauss, "gauss": gauss},
        "torch": torch.get_rng_state(),
        "generator": generator.get_state() if generator is not None else None,
    }


def set_rng_state(state: dict, generator: Optional[torch.Generator] = None) -> None:
    py = state["python"]
    random.setstate((py["version"], tuple(py["internal"]), py["gauss_next"]))
    n = state["numpy"]
    np.random.set_state((n["kind"], np.asarray(n["keys"], dtype=np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    torch.set_rng_state(state["torch"])
    if generator is not None and state["generator"] is not None:
        generator.set_state(state["generator"])


# ---------------------------------------------------------------------------------------------
# Environments
# ---------------------------------------------------------------------------------------------

#: gymnasium's wrappers that keep nothing between steps: its transforms of observations, actions
#: and rewards, and its input checks. (``TimeLimit``'s step counter is saved on its own.)
STATELESS_MODULES = ("gymnasium.wrappers.transform_", "gymnasium.wrappers.vector.vectorize_")
STATELESS_WRAPPERS = (gym.wrappers.OrderEnforcing, gym.wrappers.PassiveEnvChecker)


def _wrappers(env):
    """The wrappers around ``env``'s world, outermost first (gymnasium's and vector ones alike)."""
    while isinstance(env, (gym.Wrapper, VectorWrapper)):
        yield env
        env = env.env


def _has_state_methods(wrapper) -> bool:
    return callable(getattr(wrapper, "get_state", None)) and callable(getattr(wrapper, "set_state", None))


def _stateless(wrapper) -> bool:
    return isinstance(wrapper, STATELESS_WRAPPERS) or type(wrapper).__module__.startswith(STATELESS_MODULES)


def _wrapper_state(wrapper) -> dict:
    """One wrapper's own state: TimeLimit's counter, its ``get_state()``, or nothing."""
    if isinstance(wrapper, gym.wrappers.TimeLimit):
        state = wrapper._elapsed_steps
    elif _has_state_methods(wrapper):
        state = wrapper.get_state()
    else:
        state = None
    return {"wrapper": type(wrapper).__name__, "state": state}


def env_state(env) -> dict:
    """An env's exact state: its world's snapshot and each stateful wrapper's own state.

    ``env`` is a ``gym.Env`` or a ``VectorEnv`` (a ``SyncVectorEnv``'s sub-envs are saved one by
    one; a native vector env saves itself). Returns ``{"wrappers": [...outermost first], "world":
    ...}``, or where it cannot be saved ``{"refused": why}`` (a wrapper that may keep state and
    has no ``get_state``/``set_state``) or ``{"missing": why}`` (a world without ``get_state``,
    such as gymnasium's Pendulum).
    """
    wrappers = list(_wrappers(env))
    for wrapper in wrappers:
        if not (isinstance(wrapper, gym.wrappers.TimeLimit) or _has_state_methods(wrapper) or _stateless(wrapper)):
            return {"refused": f"the wrapper {type(wrapper).__name__} keeps state of its own and has no "
                               "get_state/set_state"}
    world = env.unwrapped
    if isinstance(world, SyncVectorEnv):
        subs = [env_state(e) for e in world.envs]
        for key in ("refused", "missing"):
            if any(key in sub for sub in subs):
                return next(sub for sub in subs if key in sub)
        world_state = subs
    elif _has_state_methods(world):
        world_state = world.get_state()
    else:
        return {"missing": f"{type(world).__name__} has no get_state"}
    return {"wrappers": [_wrapper_state(w) for w in wrappers], "world": world_state}


def set_env_state(env, state: dict) -> None:
    """Put ``env`` (built as the saved one was) back into :func:`env_state`'s state."""
    wrappers = list(_wrappers(env))
    names = [type(w).__name__ for w in wrappers]
    saved = [s["wrapper"] for s in state["wrappers"]]
    if names != saved:
        raise ValueError(f"the environment's wrappers {names} are not the saved run's {saved}; "
                         "build it as the run was built")
    world = env.unwrapped
    if isinstance(world, SyncVectorEnv):
        if len(world.envs) != len(state["world"]):
            raise ValueError(f"the vector env holds {len(world.envs)} environments; the saved run had "
                             f"{len(state['world'])}")
        for sub, sub_state in zip(world.envs, state["world"]):
            set_env_state(sub, sub_state)
    else:
        world.set_state(state["world"])
    for wrapper, saved_state in zip(wrappers, state["wrappers"]):
        if isinstance(wrapper, gym.wrappers.TimeLimit):
            wrapper._elapsed_steps = saved_state["state"]
        elif _has_state_methods(wrapper):
            wrapper.set_state(saved_state["state"])


def runner_state(runner) -> dict:
    """What a ``Runner`` carries between epochs: the envs' state (``env_state``), the current
    observations, the running episodes."""
    return {
        "env": env_state(runner.venv),
        "env_obs": np.array(runner.env_obs, copy=True),
        "episode_return": runner.episode_return.copy(),
        "episode_length": runner.episode_length.copy(),
        "env_steps": runner.env_steps,
    }


def set_runner_state(runner, state: dict) -> None:
    """Put a runner (already reset) back into a saved state.

    Raises ``ValueError`` where a wrapper's state was not saved (it would differ after resuming);
    warns and starts fresh episodes where the world itself has no ``get_state``.
    """
    env = state["env"]
    if "refused" in env:
        raise ValueError(f"cannot resume this run exactly: {env['refused']} (give it get_state() and "
                         "set_state(state), an empty dict if it keeps nothing), or start the run afresh")
    if "missing" in env or len(state["env_obs"]) != runner.num_envs:
        warnings.warn(
            "this environment cannot save its state mid-episode (no get_state); the resumed run starts fresh "
            "episodes, so its later epochs will not match an uninterrupted run's exactly",
            stacklevel=3,
        )
        runner.env_steps = state["env_steps"]
        return
    set_env_state(runner.venv, env)
    runner.env_obs = np.asarray(state["env_obs"], dtype=np.float32).copy()
    runner.episode_return[:] = state["episode_return"]
    runner.episode_length[:] = state["episode_length"]
    runner.env_steps = state["env_steps"]


# ---------------------------------------------------------------------------------------------
# The snapshot of a run
# ---------------------------------------------------------------------------------------------


def snapshot(epoch: int, modules: dict, optimizer, generator, runner, history: list, extra: Optional[dict] = None) -> dict:
    """The state after ``epoch`` finished epochs (every tensor copied, on the CPU)."""
    return to_saveable({
        "version": SNAPSHOT_VERSION,
        "epoch": int(epoch),
        "modules": {name: m.state_dict() for name, m in modules.items()},
        "optimizer": copy.deepcopy(optimizer.state_dict()),
        "rng": rng_state(generator),
        "runner": runner_state(runner),
        "history": copy.deepcopy(history),
        "extra": extra or {},
    })


def restore(state: dict, modules: dict, optimizer, generator, runner) -> int:
    """Load a snapshot into freshly built objects; returns the number of epochs already done."""
    state = from_saveable(state)
    if state.get("version") != SNAPSHOT_VERSION:
        raise ValueError(f"this run was saved by another igrl_edu (snapshot version {state.get('version')!r}, "
                         f"expected {SNAPSHOT_VERSION}); it cannot be resumed")
    for name, module in modules.items():
        module.load_state_dict(state["modules"][name])
    optimizer.load_state_dict(state["optimizer"])
    set_runner_state(runner, state["runner"])
    set_rng_state(state["rng"], generator)
    return int(state["epoch"])


def restore_weights(state: dict, modules: dict) -> None:
    """Only the weights of a snapshot (an interrupted run's result: the policy after its last finished epoch)."""
    for name, module in modules.items():
        module.load_state_dict(from_saveable(state["modules"][name]))
