"""``igrl evaluate DIR``: drive the policy a run saved, on its own env or another, and print its scores as JSON."""
from __future__ import annotations

import contextlib
import json
import os
import sys

from igrl_edu.cli.common import UsageError, check_env_id, check_seed, parse_env_kwargs, set_threads


def cmd_evaluate(args) -> int:
    from igrl_edu.algorithms.runner import evaluate_policy
    from igrl_edu.runs.files import RecordError, read_json
    from igrl_edu.runs.folder import CLONE_DIR, CONFIG_FILE, HISTORY_FILE, POLICY_FILE, read_policy
    from igrl_edu.runs.records import version_note

    run_dir = args.dir
    if not os.path.isdir(run_dir):
        raise UsageError(f"{run_dir!r} not found; expected a directory written by 'igrl train'")
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1; got {args.episodes}")
    check_seed(args.seed)
    set_threads(args.threads)
    try:
        saved = read_json(os.path.join(run_dir, CONFIG_FILE), "the config.json that 'igrl train' writes")
    except RecordError as err:
        raise UsageError(str(err)) from err
    env_id = args.env or saved.get("env_id")
    if not isinstance(env_id, str):
        raise UsageError(f"{os.path.join(run_dir, CONFIG_FILE)!r} names no environment (env_id); pass --env ENV_ID")
    check_env_id(env_id)
    if args.env_kwargs is not None:
        env_kwargs = parse_env_kwargs(args.env_kwargs)
    else:
        env_kwargs = (saved.get("env_kwargs") or {}) if env_id == saved.get("env_id") else {}
    policy_path = os.path.join(run_dir, POLICY_FILE)
    if not os.path.isfile(policy_path):
        with contextlib.suppress(RecordError):
            history = read_json(os.path.join(run_dir, HISTORY_FILE), "a history")
            if history.get("stage") == "cloning":
                raise UsageError(f"{policy_path!r} not found: the run was interrupted while cloning, before any RL; "
                                 f"its clone is in {os.path.join(run_dir, CLONE_DIR)}")
    try:
        policy = read_policy(policy_path, saved=saved)
    except RecordError as err:
        raise UsageError(str(err)) from err
    note = version_note(saved)
    if note:
        print(f"igrl evaluate: note: {run_dir} was {note}; its policy loaded", file=sys.stderr)
    deterministic = not args.stochastic
    try:
        res = evaluate_policy(env_id, policy, episodes=args.episodes, deterministic=deterministic, seed=args.seed,
                              env_kwargs=env_kwargs)
    except (ValueError, TypeError) as err:
        trained = f"{saved.get('env_id')} with env kwargs {json.dumps(saved.get('env_kwargs') or {})}"
        raise UsageError(f"{err} (the run was trained on {trained}; evaluate it there, or pass a matching --env and --env-kwargs)") from err
    keys = ("mean_return", "std_return", "mean_reward_per_step", "mean_action", "episodes", "deterministic")
    print(json.dumps({k: res[k] for k in keys}))
    return 0
