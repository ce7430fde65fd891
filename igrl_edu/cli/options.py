"""Command-line options generated from a config dataclass: one option per field, its comment as help.

An algorithm's config is a frozen dataclass with a comment beside each field (``algorithms``).
``config_options`` turns each field into an option and ``config_from_args`` builds the config back
from what was typed, so that every field can be set from ``igrl train`` and the help cannot drift
from the code::

    clip_eps: float = 0.2  # epsilon in eq. (5)    ->    --clip-eps FLOAT   epsilon in eq. (5) (default: 0.2)

- A field ``some_name`` is the option ``--some-name``; a nested config's fields carry its name,
  ``--network.hidden``, unless the nested config is flattened (``flatten``: RRI's and IBRL's
  ``ppo``, so that ``igrl train rri --epochs 5`` sets the PPO run's K as it does for ppo).
- The type of the field says how a value is read: ``int``, ``float``, ``str``; ``bool`` as a
  pair ``--norm-adv`` / ``--no-norm-adv``; ``Optional[X]`` also takes ``none``; a sequence of
  ints, floats or strings takes several values (``--network.hidden 32 32``; none at all for ``()``);
  ``Union[str, float]`` takes a number or a word; ``Union[float, Sequence[float]]`` one number
  or one per component (``--std-floor 0.05`` or ``--std-floor 0.05 0.01 0.05``).
- The help is the field's comment (with the comment lines that continue it), then the default
  of the config as constructed (``IBRLConfig().ppo.epochs`` is 150, not PPOConfig's 100).
- Only the options typed reach the config: the others keep the config's own defaults, and the
  config validates the result on construction (a wrong value fails with the field's name).

This module imports nothing of the package: it reads whichever config class it is given.
"""
from __future__ import annotations

import argparse
import ast
import collections.abc
import dataclasses
import inspect
import io
import math
import textwrap
import tokenize
import typing
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

#: The value ``Optional`` fields take for None on the command line.
NONE_WORDS = ("none", "None")


@dataclass(frozen=True)
class Option:
    """One command-line option: the config field it sets and how it reads a value."""

    path: Tuple[str, ...]  # the field in the config tree: ("ppo", "network", "hidden")
    flag: str  # the option as typed: "--network.hidden"
    parse: Optional[Callable[[str], Any]]  # one word -> value (None: a bool pair)
    nargs: Optional[str]  # "*" for sequences, None for one value
    metavar: str  # INT, FLOAT, STR, "INT ..." in the help
    default: Any  # the config's value when the option is not given
    help: str  # the field's comment
    owner: type = object  # the config class the field belongs to (the options' help groups)

    @property
    def dest(self) -> str:
        return "config:" + ".".join(self.path)


# ---------------------------------------------------------------------------------------------
# The comments beside the fields
# ---------------------------------------------------------------------------------------------


def field_comments(cls: type) -> Dict[str, str]:
    """The comment beside each field of the dataclass ``cls`` in its source, and the comment-only
    lines right below it that continue it (a long comment wrapped onto the next line).

    >>> field_comments(_Example)
    {'lr': 'eta: the step size', 'hooks': 'None, or a name; wrapped onto a second line'}
    """
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):  # no source (a class made at run time): no help text
        return {}
    tree = ast.parse(source)
    body = next(node for node in tree.body if isinstance(node, ast.ClassDef)).body
    comments: Dict[int, str] = {}
    code_lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
        elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER):
            code_lines.add(tok.start[0])
    out = {}
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        parts = [comments[line] for line in range(node.lineno, node.end_lineno + 1) if line in comments]
        line = node.end_lineno + 1
        while line in comments and line not in code_lines:  # a comment-only line continues it
            parts.append(comments[line])
            line += 1
        if parts:
            out[node.target.id] = " ".join(parts)
    return out


@dataclass(frozen=True)
class _Example:
    """For the doctest of ``field_comments``."""

    lr: float = 1e-3  # eta: the step size
    hooks: Optional[str] = None  # None, or a name;
    # wrapped onto a second line


# ---------------------------------------------------------------------------------------------
# Types -> how a word is read
# ---------------------------------------------------------------------------------------------


def _float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


_float.__name__ = "float"  # argparse names the type in its message: "invalid float value: 'x'"


