"""``igrl train``: from the command line's values to a saved run, through every stage, and back.

Stages: ``il`` collects expert demonstrations, then clones (Algorithm 1); ``dagger`` runs its
rounds (the expert's own steps, then the learner's, labelled by the expert; ``--epochs`` rounds of
``--steps-per-epoch`` steps); ``pg`` and ``ppo`` run RL; ``rri`` and ``ibrl`` first clone (into OUT/clone, a run of its own, unless ``--il-dir`` names
one), then run RL from or towards the clone. Everything the command line says is checked before
OUT is made. Ctrl-C (or SIGTERM) stops the whole run in whichever stage it is: what finished is
saved, ``history.json`` says ``interrupted: true`` and the stage, and one line says what was
saved or lost. ``--resume OUT`` goes on: the RL stage from its last finished epoch (trainer.pt),
an interrupted clone from the start (cloning is deterministic: the same seed gives the same clone;
it takes seconds on state vectors, minutes on camera frames, whose clone defaults to 10 epochs).
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import re
import sys
import time
from typing import Optional, Sequence

from igrl_edu.cli.common import (
    DEFAULT_DEMONSTRATIONS,
    DEFAULT_IMAGE_DEMONSTRATIONS,
    RESUMABLE,
    TRAINERS,
    UsageError,
    check_env_id,
    check_events_dir,
    check_out,
    check_seed,
    env_spaces,
    interrupted_status,
    parse_env_kwargs,
    prepare_out,
    remove_if_empty,
    set_threads,
)
from igrl_edu.cli.options import add_options, config_options, given, with_values
from igrl_edu.runs.folder import CLONE_DIR

#: Where a run goes without --out: runs/<algorithm>-<env>-<date>-<time>, printed at the start.
DEFAULT_RUNS_DIR = "runs"
#: Algorithm 1's epochs for image observations, where a clone's default is not given: the K = 10
#: of the Fake CARLA experiment (ImitationConfig's 50 passes over 1000 camera frames of 3 x 88 x 200
#: take about 8 minutes on one CPU core; over state vectors, seconds).
IMAGE_CLONE_EPOCHS = 10


# ---------------------------------------------------------------------------------------------
# The options: the run's, then every field of the algorithm's config (cli.options)
# ---------------------------------------------------------------------------------------------


def config_class(name: str) -> type:
    """The config class that ``igrl train NAME`` trains with (imports its algorithm's module)."""
    import importlib

    trainer = TRAINERS[name]
    return getattr(importlib.import_module(f"igrl_edu.algorithms.{trainer.module}"), trainer.config)


def train_options(name: str) -> tuple:
    """(the config's options, the clone's options) of ``igrl train NAME``: ``cli.options.Option`` lists."""
    trainer = TRAINERS[name]
    rename = {f"{trainer.network}.device": "device"}
    if trainer.network != "network":
        rename[trainer.network] = "network"  # --network.* for every algorithm
    options = config_options(config_class(name), flatten=trainer.flatten, skip=trainer.skip, rename=rename)
    clone = []
    if trainer.clones_first:
        from igrl_edu.algorithms.imitation import ImitationConfig

        # the clone trains the RL run's own network (--network.*) with the run's --seed
        clone = config_options(ImitationConfig, prefix=("clone",), skip=("seed", "network"))
    return options, clone


def _image_note(default) -> str:
    return f"default: {default}; {IMAGE_CLONE_EPOCHS} for image observations"


def add_train_options(parser, name: str) -> None:
    """The options of ``igrl train NAME``: the run's, then its config's fields, then its clone's."""
    trainer = TRAINERS[name]
    options, clone = train_options(name)
    parser.set_defaults(config_options=options, clone_options=clone, il_dir=None, total_timesteps=None)
    run = parser.add_argument_group("the run")
    run.add_argument("--env", required=True, metavar="ENV_ID", help="a registered gymnasium id, e.g. igrl_edu/CarWorld-v0")
    run.add_argument("--env-kwargs", default="{}", metavar="JSON", help='JSON keyword arguments for gym.make, e.g. \'{"image_shape": [3, 11, 25]}\'')
    run.add_argument("--out", metavar="DIR", help=f"a new directory for policy.pt, value.pt, trainer.pt, history.json, config.json "
                                   f"(default: {DEFAULT_RUNS_DIR}/{name}-<env>-<date>-<time>, printed at the start)")
    if trainer.kind != "clone":
        steps = "--steps-per-round" if trainer.kind == "dagger" else "--steps-per-epoch"
        epochs = "--rounds" if trainer.kind == "dagger" else "--epochs"
        run.add_argument("--total-timesteps", type=int, metavar="N",
                         help=f"env steps in all, as rl-zoo and CleanRL count them: sets {epochs} to the fewest "
                              f"{'rounds' if trainer.kind == 'dagger' else 'epochs'} of {steps} steps that reach N "
                              f"({'round 0 included' if trainer.kind == 'dagger' else 'a warm-up included'}); "
                              f"instead of {epochs}")
    demos = "--demonstrations" if trainer.kind == "clone" else "--clone.demonstrations" if trainer.clones_first else None
    if demos:
        run.add_argument(demos, type=int, metavar="N", dest="demonstrations",
                         help=f"expert (state, action) pairs to clone from (default: {DEFAULT_DEMONSTRATIONS}; "
                              f"{DEFAULT_IMAGE_DEMONSTRATIONS} for image observations)")
    if trainer.clones_first:
        run.add_argument("--il-dir", metavar="DIR", help="a directory written by 'igrl train il' to start from (default: clone first, "
                                          "into OUT/clone, with the --clone.* options)")
    run.add_argument("--resume", metavar="DIR",
                     help="continue the interrupted ppo/rri/ibrl run saved in DIR (give the command that started it, "
                          "with --resume DIR in place of --out DIR)")
    run.add_argument("--tensorboard", metavar="TB",
                     help='also write the history\'s scalars as TensorBoard event files in TB, a new directory '
                          '(with --resume: the run\'s own); needs pip install ".[tensorboard]"')
    run.add_argument("--threads", type=int, metavar="N",
                     help="torch threads (default 1: for networks this small one thread is faster than several on a "
                          "shared machine; recorded in config.json, as results differ in the last digits between counts)")
    run.add_argument("--quiet", action="store_true", help="no progress bars")
    notes = {}
    if trainer.kind == "clone":
        notes["--epochs"] = _image_note(config_class(name)().epochs)
    add_options(parser, options, notes=notes)
    if clone:
        notes = {"--clone.epochs": _image_note(clone[0].owner().epochs)}
        add_options(parser, clone, title="the clone (ImitationConfig)", notes=notes,
                    description="Algorithm 1 before RL, unless --il-dir: it trains the --network.* network "
                                "with the run's --seed.")
    parser.epilog = ("A negative number after an option is read as its value (--network.init-log-std -1e-1). "
                     "Options not given keep the config's default; every value is checked by the config.")


def _experts(env_id: str, n: int = 1) -> list:
    """``n`` experts of the world ``env_id`` (``envs.experts.experts_for``), as ``expert(obs, env) -> action``."""
    from igrl_edu.envs.experts import NoExpert, experts_for

    try:
        return experts_for(env_id, n)
    except NoExpert as err:
        raise UsageError(f"cloning (il, dagger, and rri/ibrl without --il-dir) needs an expert; {err}") from None


def _is_image(observation_space) -> bool:
    return len(getattr(observation_space, "shape", None) or ()) == 3


def _configs(args, observation_space):
    """The trainer's config and, where the run clones first, Algorithm 1's; a UsageError if a value is refused."""
    trainer = TRAINERS[args.algorithm]
    values = given(args, args.config_options)
    image = _is_image(observation_space)
    try:
        config = with_values(config_class(args.algorithm)(), values)
        if trainer.kind == "dagger":  # the re-fits are seeded by the run (round i: seed + i); recorded as such
            config = with_values(config, {("imitation", "seed"): config.seed})
        if trainer.kind == "clone" and image and ("epochs",) not in values:
            config = dataclasses.replace(config, epochs=IMAGE_CLONE_EPOCHS)
        if getattr(args, "total_timesteps", None) is not None:
            config = _with_budget(args, config, values)
        clone = None
        if trainer.clones_first and not args.il_dir:
            from igrl_edu.algorithms.imitation import ImitationConfig

            clone_values = given(args, args.clone_options)
            clone = ImitationConfig(seed=config.seed, network=config.ppo.network)
            if image and ("clone", "epochs") not in clone_values:
                clone = dataclasses.replace(clone, epochs=IMAGE_CLONE_EPOCHS)
            clone = with_values(clone, {path[1:]: v for path, v in clone_values.items()})
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from err
    if trainer.clones_first and args.il_dir and (given(args, args.clone_options) or args.demonstrations is not None):
        raise UsageError("--il-dir names a clone that is already trained; the --clone.* options are for cloning first")
    return config, clone


def _with_budget(args, config, values: dict):
    """``--total-timesteps N``: the fewest epochs (rounds) of the configured length whose steps reach N."""
    n = args.total_timesteps
    if n < 1:
        raise UsageError(f"--total-timesteps must be an integer >= 1; got {n}")
    if TRAINERS[args.algorithm].kind == "dagger":
        if ("rounds",) in values:
            raise UsageError("give --rounds or --total-timesteps, not both")
        return dataclasses.replace(config, rounds=max(0, math.ceil(n / config.steps_per_round) - 1))  # round 0 counts
    rl = getattr(config, "ppo", config)
    flat = "ppo" in TRAINERS[args.algorithm].flatten
    if (("ppo", "epochs") if flat else ("epochs",)) in values:
        raise UsageError("give --epochs or --total-timesteps, not both")
    warmup = getattr(config, "value_warmup_epochs", 0)
    epochs = math.ceil(n / rl.steps_per_epoch) - warmup
    if epochs < 1:
        raise UsageError(f"--total-timesteps {n} ends within the {warmup} warm-up epochs of {rl.steps_per_epoch} "
                         "steps; give more steps, or fewer --value-warmup-epochs")
    rl = dataclasses.replace(rl, epochs=epochs)
    return dataclasses.replace(config, ppo=rl) if flat else rl


def _demonstrations(args, observation_space) -> int:
    if args.demonstrations is not None:
        if args.demonstrations < 1:
            raise UsageError(f"--{'demonstrations' if args.algorithm == 'il' else 'clone.demonstrations'} must be an "
                             f"integer >= 1; got {args.demonstrations}")
        return args.demonstrations
    return DEFAULT_IMAGE_DEMONSTRATIONS if _is_image(observation_space) else DEFAULT_DEMONSTRATIONS


def default_out(algorithm: str, env_id: str, now: Optional[float] = None) -> str:
    """``runs/<algorithm>-<env>-<date>-<time>`` (``-2``, ``-3``, ... where that exists already)."""
    env = re.sub(r"[^A-Za-z0-9._-]+", "-", env_id.rsplit("/", 1)[-1]).strip("-") or "env"
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    base = os.path.join(DEFAULT_RUNS_DIR, f"{algorithm}-{env}-{stamp}")
    path, k = base, 1
    while os.path.exists(path):
        k += 1
        path = f"{base}-{k}"
    return path


def _planned_epochs(config) -> int:
    if hasattr(config, "rounds"):  # DAgger: round 0 (the expert's own steps) and its rounds
        return config.rounds + 1
    ppo_config = getattr(config, "ppo", config)
    return ppo_config.epochs + getattr(config, "value_warmup_epochs", 0)


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _check_fits(policy, observation_space, action_space, what: str) -> None:
    """``env_adapters.check_policy_fits`` against one env's spaces, as a UsageError."""
    import types

    from igrl_edu.algorithms.env_adapters import check_policy_fits

    try:
        check_policy_fits(policy, types.SimpleNamespace(single_observation_space=observation_space,
                                                        single_action_space=action_space), what)
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from err


def _read_run_policy(run_dir: str, option: str, what: str):
    """The policy of a saved run, its config.json and its history.json, or a UsageError naming ``option``."""
    from igrl_edu.runs.files import RecordError, read_json
    from igrl_edu.runs.folder import CONFIG_FILE, HISTORY_FILE, POLICY_FILE, read_policy

    if not os.path.isdir(run_dir):
        raise UsageError(f"{option} {run_dir!r} not found; expected {what}")
    try:
        saved = read_json(os.path.join(run_dir, CONFIG_FILE), f"the config.json of {what}")
        policy = read_policy(os.path.join(run_dir, POLICY_FILE), f"the policy.pt of {what}", saved)
    except RecordError as err:
        raise UsageError(f"{option}: {err}") from err
    history = {}
    with contextlib.suppress(RecordError):
        history = read_json(os.path.join(run_dir, HISTORY_FILE), "a history")
    return policy, saved, history


def _read_il_dir(il_dir: str, observation_space, action_space):
    """The clone saved by 'igrl train il' in ``il_dir``, checked against the env, and what to record of it."""
    policy, saved, history = _read_run_policy(il_dir, "--il-dir", "a directory written by 'igrl train il'")
    _check_fits(policy, observation_space, action_space, f"the clone in --il-dir {il_dir!r}")
    if history.get("interrupted"):
        print(f"igrl train: note: --il-dir {il_dir!r} holds an interrupted clone ({len(history.get('epochs', []))} of "
              f"{saved.get('epochs')} epochs)", file=sys.stderr)
    record = {"dir": os.path.abspath(il_dir), "config": {k: v for k, v in saved.items() if k != "versions"},
              "interrupted": bool(history.get("interrupted"))}
    return policy, record


def _resume_point(args, config, env_kwargs: dict) -> dict:
    """What ``--resume DIR`` continues from; a UsageError if DIR is not an interrupted run of this command."""
    from igrl_edu.runs.configs import config_from_dict, config_to_dict
    from igrl_edu.runs.files import RecordError, read_json
    from igrl_edu.runs.folder import CONFIG_FILE, HISTORY_FILE, TRAINER_FILE, read_snapshot
    from igrl_edu.runs.records import version_note

    run_dir = args.resume
    if args.algorithm not in RESUMABLE:
        raise UsageError(f"--resume: {args.algorithm} runs cannot be resumed (only {', '.join(RESUMABLE)} save the "
                         "trainer.pt snapshot it needs); run it again")
    if args.out is not None and os.path.abspath(args.out) != os.path.abspath(run_dir):
        raise UsageError("--resume DIR continues the run in DIR itself; leave --out out")
    if not os.path.isdir(run_dir):
        raise UsageError(f"--resume {run_dir!r} not found; expected a directory written by 'igrl train'")
    try:
        saved = read_json(os.path.join(run_dir, CONFIG_FILE), "the config.json of a run written by 'igrl train'")
        history = read_json(os.path.join(run_dir, HISTORY_FILE), "the history.json of a run written by 'igrl train'")
    except RecordError as err:
        raise UsageError(f"--resume: {err}") from err
    if saved.get("cli_algorithm") != args.algorithm:
        raise UsageError(f"--resume: {run_dir!r} holds a {saved.get('cli_algorithm')!r} run, not {args.algorithm!r}")
    if (saved.get("env_id"), saved.get("env_kwargs") or {}) != (args.env, env_kwargs):
        raise UsageError(f"--resume: {run_dir!r} was trained on {saved.get('env_id')} with --env-kwargs "
                         f"{json.dumps(saved.get('env_kwargs') or {})}; this command names {args.env} with {json.dumps(env_kwargs)}")
    try:
        saved_config = config_from_dict(saved, (type(config),))
    except (ValueError, TypeError) as err:
        note = version_note(saved)
        raise UsageError(f"--resume: the config in {run_dir!r} cannot be read ({err}){'; the run was ' + note if note else ''}") from err
    if saved_config != config:
        theirs, ours = _flat(config_to_dict(saved_config)), _flat(config_to_dict(config))
        diff = "; ".join(f"{k} {theirs.get(k)!r} there, {ours[k]!r} here" for k in ours if theirs.get(k) != ours[k])
        raise UsageError(f"--resume: this command's settings differ from the run in {run_dir!r} ({diff}); "
                         f"repeat its command ({saved.get('command', 'see its config.json')}) with --resume")
    clone = saved.get("clone") or {}
    given = os.path.abspath(args.il_dir) if args.il_dir else None
    if clone.get("dir") != (given or (CLONE_DIR if args.algorithm in ("rri", "ibrl") else None)):
        raise UsageError(f"--resume: the run in {run_dir!r} used the clone in {clone.get('dir')!r}; "
                         f"this command names {args.il_dir or 'none (clone first)'}")
    if not history.get("interrupted"):
        raise UsageError(f"--resume: {run_dir!r} holds a finished run ({len(history.get('epochs', []))} epochs done); nothing to resume")
    snapshot = None
    trainer_path = os.path.join(run_dir, TRAINER_FILE)
    if history.get("stage") != "cloning" and os.path.isfile(trainer_path):
        try:
            snapshot = read_snapshot(trainer_path)
        except RecordError as err:
            raise UsageError(f"--resume: {err}") from err
        done = len(history.get("epochs", []))
        if not isinstance(snapshot, dict) or snapshot.get("epoch") != done:
            raise UsageError(f"--resume: {trainer_path!r} is a snapshot after epoch {(snapshot or {}).get('epoch')!r}, but "
                             f"the run's history.json has {done} epochs; it is not this run's trainer.pt (copied from "
                             "another run?), and the run cannot go on from it")
    il_policy = None
    if clone.get("dir") == CLONE_DIR and not clone.get("interrupted", True):  # a finished clone: train from it again
        il_policy, _, _ = _read_run_policy(os.path.join(run_dir, CLONE_DIR), "--resume",
                                           "the clone that the interrupted run saved")
    record = {k: v for k, v in saved.items() if k not in config_to_dict(config)}
    return {"snapshot": snapshot, "il_policy": il_policy, "record": record, "epochs_done": len(history.get("epochs", []))}


class _Run:
    """One ``igrl train`` in progress: where it writes, what it records, and the stage it is in."""

    def __init__(self, args, out: str, config, clone_config, record: dict, snapshot=None, il_policy=None,
                 demonstrations: int = DEFAULT_DEMONSTRATIONS):
        self.args, self.out, self.config, self.clone_config = args, out, config, clone_config
        self.demonstrations = demonstrations  # expert pairs to clone from (il, and rri/ibrl without --il-dir)
        self.record, self.snapshot, self.il_policy = record, snapshot, il_policy
        self.stage = "setting up"
        self.clone_saved = False  # rri/ibrl: this command saved a clone in OUT/clone

    def log(self, message: str) -> None:
        if not self.args.quiet:
            print(f"igrl train: {message}", file=sys.stderr)

    def clone(self, config, n: int):
        """Algorithm 1 on ``n`` expert pairs; returns (TrainResult, what to record of the demonstrations)."""
        import gymnasium as gym

        from igrl_edu.algorithms import imitation

        args = self.args
        self.stage = "collecting the expert demonstrations"
        self.log(f"collecting {n} expert demonstrations on {args.env}")
        env = gym.make(args.env, **parse_env_kwargs(args.env_kwargs))
        try:
            demos = imitation.collect_demonstrations(env, _experts(args.env)[0], n, seed=config.seed)
        finally:
            env.close()
        self.stage = "cloning"
        result = imitation.train(demos, config, quiet=args.quiet)
        return result, {"count": len(demos), "source": demos.source}

    def clone_first(self):
        """rri/ibrl without --il-dir: Algorithm 1, saved in OUT/clone as a run of its own; its policy."""
        from igrl_edu.runs.configs import config_to_dict

        result, demos = self.clone(self.clone_config, self.demonstrations)
        clone_record = {k: v for k, v in self.record.items() if k not in ("clone", "resumed")}
        with _saving():
            result.save(os.path.join(self.out, CLONE_DIR), overwrite=True,
                        record={**clone_record, "cli_algorithm": "il", "demonstrations": demos})
        self.clone_saved = True
        self.write_events(result, CLONE_DIR)
        self.record["clone"] = {"dir": CLONE_DIR, "config": config_to_dict(self.clone_config), "demonstrations": demos,
                                "epochs": len(result.history), "interrupted": result.interrupted}
        if result.interrupted:  # the whole run stops: RL on a half-trained clone is not what was asked for
            raise KeyboardInterrupt
        return result.policy

    def train(self):
        from igrl_edu.algorithms import ibrl, policy_gradient, ppo, rri

        args, config = self.args, self.config
        run = dict(env_kwargs=parse_env_kwargs(args.env_kwargs), quiet=args.quiet)
        if args.algorithm == "il":
            result, self.record["demonstrations"] = self.clone(config, self.demonstrations)
            return result
        if args.algorithm == "dagger":
            from igrl_edu.algorithms import dagger

            self.stage = "dagger"
            return dagger.train(args.env, _experts(args.env, config.num_envs), config, **run)
        if args.algorithm in ("rri", "ibrl") and self.il_policy is None:
            if "resumed" in self.record:
                self.log("the interrupted run had no finished clone: cloning again from the start (the same seed gives the same clone)")
            self.il_policy = self.clone_first()
        self.stage = "rl"
        if self.snapshot is not None:
            self.log(f"resuming {self.out} after epoch {self.snapshot['epoch']} of {_planned_epochs(config)}")
        if args.algorithm == "pg":
            return policy_gradient.train(args.env, config, **run)
        if args.algorithm == "ppo":
            return ppo.train(args.env, config, **run, resume=self.snapshot)
        trainer = rri.train if args.algorithm == "rri" else ibrl.train
        return trainer(args.env, self.il_policy, config, **run, resume=self.snapshot)

    def write_events(self, result, subdir: str = "") -> None:
        """``--tensorboard TB``: the result's history as event files in TB (the clone's in TB/clone)."""
        if self.args.tensorboard is None:
            return
        from igrl_edu.envs import CAR_WORLD_ID, FAKE_CARLA_ID
        from igrl_edu.envs.common import ACTION_NAMES
        from igrl_edu.runs.tensorboard import write_history

        names = ACTION_NAMES if self.args.env in (FAKE_CARLA_ID, CAR_WORLD_ID) else None
        log_dir = os.path.join(self.args.tensorboard, subdir)
        with _saving():
            try:
                write_history(log_dir, result.history, names)
            except OSError as err:  # the run itself is saved: say so, in one line, and go on
                print(f"igrl train: warning: cannot write the TensorBoard events in {log_dir!r} ({err.strerror}); "
                      f"the run is saved in {self.out}", file=sys.stderr)

    def save_stopped(self) -> None:
        """Stopped before the RL stage returned: the config and a history that says where (no policy yet)."""
        from igrl_edu.runs.folder import write_stopped

        with _saving():
            write_stopped(self.out, self.config, self.record, self.stage)


@contextlib.contextmanager
def _saving():
    """Save without a second Ctrl-C breaking the files in half (each is also written atomically)."""
    from igrl_edu.runs.files import signals_ignored

    with signals_ignored():
        yield


def cmd_train(args) -> int:
    from igrl_edu.runs.records import run_record

    check_env_id(args.env)
    env_kwargs = parse_env_kwargs(args.env_kwargs)
    check_seed(_typed(args, "--seed", 0))
    check_out(args.out)
    il_dir = args.il_dir
    threads = set_threads(args.threads)
    if args.tensorboard is not None:
        check_events_dir(args.tensorboard, new=args.resume is None)
    observation_space, action_space = env_spaces(args.env, env_kwargs)
    config, clone_config = _configs(args, observation_space)
    demonstrations = _demonstrations(args, observation_space) if hasattr(args, "demonstrations") else DEFAULT_DEMONSTRATIONS
    device = _typed(args, "--device", "cpu")
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise UsageError("--device cuda was asked for, but torch sees no CUDA GPU; use --device cpu")
    check_memory(args, config, clone_config, demonstrations, observation_space)
    if args.algorithm in ("il", "dagger") or clone_config is not None:
        _experts(args.env)  # cloning needs one: refused now, not after the env was made
    il_policy, il_record = _read_il_dir(il_dir, observation_space, action_space) if il_dir else (None, None)
    resume = _resume_point(args, config, env_kwargs) if args.resume else None
    if args.out is None and args.resume is None:  # every check passed: only now is a folder named and made
        args.out = default_out(args.algorithm, args.env)
        print(f"igrl train: writing the run to {args.out} (--out DIR to choose)", file=sys.stderr)
    out = args.resume or args.out
    created = False if resume else prepare_out(out)
    if resume:
        record = resume["record"]
        _note_threads(record, threads)
        record["resumed"] = record.get("resumed", []) + [{**run_record(device, args.argv), "after_epochs": resume["epochs_done"]}]
    else:
        record = {"env_id": args.env, "env_kwargs": env_kwargs, "cli_algorithm": args.algorithm, **run_record(device, args.argv)}
        if il_record:
            record["clone"] = il_record
    if resume and il_policy is None:
        il_policy = resume["il_policy"]
    job = _Run(args, out, config, clone_config, record, resume["snapshot"] if resume else None, il_policy, demonstrations)
    _log_plan(job)
    try:
        result = job.train()
    except KeyboardInterrupt:
        return _stopped_early(job, created, resuming=resume is not None)
    except (ValueError, TypeError) as err:
        remove_if_empty(out, created)
        raise UsageError(str(err)) from err
    except MemoryError:
        remove_if_empty(out, created)
        raise UsageError("ran out of memory; choose fewer steps per epoch, fewer demonstrations or smaller images") from None
    with _saving():
        result.save(out, overwrite=True, record=record)
    job.write_events(result)
    last = result.history[-1] if result.history else {}
    summary = {k: last[k] for k in ("epoch", "round", "dataset_size", "reward_per_step", "train_loss", "mean_action")
               if k in last}
    print(json.dumps({"out": out, "epochs": len(result.history), "interrupted": result.interrupted, "stage": result.stage, **summary}))
    if not result.interrupted:
        return 0
    planned = config.epochs if args.algorithm == "il" else _planned_epochs(config)
    done = f"after {len(result.history)} of {planned} epochs"
    if args.algorithm in RESUMABLE:
        how = f"to go on, repeat the command with --resume {out} in place of --out"
    else:
        how = f"{args.algorithm} runs cannot be resumed"
    print(f"igrl train: interrupted in stage {result.stage!r} {done}; saved in {out}; {how}", file=sys.stderr)
    return interrupted_status()


def _typed(args, flag: str, default=None):
    """The value typed for the config option ``flag`` (``default`` where it was not given)."""
    for opt in args.config_options:
        if opt.flag == flag:
            return getattr(args, opt.dest, default)
    return default


def _log_plan(job) -> None:
    """One line before training: what runs, for how long, where (not with --quiet)."""
    args, config = job.args, job.config
    if args.quiet:
        return
    if TRAINERS[args.algorithm].kind == "rl":
        rl = getattr(config, "ppo", config)
        epochs = _planned_epochs(config)
        plan = f"{epochs} epochs of {rl.steps_per_epoch} env steps ({epochs * rl.steps_per_epoch} in all)"
    elif TRAINERS[args.algorithm].kind == "dagger":
        plan = f"{config.rounds + 1} rounds of {config.steps_per_round} env steps (round 0 the expert's)"
    else:
        plan = f"{config.epochs} epochs over {job.demonstrations} expert pairs"
    if job.clone_config is not None and job.il_policy is None and job.snapshot is None:
        plan += f", after cloning {job.demonstrations} expert pairs for {job.clone_config.epochs} epochs"
    job.log(f"{args.algorithm} on {args.env}: {plan}; {'resuming' if job.snapshot else 'saving'} in {job.out}")


def _note_threads(record: dict, threads: int) -> None:
    """A resume under another torch thread count: said in one line (the numbers differ in the last digits)."""
    before = record.get("torch_threads")
    if before is not None and before != threads:
        print(f"igrl train: note: the run was trained with {before} torch thread(s) and goes on with {threads}; "
              f"its numbers will differ in the last digits from an uninterrupted run (--threads {before} to match)",
              file=sys.stderr)


def check_memory(args, config, clone_config, demonstrations: int, observation_space) -> None:
    """Refuse, before anything is made, a run whose data alone would not fit in this machine's memory."""
    import numpy as np

    per_obs = 4 * int(np.prod(observation_space.shape or (1,), dtype=np.float64))  # float32 observations
    kind = TRAINERS[args.algorithm].kind
    if kind == "rl":
        steps, what = getattr(config, "ppo", config).steps_per_epoch, "--steps-per-epoch"
    elif kind == "dagger":
        steps, what = (config.rounds + 1) * config.steps_per_round, "--steps-per-round x (--rounds + 1)"
    else:
        steps, what = 0, ""
    cloning = demonstrations if (kind == "clone" or clone_config is not None) else 0
    # a rollout buffer holds each observation once (and the update a minibatch of them); cloning holds
    # the demonstrations, their network inputs and the training split: three copies
    for count, copies, option in ((steps, 1, what), (cloning, 3, "--demonstrations" if kind == "clone" else "--clone.demonstrations")):
        need = float(count) * per_obs * copies
        have = physical_memory()
        if count and have and need > have:
            raise UsageError(f"{option} {count}: {_bytes(need)} of observations ({observation_space.shape} float32 "
                             f"each) would not fit in this machine's {_bytes(have)} of memory; choose fewer")


def physical_memory() -> Optional[float]:
    """Bytes of RAM on this machine (None where the platform does not say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE")) * float(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} PB"


def _stopped_early(job: _Run, created: bool, resuming: bool) -> int:
    """Ctrl-C before the trainer returned a result: save what exists and say, in one line, what was lost."""
    out, how = job.out, f"repeat the command with --resume {job.out} in place of --out to go on"
    if job.clone_saved:
        job.save_stopped()
        print(json.dumps({"out": out, "epochs": 0, "interrupted": True, "stage": job.stage}))
        clone = job.record["clone"]
        if job.stage == "cloning":
            what = (f"interrupted while cloning, after {clone['epochs']} of {job.clone_config.epochs} epochs; the partial "
                    f"clone is in {os.path.join(out, CLONE_DIR)} and nothing was trained from it")
        else:
            what = f"interrupted before the first RL epoch; the clone is saved in {os.path.join(out, CLONE_DIR)}"
        print(f"igrl train: {what}; {how}", file=sys.stderr)
    elif resuming:
        print(f"igrl train: interrupted while {_doing(job.stage)}, before the resumed run's first epoch; {out} is as it "
              f"was; {how}", file=sys.stderr)
    else:
        remove_if_empty(out, created)
        print(f"igrl train: interrupted while {_doing(job.stage)}; nothing was saved (no epoch had finished)", file=sys.stderr)
    return interrupted_status()


def _doing(stage: str) -> str:
    return "setting up the RL stage" if stage == "rl" else stage
