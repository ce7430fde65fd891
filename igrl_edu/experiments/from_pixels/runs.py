"""The paper's own plan (Sec. 4), from pixels: pi_IL, pi_PPO, pi_RRI and pi_IBRL on camera frames.

The paper meant to "train two baseline policies ... pi_IL and pi_PPO" on CARLA's camera images,
derive pi_RRI and pi_IBRL from the clone, and "compare the three RL policies on a variety of
task-performance metrics, as well as convergence rates". Images made it "weeks, if not months"
(Sec. 6.2), so it never ran. Here it runs on the car world's lane task (our stand-in for CARLA):

- Task: ``igrl_edu/CarWorld-v0`` with the lane reward (leaving the road ends the episode), the
  policy reading the dashboard camera only: the last ``frames`` frames stacked along the
  channels (``envs.wrappers.CameraFrames``). One frame shows where the road goes but not how fast the car
  moves; CIL (the paper's ref. [4]) feeds the speed to its network as a measurement, we let
  the network see it in the motion between two frames instead. The expert, the scripted
  ``LaneExpert``, reads the car's privileged state, as CARLA's autopilot does for CIL's data.
- Methods, and what each takes from the expert:

  ==============  =========================================================================
  ``bc``          Algorithm 1 on a fixed set of expert frames; also at several data sizes
  ``dagger``      DAgger (Ross et al. 2011): the expert labels the frames the learner visits
  ``ppo``         PPO from a random network: no expert at all (pi_PPO)
  ``rri``         PPO from the clone's weights (pi_RRI, Sec. 3.2): the clone's frames once
  ``rri_frozen``  RRI with the convolutional layers kept at the clone's weights (Sec. 6.1)
  ``ibrl``        PPO on r + lambda log(pi_IL / pi_theta), lambda = 0.05 (pi_IBRL, eq. 6)
  ``ibrl_<lam>``  the same with another lambda (the paper: "quite sensitive")
  past the paper  ``dagger_geometric``, ``ibrl_calibrated``, ``guided_dapg``,
                  ``guided_kickstart``, and the sigma_IL sweep's ``ibrl_sigma<s>``: module ``guided``
  ==============  =========================================================================

  Every RL method gets the same CNN and the same env-step budget; RRI's critic warm-up is
  part of its budget. The clone pi_IL that RRI and IBRL start from is cloned on ``demos``
  (two clean expert episodes from one spawn point, 400 frames: the clone is brittle), and
  DAgger starts from the same frames.
- Metrics, per method and seed, from every spawn point (``evaluate``, ``driving.LaneEvaluation``):
  route completion (the metres driven over the expert's from the same start, capped at 1: the
  score), success rate (completion >= 0.9 without leaving the road), the share of episodes that
  stayed on the road (however far they got), distance (m), mean |lateral offset| over the
  moving episodes (m) and lane reward per step. The starts come from the seed
  (``driving.evaluation_starts``): every method of a seed drives the same ones. Convergence:
  the same metrics along training, every ``eval_every`` epochs (RL) or after every round
  (DAgger), against env steps and expert labels.

``run_method(method, seed, preset, device)`` runs one (method, seed) and returns a JSON-ready
dict, as ``paper_fake_carla.run_method`` does; the settings are in ``preset``, and ``report`` and
``figures`` turn the runs into ``summary.json``, the figures and the report's section.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable, Optional

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorEnv

from igrl_edu.algorithms import dagger, ibrl, imitation, ppo, rri
from igrl_edu.algorithms.runner import ExpertActor, Runner
from igrl_edu.algorithms.training import resolve_device
from igrl_edu.envs import CAR_WORLD_ID
from igrl_edu.envs.experts import LaneExpert, lane_experts
from igrl_edu.envs.wrappers import newest_frame
from igrl_edu.experiments.driving import LaneEvaluation, drive_many, evaluation_starts, expert_routes
from igrl_edu.experiments.experiment import seeded
from igrl_edu.experiments.from_pixels import guided
from igrl_edu.experiments.from_pixels.preset import DAGGER_GEOMETRIC, IBRL_CALIBRATED, METRICS, PixelPreset, sigma_of
from igrl_edu.experiments.lane_task import DemoSpec, one_env_per_start
from igrl_edu.policies import GaussianPolicy


# --------------------------------------------------------------------------- building blocks
def training_env(preset: PixelPreset, num_envs: int) -> VectorEnv:
    """``num_envs`` cars on the lane task from camera frames, each reset at a random spawn point.

    The native vector car world, its frames stacked per car (``preset.vector_wrapper``): the
    numbers of ``num_envs`` single envs each in ``preset.wrapper``, stepped together.
    """
    venv = gym.make_vec(CAR_WORLD_ID, num_envs, vectorization_mode="vector_entry_point", **preset.env_kwargs)
    wrap = preset.vector_wrapper
    return wrap(venv) if wrap is not None else venv


def ppo_config(preset: PixelPreset, seed: int, device: str):
    """The PPO run every RL method shares ("held the training hyperparameters fixed", Sec. 5.1), for one seed."""
    return seeded(preset.ppo, seed, device)


def expert_frames(spec: DemoSpec, preset: PixelPreset, seed: int) -> imitation.Demonstrations:
    """The expert's (camera frames, action) pairs of ``spec``, as the policies see the frames."""
    return spec.collect(seed, preset.env_kwargs, preset.vector_wrapper)


