"""``igrl reproduce [EXPERIMENT ...]``: the paper's experiments and the from-pixels comparison, with a report."""
from __future__ import annotations

import os
import sys

from igrl_edu.cli.common import UsageError, check_events_dir, check_out, interrupted_status


def cmd_reproduce(args) -> int:
    from igrl_edu.reproduce.driver import Interrupted, reproduce
    from igrl_edu.reproduce.registry import EXPERIMENTS
    from igrl_edu.reproduce.store import ResultsExist

    from igrl_edu.reproduce.driver import MAX_SEEDS

    if not 1 <= args.seeds <= MAX_SEEDS:
        raise UsageError(f"--seeds must be an integer in [1, {MAX_SEEDS}]; got {args.seeds}")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1; got {args.workers}")
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads must be an integer >= 1; got {args.threads}")
    check_out(args.out)
    options = executor_options(args)
    if args.tensorboard is not None:
        check_events_dir(args.tensorboard, new=False)
    named = [args.experiment] if isinstance(args.experiment, str) else list(args.experiment)
    experiments = tuple(EXPERIMENTS) if "all" in named else tuple(dict.fromkeys(named))  # in the order given, once each
    try:
        reproduce(experiments, args.preset, args.seeds, args.device, args.out, args.workers, resume=args.resume,
                  force=args.force, executor=args.executor, executor_options=options, in_process=False,
                  tensorboard=args.tensorboard, argv=args.argv, threads=args.threads)
    except ResultsExist as err:
        raise UsageError(str(err)) from err
    except Interrupted as err:
        left = err.total - err.saved
        print(f"igrl reproduce: {err}; the same command runs the other {left} and writes the report", file=sys.stderr)
        return interrupted_status()
    except OSError as err:
        raise UsageError(f"--out {args.out!r} is not writable ({err.strerror}); expected a directory you can create") from err
    except ValueError as err:
        raise UsageError(str(err)) from err
    print(f"report: {os.path.join(args.out, 'report.md')}")
    return 0


def executor_options(args) -> dict:
    """``--address`` and ``--gpus-per-task``, for the executor that takes them (ray)."""
    given = [opt for opt, default in (("address", None), ("gpus_per_task", 1.0), ("connect_timeout", None))
             if getattr(args, opt) != default]
    if args.executor != "ray":
        if given:
            raise UsageError(f"--{given[0].replace('_', '-')} is for --executor ray; the local executor runs on this machine")
        return {}
    if not 0 < args.gpus_per_task <= 1:
        raise UsageError(f"--gpus-per-task must be in (0, 1] (a fraction shares a GPU between tasks); got {args.gpus_per_task:g}")
    if args.device != "cuda" and "gpus_per_task" in given:
        raise UsageError("--gpus-per-task is for --device cuda; on the CPU each task asks Ray for 1 CPU")
    if args.connect_timeout is not None and args.address is None:
        raise UsageError("--connect-timeout is for --address (the cluster to connect to); a Ray started here needs none")
    if args.connect_timeout is not None and not args.connect_timeout > 0:
        raise UsageError(f"--connect-timeout must be a number of seconds > 0; got {args.connect_timeout:g}")
    options = {"address": args.address, "gpus_per_task": args.gpus_per_task}
    if args.connect_timeout is not None:
        options["connect_timeout"] = args.connect_timeout
    return options
