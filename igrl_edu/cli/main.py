"""The ``igrl`` command line: train, evaluate, reproduce, lessons.

    igrl train ALGORITHM --env ENV_ID [options]     ALGORITHM: il, dagger, pg, ppo, rri, ibrl
    igrl train {ppo,rri,ibrl} ... --resume DIR      (the same command, --resume DIR in place of --out DIR)
    igrl evaluate DIR [--episodes N] [--stochastic] [--env ENV_ID --env-kwargs JSON]
    igrl reproduce [fake-carla] [real-carla] [pixels] [all] [--preset quick|paper|lesson|tiny] [--seeds N]
                   [--device cpu|cuda] [--workers N] [--threads N] [--out DIR] [--resume | --force] [--tensorboard TB]
                   [--executor local|ray [--address ADDR] [--gpus-per-task F]]
    igrl lessons DIR [--overwrite]
    igrl --version

``igrl train ALGORITHM --help`` lists every field of the algorithm's config as an option
(``cli.options``: generated from the config dataclass and the comment beside each field).

Exit status: 0 done; 2 an error the user can fix (an unknown id, a bad value, an unusable or
existing --out, a damaged file), printed as one line that says what was expected, with no
traceback; 130 stopped by Ctrl-C (SIGINT), 143 by SIGTERM (``timeout``, a job scheduler), 129 by
SIGHUP (a closed terminal). The three signals are handled alike: what had finished is saved
first, and one line says what was saved and how to go on.

Nothing heavy is imported before a command runs: ``igrl --help`` and ``igrl --version`` read no
torch, and ``igrl train ALGORITHM`` imports only that algorithm's module to build its options.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from typing import List, Optional, Sequence

from igrl_edu.cli.common import (
    ALGORITHMS,
    EXIT_USAGE,
    TRAINERS,
    UsageError,
    interrupted_status,
    one_line_warning,
    signals_as_interrupts,
)

EXECUTORS = ("local", "ray")  # reproduce.executors.EXECUTORS, named here so that the parser imports none of them


class Parser(argparse.ArgumentParser):
    """argparse, with its errors in one line (the usage of ``igrl train ppo`` alone is a screenful)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser; the options of ``igrl train ALGORITHM`` only for the algorithm that ``argv`` names."""
    parser = Parser(
        prog="igrl", description="Imitation-guided RL for driving: train, evaluate, reproduce the paper.",
        epilog="Exit status: 0 done, 2 a usage error (one line), 130 after Ctrl-C, 143 after SIGTERM, 129 after SIGHUP "
               "(each saves what had finished first).")
    parser.add_argument("--version", action="version", version=f"igrl {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train one algorithm on a gymnasium environment",
                           description="Train one algorithm; 'igrl train ALGORITHM --help' lists its options: every "
                                       "field of its config, with the config's default.")
    algorithms = train.add_subparsers(dest="algorithm", required=True, metavar="ALGORITHM")
    named = _train_algorithm(argv)
    for name in ALGORITHMS:
        algo = algorithms.add_parser(name, help=TRAINERS[name].help, description=TRAINERS[name].help)
        if name == named:  # only the one that runs: building its options imports its module (and torch)
            from igrl_edu.cli.train import add_train_options

            add_train_options(algo, name)

    ev = sub.add_parser("evaluate", help="evaluate a trained policy directory")
    ev.add_argument("dir")
    ev.add_argument("--episodes", type=int, default=5, help="episodes to drive (default 5)")
    mode = ev.add_mutually_exclusive_group()
    mode.add_argument("--deterministic", action="store_true",
                      help="drive with the mean action mu(x) (the default, as in evaluate_policy)")
    mode.add_argument("--stochastic", action="store_true", help="sample the actions a ~ pi(.|x) instead")
    ev.add_argument("--seed", type=int, default=0, help="the first episode's reset seed (default 0)")
    ev.add_argument("--env", help="evaluate on this environment id instead of the one the run was trained on")
    ev.add_argument("--env-kwargs", help="JSON keyword arguments for gym.make (default: the run's own, for its env)")
    add_threads_option(ev)

    rep = sub.add_parser(
        "reproduce", help="reproduce the paper's Figures 2 and 3 and its Sec. 5.1 table, and its Sec. 4 plan from pixels",
        epilog="Each finished task is saved in OUT/tasks at once. After an interruption (exit 130, 143 or 129) the same "
               "command goes on: a folder that holds a run of the same settings is resumed by default, and only the "
               "missing tasks run; a task file that was edited or damaged (it no longer matches the SHA-256 saved with it) "
               "is named and its task runs again. A folder that holds another reproduction is refused unless --force; "
               "one that holds anything else is always refused. One reproduction at a time writes to a folder.")
    rep.add_argument("experiment", nargs="*", default="all", choices=("fake-carla", "real-carla", "pixels", "all"),
                     help="one or more experiments (default all): fake-carla and real-carla are the paper's Sec. 5; "
                          "pixels is its Sec. 4 plan on camera frames (BC, DAgger, PPO, RRI, IBRL)")
    rep.add_argument("--preset", default="quick", choices=("quick", "paper", "lesson", "tiny"),
                     help="quick: the paper's experiment scaled for a CPU (default); paper: the paper's settings (GPU); "
                          "lesson: quick with fewer epochs; tiny: a smoke test")
    rep.add_argument("--seeds", type=int, default=5, help="independent seeds per method, 0 .. N-1, N at most 1000 (default 5)")
    rep.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="where the networks run (default cpu)")
    rep.add_argument("--workers", type=int, help="tasks at once (default: local, one worker process per CPU core; "
                                                 "ray, as many as the cluster's resources allow)")
    add_threads_option(rep, "torch threads of each task (default 1 on the CPU: the networks are small, and the "
                            "workers already use every core; on a GPU half the cores)")
    rep.add_argument("--executor", default="local", choices=EXECUTORS,
                     help='where the tasks run: local worker processes (default), or ray, one Ray task per task '
                          '(pip install ".[cluster]"; a Ray cluster exchanges pickles: use only one you trust)')
    rep.add_argument("--address", help="ray: the cluster to run on, HOST:PORT of its head node or auto (the one 'ray start' "
                                       "started on this machine); default: a new Ray instance on this machine")
    rep.add_argument("--connect-timeout", type=float, metavar="S",
                     help="ray with --address: seconds to wait for the cluster to join (default 60); nothing listening "
                          "there fails at once, a port that does not answer as Ray's GCS does within 10 s")
    rep.add_argument("--gpus-per-task", type=float, default=1.0, metavar="F",
                     help="ray with --device cuda: GPUs each task asks for, in (0, 1]; 0.5 runs two tasks to a GPU (default 1)")
    rep.add_argument("--tensorboard", metavar="TB",
                     help='also write each task\'s history as TensorBoard event files in TB/<experiment>/<method>/seed<k> '
                          '(needs pip install ".[tensorboard]")')
    rep.add_argument("--out", default="results", help="the results folder (default results)")
    again = rep.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="insist on going on with the run in --out (the default whenever --out holds a run of the same settings)")
    again.add_argument("--force", action="store_true",
                       help="replace another reproduction in --out (only the files its run.json lists are removed)")

    les = sub.add_parser("lessons", help="copy the lesson and homework notebooks into a new directory")
    les.add_argument("dir", help="a new or empty directory")
    les.add_argument("--overwrite", action="store_true", help="replace notebooks of the same name in a non-empty DIR")
    return parser


def add_threads_option(parser, text: str = "torch threads (default 1: the networks are small, and one thread is "
                                           "faster than several on a shared machine)") -> None:
    parser.add_argument("--threads", type=int, metavar="N", help=text)


def _train_algorithm(argv: Sequence[str]) -> Optional[str]:
    """The algorithm ``igrl train ALGORITHM ...`` names in ``argv``, if it is one."""
    words = [w for w in argv if not w.startswith("-")]
    if len(words) >= 2 and words[0] == "train" and words[1] in ALGORITHMS:
        return words[1]
    return None


def negative_values(argv: Sequence[str]) -> List[str]:
    """``--lr -1e-3`` as ``--lr=-1e-3``: argparse takes a word that starts with "-" for an option,
    so a negative number in scientific notation after an option would not be read as its value."""
    out, i = [], 0
    while i < len(argv):
        word = argv[i]
        if word.startswith("--") and "=" not in word and i + 1 < len(argv) and _negative_number(argv[i + 1]):
            out.append(f"{word}={argv[i + 1]}")
            i += 2
        else:
            out.append(word)
            i += 1
    return out


def _negative_number(word: str) -> bool:
    if not word.startswith("-"):
        return False
    try:
        float(word)
    except ValueError:
        return False
    return True


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("igrl_edu")
    except PackageNotFoundError:  # run from a source tree that was never installed
        import igrl_edu

        return igrl_edu.__version__


def cmd_train(args) -> int:
    """``igrl train``: see ``cli.train`` (stages, saving what finished, --resume)."""
    from igrl_edu.cli import train

    return train.cmd_train(args)


def cmd_evaluate(args) -> int:
    """``igrl evaluate``: see ``cli.evaluate``."""
    from igrl_edu.cli import evaluate

    return evaluate.cmd_evaluate(args)


def cmd_reproduce(args) -> int:
    """``igrl reproduce``: see ``cli.reproduce``."""
    from igrl_edu.cli import reproduce

    return reproduce.cmd_reproduce(args)


def cmd_lessons(args) -> int:
    """``igrl lessons``: see ``cli.lessons``."""
    from igrl_edu.cli import lessons

    return lessons.cmd_lessons(args)


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"train": cmd_train, "evaluate": cmd_evaluate, "reproduce": cmd_reproduce, "lessons": cmd_lessons}
    command = next((w for w in argv if w in commands), "igrl")
    with signals_as_interrupts(), warnings.catch_warnings():
        warnings.showwarning = one_line_warning
        warnings.filterwarnings("ignore", message="training interrupted")  # the command says it in its own line
        try:
            args, unknown = _parser(argv).parse_known_args(negative_values(argv))
            if unknown:
                where = " ".join(["igrl", args.command] + ([args.algorithm] if args.command == "train" else []))
                raise UsageError(f"unrecognized arguments: {' '.join(unknown)} (see {where} --help)")
            args.argv = argv
            return commands[args.command](args)
        except UsageError as err:
            print(f"igrl {command}: error: {err}", file=sys.stderr)
            return EXIT_USAGE
        except KeyboardInterrupt:
            print(f"igrl {command}: interrupted before anything was saved", file=sys.stderr)
            return interrupted_status()