def clone(spec: DemoSpec, preset: PixelPreset, seed: int, device: str) -> GaussianPolicy:
    """Algorithm 1 on the expert frames of ``spec``: a clone with its sigma fitted (pi_IL)."""
    return imitation.train(expert_frames(spec, preset, seed), seeded(preset.imitation, seed, device), quiet=True).policy


def starts(preset: PixelPreset, seed: int) -> tuple:
    """(spawn indices, reset seeds) of the evaluation episodes of ``seed``: the same for every method of it."""
    return evaluation_starts(seed, preset.eval_spawn_indices, preset.eval_repeats)


class Views:
    """A sink that keeps, per car, the last ``keep`` camera frames the policy saw and the car's offset then.

    At step t the policy sees x_t (its newest frame is the picture) with the car at offset o_t, the
    offset of the state it acts in: the reset's for t = 0, then the one the step before returned.
    The pair (frame, offset) of one entry is therefore of one moment, before the action of step t.
    """

    def __init__(self, channels: int, keep: Optional[int] = None):
        self.channels, self.keep = channels, keep
        self.frames, self.offsets, self.steps = None, None, None

    def start(self, reset_info: dict) -> None:
        offsets = np.asarray(reset_info["offset"], dtype=np.float64)
        self._now = offsets.copy()  # o_t of each car's current state
        self.frames, self.offsets = [[] for _ in offsets], [[] for _ in offsets]
        self.steps = [0] * len(offsets)

    def add(self, t, x, step, rew, terminated, truncated, info, active) -> None:
        for i in range(len(rew)):
            if active is not None and not active[i]:
                continue
            self.frames[i].append(newest_frame(x[i].cpu().numpy(), self.channels))
            self.offsets[i].append(float(self._now[i]))
            self.steps[i] += 1
            if self.keep is not None and len(self.frames[i]) > self.keep:
                self.frames[i].pop(0)
                self.offsets[i].pop(0)
        # the state the next step acts in: after an episode's end, the top-level info is the next reset's
        self._now = np.asarray(info["offset"], dtype=np.float64)


def evaluate(policy, preset: PixelPreset, seed: int, views: bool = False) -> dict:
    """The ``METRICS`` of ``policy`` (or the expert) on the evaluation starts of ``seed``.

    Besides the means, per episode in the order of ``starts(preset, seed)``: ``completion``,
    ``success`` (0/1), ``on_road`` (0/1) and ``distance`` (m); ``paths``, the xy of every episode
    (m, one decimal). With ``views``: ``views``, the last ``preset.failure_frames`` camera frames
    each car's policy saw, with the offsets then and the episode's length (``Views``), recorded
    during these very episodes.
    """
    spawns, seeds = starts(preset, seed)
    sink = Views(preset.image_shape[0], preset.failure_frames) if views else None
    trajectories = drive_many(policy, spawns, seeds, preset.env_kwargs, preset.eval_max_steps, wrapper=preset.vector_wrapper,
                              sink=sink)
    ev = LaneEvaluation.of(trajectories, expert_routes(spawns, seeds, preset.eval_max_steps, preset.env_kwargs))
    out = {**ev.as_dict(), "completion": ev.completion.round(4).tolist(), "success": ev.success.astype(int).tolist(),
           "on_road": ev.on_road.astype(int).tolist(), "distance": ev.distance.round(2).tolist(),
           "paths": [np.round(t.xy, 1).tolist() for t in trajectories]}
    if views:
        out["views"] = [{"frames": f, "offsets": o, "steps": n} for f, o, n in zip(sink.frames, sink.offsets, sink.steps)]
    return out


