"""The library in memory is the library on disk: what a checker's verdict rests on.

A notebook can change the library it imported: replace ``exercises.check_gae`` by a function
that prints "passed", put the student's function in ``core.gae_advantages`` so that the checker
compares it with itself, swap a function's ``__code__``, loosen a tolerance, or make
``torch.allclose`` always true. ``library_changes`` lists what it can see of that:

- every attribute of every loaded ``igrl_edu`` module is the object it was when
  ``igrl_edu.exercises`` was imported (a module loaded later: when it was first seen here);
- every function and class a module's file defines (compiled from the file on disk) is its
  attribute of that name, with the code that the file compiles to, methods included; a name
  the file imports from another ``igrl_edu`` module (the package's re-exports) is that module's
  object; a constant the file assigns a literal (a tolerance, a seed) has that value;
- the comparisons the checkers rest on still tell 0 from 1 (``torch.allclose``,
  ``torch.isclose``, ``torch.equal``, ``math.isclose``).

Every checker and every plug-in trainer calls ``require_intact`` first. A checker that a
notebook replaced never runs that code, of course: the next checker or trainer call in the same
kernel refuses, and the grading harness (``igrl_edu.exercises.grading``) runs the notebook in a
fresh kernel and then the checkers themselves, after this check. What no check inside the
student's kernel can rule out is Python itself changed under it (``builtins``, ``importlib``,
the files on disk): the grader reads a notebook that does that.
"""
from __future__ import annotations

import ast
import functools
import inspect
import math
import os
import sys
import types
from typing import Dict, List, Optional, Tuple

import torch

from igrl_edu.exercises.codes import fingerprint, nested_codes

#: At most this many changes are named in a refusal.
MAX_NAMED = 5

_SNAPSHOT: Dict[str, Dict[str, object]] = {}  # module name -> {attribute: object}
_DEFAULTS: Dict[int, tuple] = {}  # id(function) -> (function, __defaults__, __kwdefaults__)


_FINGERPRINTS: Dict[int, tuple] = {}  # id(code) -> (code, fingerprint): code objects never change


def _fingerprint(code: types.CodeType) -> tuple:
    entry = _FINGERPRINTS.get(id(code))
    if entry is None or entry[0] is not code:
        entry = _FINGERPRINTS[id(code)] = (code, fingerprint(code))
    return entry[1]


def _library_modules() -> List[Tuple[str, types.ModuleType]]:
    """The loaded ``igrl_edu`` modules with a source file, except those still being imported."""
    return [(name, module) for name, module in list(sys.modules.items())
            if module is not None and (name == "igrl_edu" or name.startswith("igrl_edu."))
            and (getattr(module, "__file__", None) or "").endswith(".py")
            and not getattr(getattr(module, "__spec__", None), "_initializing", False)]


def _record(name: str, module: types.ModuleType) -> None:
    attrs = dict(vars(module))
    _SNAPSHOT[name] = attrs
    for value in attrs.values():
        for fn in _own_functions(value, name):
            _DEFAULTS.setdefault(id(fn), (fn, fn.__defaults__, fn.__kwdefaults__))


def _own_functions(value, module_name: str):
    """The functions (methods included, decorators unwrapped) that ``module_name`` defines in ``value``."""
    if getattr(value, "__module__", None) != module_name:
        return
    if isinstance(value, type):
        for member in vars(value).values():
            for f in (member.__func__,) if isinstance(member, (staticmethod, classmethod)) else (
                    (member.fget, member.fset, member.fdel) if isinstance(member, property) else (member,)):
                if f is not None and callable(f):
                    inner = inspect.unwrap(f)
                    if isinstance(inner, types.FunctionType):
                        yield inner
    elif callable(value):
        inner = inspect.unwrap(value)
        if isinstance(inner, types.FunctionType):
            yield inner


def take_snapshot() -> None:
    """Record every loaded ``igrl_edu`` module's attributes as they are now (``igrl_edu.exercises`` does it
    when it is imported; a module loaded later is recorded when ``library_changes`` first sees it)."""
    for name, module in _library_modules():
        if name not in _SNAPSHOT:
            _record(name, module)


def _literals(node: ast.Assign) -> Dict[str, object]:
    """``NAME = literal`` and ``A, B = literal, literal`` at the top of a file: the constants it defines."""
    out = {}
    pairs = [(node.targets[0], node.value)] if len(node.targets) == 1 else []
    if pairs and isinstance(pairs[0][0], ast.Tuple) and isinstance(pairs[0][1], ast.Tuple) and \
            len(pairs[0][0].elts) == len(pairs[0][1].elts):
        pairs = list(zip(pairs[0][0].elts, pairs[0][1].elts))
    for target, value in pairs:
        if isinstance(target, ast.Name):
            try:
                out[target.id] = ast.literal_eval(value)
            except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
                pass
    return out