def _optional(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    def read(text: str):
        return None if text in NONE_WORDS else parse(text)

    read.__name__ = getattr(parse, "__name__", "value")
    return read


def _number_or_word(text: str):
    try:
        return _float(text)
    except ValueError:
        return text


_number_or_word.__name__ = "number or word"

_SCALARS = {int: (int, "INT"), float: (_float, "FLOAT"), str: (str, "STR")}


def _reader(hint) -> Optional[Tuple[Optional[Callable], Optional[str], str]]:
    """(parse, nargs, metavar) for a field's type hint; None if the command line cannot express it."""
    if hint is bool:
        return None, None, ""
    if hint in _SCALARS:
        parse, metavar = _SCALARS[hint]
        return parse, None, metavar
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Union:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1 and type(None) in args:  # Optional[X]
            inner = _reader(rest[0])
            if inner is None or inner[0] is None or inner[1] is not None:
                return None
            return _optional(inner[0]), None, f"{inner[2]}|none"
        if set(rest) <= {str, float, int} and str in rest:
            return _number_or_word, None, "NUMBER|WORD"
        sequences = [a for a in rest if typing.get_origin(a) in (tuple, list, collections.abc.Sequence)]
        if len(rest) == 2 and len(sequences) == 1 and typing.get_args(sequences[0])[:1] == (float,) and float in rest:
            return _float, "+", "FLOAT"  # Union[float, Sequence[float]]: one number, or one per component
        return None
    if origin in (tuple, list, collections.abc.Sequence):
        element = args[0] if args else None
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return None  # a fixed-length tuple: not offered
        if element in (int, float, str):
            parse, metavar = _SCALARS[element]
            return parse, "*", metavar
    return None


# ---------------------------------------------------------------------------------------------
# Config -> options
# ---------------------------------------------------------------------------------------------


def _flag(path: Sequence[str]) -> str:
    return "--" + ".".join(name.replace("_", "-") for name in path)


def config_options(cls: type, *, prefix: Tuple[str, ...] = (), flatten: Iterable[str] = (),
                   skip: Iterable[str] = (), rename: Optional[Dict[str, str]] = None,
                   default: Any = None) -> List[Option]:
    """One ``Option`` per field of the config dataclass ``cls``, nested configs' fields included.

    Args:
        prefix: the path of ``cls`` in a larger tree (its options are then ``--<prefix>.<field>``).
        flatten: names of nested configs whose fields take no prefix of their own.
        skip: dotted paths (relative to ``cls``) of fields not offered; a nested config's name skips all of it.
        rename: dotted path -> the option's name, for a field the command line names on its own
            (``{"network.device": "device"}``: ``--device``), or the name a nested config's fields
            take (``{"imitation.network": "network"}``: ``--network.hidden``).
        default: the config whose values are the defaults shown (default ``cls()``).
    """
    flatten, skip, rename = set(flatten), set(skip), dict(rename or {})
    base = cls() if default is None else default
    return list(_walk(cls, base, (), (), prefix, flatten, skip, rename))


def _walk(cls, base, path, shown, prefix, flatten, skip, rename):
    hints = typing.get_type_hints(cls)
    comments = field_comments(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        field_path = path + (f.name,)
        dotted = ".".join(field_path)
        if dotted in skip:
            continue
        hint, value = hints.get(f.name), getattr(base, f.name)
        if dataclasses.is_dataclass(hint):
            if dotted in rename:
                inner_shown = tuple(rename[dotted].split("."))
            else:
                inner_shown = shown if f.name in flatten else shown + (f.name,)
            yield from _walk(hint, value, field_path, inner_shown, prefix, flatten, skip, rename)
            continue
        reader = _reader(hint)
        if reader is None:  # e.g. a function: set it from Python, not from a shell
            continue
        parse, nargs, metavar = reader
        flag = "--" + rename[dotted] if dotted in rename else _flag(prefix + shown + (f.name,))
        yield Option(prefix + field_path, flag, parse, nargs, metavar, value, comments.get(f.name, ""), cls)


def show_default(value: Any) -> str:
    """A default as it would be typed: ``64 64 64``, ``none``, ``() (none given)``."""
    if value is None:
        return "none"
    if isinstance(value, (tuple, list)):
        return " ".join(map(str, value)) if value else "nothing (an empty list)"
    return f"{value:g}" if isinstance(value, float) else str(value)


def add_options(parser: argparse.ArgumentParser, options: Sequence[Option], title: Optional[str] = None,
                notes: Optional[Dict[str, str]] = None, description: Optional[str] = None) -> None:
    """Add ``options`` to ``parser``, one help group per config class (``title``, ``description``: one group for all).

    ``notes``: flag -> text that replaces "default: ..." in its help.
    """
    notes = notes or {}
    groups: Dict[Any, Any] = {}
    for opt in options:
        key = title or opt.owner
        if key not in groups:
            doc = (inspect.getdoc(opt.owner) or "").split("\n")[0] if title is None else description
            groups[key] = parser.add_argument_group(title or f"{opt.owner.__name__}", doc)
        group = groups[key]
        shown = notes.get(opt.flag, f"default: {show_default(opt.default)}")
        text = f"{opt.help} ({shown})" if opt.help else f"({shown})"
        text = text.replace("%", "%%")  # argparse formats help with %
        if opt.parse is None:  # a bool: --x and --no-x
            group.add_argument(opt.flag, dest=opt.dest, action=argparse.BooleanOptionalAction,
                               default=argparse.SUPPRESS, help=text)
        else:
            group.add_argument(opt.flag, dest=opt.dest, type=opt.parse, nargs=opt.nargs,
                               metavar=opt.metavar, default=argparse.SUPPRESS, help=text)


def given(args: argparse.Namespace, options: Sequence[Option]) -> Dict[Tuple[str, ...], Any]:
    """The options that were typed: config path -> value."""
    return {opt.path: getattr(args, opt.dest) for opt in options if hasattr(args, opt.dest)}


def with_values(config: Any, values: Dict[Tuple[str, ...], Any]) -> Any:
    """``config`` with the fields at these paths replaced (nested configs rebuilt, each validated again)."""
    if not values:
        return config
    here = {path[0]: value for path, value in values.items() if len(path) == 1}
    nested: Dict[str, dict] = {}
    for path, value in values.items():
        if len(path) > 1:
            nested.setdefault(path[0], {})[path[1:]] = value
    for name, inner in nested.items():
        here[name] = with_values(getattr(config, name), inner)
    return dataclasses.replace(config, **here)