class EvaluateEvery:
    """PPO's minibatch loop (``ppo.update``), and an evaluation of the policy every ``every`` epochs.

    Passed to the trainers as ``update_fn``. The first evaluation comes before the first update
    (the policy PPO starts from: 0 env steps of learning), the next after every ``every``-th
    epoch and after the last. Evaluation drives separate envs with the deterministic policy and
    draws no random numbers, so the training run is the same with or without it.
    """

    def __init__(self, preset: PixelPreset, epochs: int, seed: int, update: Callable = ppo.update):
        self.preset, self.epochs, self.seed, self.update = preset, epochs, seed, update
        self.done = 0
        self.points: list = []  # {"env_steps", metric...} per evaluation

    def _evaluate(self, policy) -> None:
        self.points.append({"env_steps": self.done * self.preset.ppo.steps_per_epoch,
                            **_metrics(policy, self.preset, self.seed)})

    def __call__(self, policy, value_fn, *args, **kwargs) -> dict:
        if self.done == 0:
            self._evaluate(policy)
        stats = self.update(policy, value_fn, *args, **kwargs)
        self.done += 1
        if self.done % self.preset.eval_every == 0 or self.done == self.epochs:
            self._evaluate(policy)
        return stats


# --------------------------------------------------------------------------- one run
def run_method(method: str, seed: int, preset: PixelPreset, device: str = "cpu", quiet: bool = True) -> dict:
    """Train ``method`` with ``seed`` on camera frames; return its metrics and curves (JSON-ready).

    Keys: method, seed, expert_labels (expert actions the method used), env_steps (env steps
    the learner drove), the ``METRICS`` of the final policy on the seed's evaluation starts and
    per evaluation episode (``completion``, ``success``, ``on_road``, ``distance``), ``curve``
    (the same metrics along training: a list of dicts with ``env_steps`` and ``expert_labels``),
    ``steps_to_threshold`` and ``labels_to_threshold`` (env steps and expert labels of the first
    evaluation with route completion >= threshold; None if never: censored at the budget),
    ``path`` (the car's xy from ``path_spawn`` in the final evaluation), ``failure`` (the camera
    frames of the final evaluation's first episode that left the road, or None), ``policy_std``,
    RL methods' per-epoch training diagnostics, ``wall_time`` and ``cpu_time`` (s). The methods past
    the paper (``guided``) add theirs: ``sigma_il`` (and the calibrated rule's ``held_out_residual``
    and ``sigma_dart``) for IBRL, ``guide``, ``guide_weight`` and ``guide_loss`` for guided PPO.

    ``method``: one of ``preset.methods`` (the comparison) or ``preset.study_methods`` (the sigma_IL sweep).
    """
    if method not in preset.methods + preset.study_methods:
        raise ValueError(f"method must be one of {preset.methods + preset.study_methods}; got {method!r}")
    resolve_device(device)
    start, cpu_start = time.perf_counter(), time.process_time()
    pi_il = clone(preset.demos, preset, seed, device) if method != "ppo" else None
    labels = preset.demos.pairs + guided.extra_labels(method, preset)
    env_steps, extra = 0, {}
    if method == "bc":
        policy = pi_il
        curve = []
        for spec in preset.bc_sizes:  # the seed's data sets are nested: its first episodes, then more
            p = pi_il if spec == preset.demos else clone(spec, preset, seed, device)
            curve.append({"expert_labels": spec.pairs, "env_steps": 0, "episodes": spec.n_episodes,
                          "spawn_points": list(spec.spawn_points), **_metrics(p, preset, seed)})
    elif method in ("dagger", DAGGER_GEOMETRIC):
        policy, curve, env_steps, labels = _dagger(pi_il, preset, seed, device, method)
    else:
        policy, curve, extra = _rl(method, pi_il, preset, seed, device, quiet)
        env_steps = preset.env_steps
        if method == "ppo":
            labels = 0
        for point in curve:
            point["expert_labels"] = labels
    final = evaluate(policy, preset, seed, views=True)
    reached = [p for p in curve if p["route_completion"] >= preset.threshold]
    spawns = starts(preset, seed)[0]
    out = {
        "method": method,
        "seed": seed,
        "expert_labels": labels,
        "env_steps": env_steps,
        **{k: v for k, v in final.items() if k not in ("paths", "views")},
        "curve": curve,
        # the first evaluation at or above the threshold; None: never within the budget (censored)
        "steps_to_threshold": reached[0]["env_steps"] if reached else None,
        "labels_to_threshold": reached[0]["expert_labels"] if reached else None,
        "path": final["paths"][spawns.index(preset.path_spawn)] if preset.path_spawn in spawns else None,
        "failure": failure_frames(final, preset, seed),
        "policy_std": policy.std.tolist(),
        **extra,
        "wall_time": time.perf_counter() - start,
        "cpu_time": time.process_time() - cpu_start,  # this process's CPU seconds (one torch thread: core-seconds)
    }
    return out