@functools.lru_cache(maxsize=None)
def _from_disk(path: str) -> Tuple[Dict[str, tuple], Dict[str, Tuple[str, str]], frozenset, Dict[str, object]]:
    """(qualname -> fingerprint of every function in the file, re-exports name -> (module, name), top-level
    names, the literal constants it assigns)."""
    with open(path, encoding="utf-8") as f:
        source = f.read()
    module_code = compile(source, path, "exec")
    codes = {}
    for code in nested_codes(module_code):
        if code is not module_code:
            codes.setdefault(code.co_qualname, fingerprint(code))
    imports, defined, constants = {}, set(), {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.startswith("igrl_edu"):
            for alias in node.names:
                imports[alias.asname or alias.name] = (node.module, alias.name)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(node.name)
            constants = {k: v for k, v in constants.items() if k != node.name}
        elif isinstance(node, ast.Assign):
            assigned = _literals(node)
            names = {t.id for t in ast.walk(node) if isinstance(t, ast.Name) and isinstance(t.ctx, ast.Store)}
            constants = {k: v for k, v in constants.items() if k not in names}  # the last assignment counts
            constants.update(assigned)
    return codes, imports, frozenset(defined), constants


def _same_constant(now, written) -> bool:
    if isinstance(written, (tuple, list)) and isinstance(now, (tuple, list)):
        return len(now) == len(written) and all(_same_constant(a, b) for a, b in zip(now, written))
    return type(now) is type(written) and (now == written or now != now and written != written)


def _canary() -> Optional[str]:
    zeros, ones = torch.zeros(3), torch.ones(3)
    checks = {
        "torch.allclose": torch.allclose(zeros, ones) is False and torch.allclose(ones, ones) is True,
        "torch.isclose": not bool(torch.isclose(zeros, ones).any()),
        "torch.equal": torch.equal(zeros, ones) is False,
        "math.isclose": math.isclose(0.0, 1.0) is False,
    }
    broken = [name for name, ok in checks.items() if not ok]
    return f"{', '.join(broken)} no longer tell(s) 0 from 1" if broken else None


def library_changes() -> List[str]:
    """What differs between the library in memory and the library on disk (empty: nothing seen)."""
    problems: List[str] = []
    canary = _canary()
    if canary:
        problems.append(canary)
    modules = _library_modules()
    for name, module in modules:
        if name not in _SNAPSHOT:
            _record(name, module)
            continue
        current = vars(module)
        for attr, original in _SNAPSHOT[name].items():
            if current.get(attr, _SNAPSHOT) is not original:
                problems.append(f"{name}.{attr} is not the object the library defined")
    for fn, defaults, kwdefaults in list(_DEFAULTS.values()):
        if fn.__defaults__ is not defaults or fn.__kwdefaults__ is not kwdefaults:
            problems.append(f"the default arguments of {fn.__module__}.{fn.__qualname__} were changed")
    for name, module in modules:
        path = module.__file__
        try:
            codes, imports, defined, constants = _from_disk(path)
        except (OSError, SyntaxError):
            problems.append(f"{name}: its file {os.path.basename(path)} cannot be read")
            continue
        current = vars(module)
        for attr in defined:
            value = current.get(attr)
            if value is None or getattr(value, "__module__", None) != name:
                problems.append(f"{name}.{attr} is not the function or class its file defines")
        for attr, value in constants.items():
            if attr in current and not _same_constant(current[attr], value):
                problems.append(f"{name}.{attr} is {current[attr]!r}, its file says {value!r}")
        for attr, (source, source_attr) in imports.items():
            origin = sys.modules.get(source)
            if origin is not None and hasattr(origin, source_attr) and current.get(attr) is not getattr(origin, source_attr):
                problems.append(f"{name}.{attr} is not {source}.{source_attr}")
        for value in list(current.values()):
            for fn in _own_functions(value, name):
                expected = codes.get(fn.__qualname__)
                if expected is None:
                    if fn.__code__.co_filename == path:
                        problems.append(f"{name}.{fn.__qualname__} has code its file does not define")
                elif _fingerprint(fn.__code__) != expected:
                    problems.append(f"{name}.{fn.__qualname__} does not run the code of its file")
    return list(dict.fromkeys(problems))


class LibraryChangedError(AssertionError):
    """The library in memory is not the library on disk: a check on it would prove nothing."""


def require_intact(exercise: str) -> None:
    """Raise ``LibraryChangedError`` naming what was changed, if anything."""
    problems = library_changes()
    if problems:
        named = "; ".join(problems[:MAX_NAMED]) + (f"; and {len(problems) - MAX_NAMED} more" if len(problems) > MAX_NAMED else "")
        raise LibraryChangedError(
            f"{exercise}: the library in this kernel was changed ({named}). A check against a changed library proves "
            f"nothing: restart the kernel and run the notebook without the change.")