def _metrics(policy, preset: PixelPreset, seed: int) -> dict:
    metrics = evaluate(policy, preset, seed)
    return {k: metrics[k] for k in METRICS}


def _dagger(pi_il, preset: PixelPreset, seed: int, device: str, method: str = "dagger"):
    """DAgger from pi_IL's expert frames: the preset's ``dagger`` rounds of whole episodes from random starts
    (``dagger_geometric``: the same rounds with beta_i = p^i, ``guided.dagger_config``)."""
    base = guided.dagger_config(preset, method)
    config = dataclasses.replace(base, imitation=seeded(base.imitation, seed, device), seed=seed)
    n = config.num_envs
    venv = training_env(preset, n)
    try:
        result = dagger.train(venv, lane_experts(n), config, initial=expert_frames(preset.demos, preset, seed),
                              evaluate=lambda p: _metrics(p, preset, seed), quiet=True)
    finally:
        venv.close()
    curve = [{"round": r["round"], "beta": r["beta"], "expert_share": _num(r["expert_share"]),
              "label_gap": _num(r["label_gap"]), "expert_labels": r["expert_labels"], "env_steps": r["env_steps"],
              **{k: r[k] for k in METRICS}} for r in result.history]
    last = result.history[-1]
    return result.policy, curve, last["env_steps"], last["expert_labels"]


def _num(x: float) -> Optional[float]:
    """A float for JSON: None for NaN (round 0 of DAgger has no learner steps; |offset| where no car moved)."""
    return None if x is None or np.isnan(x) else float(x)


def frozen_layers(policy: GaussianPolicy) -> tuple:
    """The convolutional layers of a CNN policy (and their BatchNorms): what RRI-frozen keeps."""
    return tuple(name for name in policy.layer_names() if name.startswith("body.convs."))


#: What an RL method's summary keeps of each training epoch (``ppo.train``'s history).
TRAIN_KEYS = ("reward_per_step", "bonus_per_step", "episode_return", "approx_kl", "policy_step", "policy_grad_norm",
              "value_grad_norm", "policy_clip_factor", "value_clip_factor")


def _rl(method: str, pi_il, preset: PixelPreset, seed: int, device: str, quiet: bool):
    """One RL run with its learning curve: PPO from scratch, RRI (frozen or not), IBRL, or a method of ``guided``."""
    hook = EvaluateEvery(preset, preset.ppo.epochs, seed)
    venv = training_env(preset, preset.ppo.num_envs)
    lam = bonus_lambda(method, preset)
    more = {}
    try:
        if guided.is_guided_rl(method, preset):
            result, more = guided.train_rl(method, venv, pi_il, expert_frames(preset.demos, preset, seed), preset,
                                           seed, device, quiet, hook)
        elif method == "ppo":
            result = ppo.train(venv, ppo_config(preset, seed, device), quiet=quiet, desc="PPO", update_fn=hook)
        elif method in ("rri", "rri_frozen"):
            config = dataclasses.replace(preset.rri, ppo=seeded(preset.rri.ppo, seed, device),
                                         freeze=frozen_layers(pi_il) if method == "rri_frozen" else ())
            result = rri.train(venv, pi_il, config, quiet=quiet, desc=method, update_fn=hook)
        else:
            config = dataclasses.replace(preset.ibrl, ppo=seeded(preset.ibrl.ppo, seed, device), bonus_lambda=lam)
            result = ibrl.train(venv, pi_il, config, quiet=quiet, desc=method, update_fn=hook)
    finally:
        venv.close()
    history = result.history
    extra = {
        "bonus_lambda": lam,
        **{f"train_{key}": [_num(h.get(key)) for h in history] for key in TRAIN_KEYS},
        "interrupted": result.interrupted,
        **more,
    }
    return result.policy, hook.points, extra


def bonus_lambda(method: str, preset: PixelPreset) -> Optional[float]:
    """The lambda of an IBRL method (``ibrl``, ``ibrl_calibrated``, ``ibrl_sigma<s>``: the preset's;
    ``ibrl_<lam>``: lam); None for the others."""
    if method in ("ibrl", IBRL_CALIBRATED) or sigma_of(method) is not None:
        return preset.ibrl.bonus_lambda
    return float(method.split("_", 1)[1]) if method.startswith("ibrl_") else None


def failure_frames(final: dict, preset: PixelPreset, seed: int) -> Optional[dict]:
    """The camera frames before the car left the road, in the final evaluation's first episode that did.

    The frames are the evaluation's own (``evaluate(..., views=True)`` recorded them while the cars
    drove together), not a replay. Returns None if every episode stayed on the road, else
    {spawn_index, eval_seed (the episode's reset seed), distance, frames (the last
    ``failure_frames`` views, uint8 H x W x 3 as lists), offsets (m, of the state each frame
    shows), first_step (the step of the first frame kept), steps (the episode's length)}.
    """
    failed = [i for i, ok in enumerate(final["on_road"]) if not ok]
    if not failed:
        return None
    i = failed[0]
    spawns, seeds = starts(preset, seed)
    view = final["views"][i]
    frames = [np.round(np.clip(f, 0, 1) * 255).astype(np.uint8).tolist() for f in view["frames"]]
    return {"spawn_index": spawns[i], "eval_seed": seeds[i], "distance": final["distance"][i], "frames": frames,
            "offsets": view["offsets"], "first_step": view["steps"] - len(frames), "steps": view["steps"]}


def expert_run(preset: PixelPreset, seeds) -> dict:
    """The scripted expert on every seed's evaluation starts (means over seeds), its path from ``path_spawn``
    in the first seed's evaluation, and camera frames along it (for the figures)."""
    seeds = list(seeds)
    per_seed = [evaluate(LaneExpert(), preset, s) for s in seeds]
    metrics = {k: float(np.nanmean([m[k] for m in per_seed])) for k in METRICS}
    spawns, eval_seeds = starts(preset, seeds[0])
    k = spawns.index(preset.path_spawn) if preset.path_spawn in spawns else 0
    venv = one_env_per_start([spawns[k]], preset.env_kwargs, preset.eval_max_steps, wrapper=preset.vector_wrapper)
    try:
        runner = Runner(venv)
        runner.reset(seed=[eval_seeds[k]])
        views = Views(preset.image_shape[0])
        views.start(runner.reset_info)
        runner.run(ExpertActor(lane_experts(1)), views, episodes_per_env=1, max_steps=preset.eval_max_steps + 1)
    finally:
        venv.close()
    frames = views.frames[0]
    picks = np.linspace(0, len(frames) - 1, 4).round().astype(int)
    return {**metrics, "path": per_seed[0]["paths"][k], "distance_per_seed": [m["mean_distance"] for m in per_seed],
            "frames": [np.round(frames[i] * 255).astype(np.uint8).tolist() for i in picks],
            "frame_steps": picks.tolist()}
