"""The library's answer is off limits while a student's function is checked or trained.

A checker compares the student's function with the library's (``core.gae_advantages``,
``ppo.update``, ...). A function that gets that answer from the library by another road would
pass every case and teach nothing. What counts as the answer is named per exercise, in a
``Forbidden``: the reference itself; the library functions that compute the same thing another
way (``core.gae_advantages`` with V = 0 and lambda = 1 is the reward-to-go, and
``core.discounted_returns`` of the TD residuals with gamma * lambda is GAE); and always the
checkers' own code (their wrong answers are the reference with one switch turned, so a wrong
answer with the switch turned back is the reference).

The guard works on code objects, not on names, in two places:

1. **Before running** (``Forbidden.find``): the function passed and everything it reaches (the
   globals its code loads, its closure, its defaults, ``functools.partial`` arguments, bound
   methods, ``__wrapped__``, the attributes of the student's classes and instances, containers
   of any size, ``SimpleNamespace`` objects) is compared with the forbidden functions by code:
   the very code object (a ``types.FunctionType`` copy with other globals is still the same
   code), or the same bytecode (a copy compiled from ``inspect.getsource``: equal ``co_code``,
   ``co_consts`` and ``co_names``). A student's class that subclasses a forbidden class is
   refused too.
2. **While running** (``Guard``): for the length of the student's call, a trace function
   (``sys.settrace``, and ``threading.settrace`` for threads started meanwhile) sees every Python
   frame that starts and refuses one whose code is forbidden as above, or is the checkers' code
   called from outside the checkers (except the few objects the checkers hand to the student:
   ``student_facing``). Whatever the road (a module attribute looked up at run time, a stash, an
   empty subclass whose inherited method runs, a copy made inside the function), a forbidden
   function cannot run without a frame of its code. A refusal sticks: a function that catches
   the error and carries on is refused when it returns, and so is one that switched the trace
   function off.

What the guard cannot see, and the grading notes say: an algorithm rewritten by hand from the
library's source (a copy whose text was edited, even a renamed global, has other bytecode);
work done in another process; code that switches the trace function off and back on again
inside the student's function; weights or answers smuggled in from a file. Short formulas
(``clipped_surrogate``, ``imitation_bonus``) are compared by bytecode only together with their
docstring: a student's one-liner can be the library's instruction for instruction.
"""
from __future__ import annotations

import functools
import inspect
import os
import sys
import sysconfig
import threading
import types
from typing import Callable, Dict, Iterable, Optional, Tuple

from igrl_edu.exercises.codes import code_info, fingerprint, has_docstring, nested_codes

#: The checkers' own source files: code from them may be called by the checkers only.
CHECKER_DIR = os.path.dirname(os.path.abspath(__file__))
#: The package's source files: only code from these is ever forbidden (never torch's decorators).
PACKAGE_DIR = os.path.dirname(CHECKER_DIR)
#: Code of at least this many instructions is compared without its docstring (a copy whose
#: docstring was deleted); shorter code only with it (a student's one-liner may equal the library's).
LONG_CODE = 60
#: The static search stops after this many objects (the run-time guard does not depend on it).
MAX_SEARCHED = 50_000
#: Code from these packages is not the student's: its globals are not searched.
_NOT_STUDENT_CODE = ("igrl_edu", "torch", "numpy", "gymnasium", "pymunk", "matplotlib", "builtins", "functools")


def _third_party_roots() -> tuple:
    paths = sysconfig.get_paths()
    return tuple(os.path.abspath(paths[k]) + os.sep for k in ("stdlib", "platstdlib", "purelib", "platlib") if k in paths)


_THIRD_PARTY = _third_party_roots()


def _package_code(code: types.CodeType, root: str = PACKAGE_DIR) -> bool:
    return os.path.abspath(code.co_filename).startswith(root + os.sep)


def functions_of(obj) -> Iterable[types.FunctionType]:
    """The functions an object stands for: itself (unwrapped), a class's methods, a module's own (top-level) functions."""
    if isinstance(obj, (staticmethod, classmethod)):
        yield from functions_of(obj.__func__)
    elif isinstance(obj, property):
        for f in (obj.fget, obj.fset, obj.fdel):
            if f is not None:
                yield from functions_of(f)
    elif inspect.ismethod(obj):
        yield from functions_of(obj.__func__)
    elif isinstance(obj, types.FunctionType):
        yield obj
        inner = inspect.unwrap(obj)
        if inner is not obj:
            yield inner
    elif isinstance(obj, type):
        for value in vars(obj).values():
            yield from functions_of(value)
    elif isinstance(obj, types.ModuleType):  # its own functions (its classes are data: configs, results)
        for value in list(vars(obj).values()):
            if getattr(value, "__module__", None) == obj.__name__ and isinstance(value, types.FunctionType):
                yield from functions_of(value)


# --------------------------------------------------------------------------------------------
# Objects the checkers hand to the student's code (their methods may run inside the guard)
# --------------------------------------------------------------------------------------------

_STUDENT_FACING: set = set()  # ids of code objects
_STUDENT_FACING_CODES: list = []  # keeps them alive, so that the ids stay theirs


def student_facing(obj):
    """Decorator: ``obj`` (a function or class of the checkers) is handed to the student's code,
    which may call it (``PointWorld``, ``point_expert``, the recording ``fit``, ``CountingAdam``...)."""
    for fn in functions_of(obj):
        for code in nested_codes(fn.__code__):
            _STUDENT_FACING.add(id(code))
            _STUDENT_FACING_CODES.append(code)
    return obj


@functools.lru_cache(maxsize=1)
def _checker_catalogue() -> Tuple[frozenset, frozenset]:
    """Fingerprints of the checkers' own code (compiled from their files), student-facing code left out.

    Compiled from the files rather than collected from the modules, so that every lambda and
    inner function is in it, whatever it is named and wherever it is kept.
    """
    facing = {code_info(c)[0] for c in _STUDENT_FACING_CODES}
    exact, loose = set(), set()
    for name in sorted(os.listdir(CHECKER_DIR)):
        if not name.endswith(".py"):
            continue
        path = os.path.join(CHECKER_DIR, name)
        with open(path, encoding="utf-8") as f:
            module_code = compile(f.read(), path, "exec")
        for code in nested_codes(module_code):
            if code is module_code or code.co_name.startswith("<") and code.co_name != "<lambda>":
                continue  # the module body, comprehensions' bodies: never called by a student
            fp, fp_loose, size = code_info(code)
            if fp in facing or size < LONG_CODE:
                continue
            exact.add(fp)
            loose.add(fp_loose)
    return frozenset(exact), frozenset(loose)


def checker_files() -> frozenset:
    """The ``co_filename`` of the checkers' code, as their code objects carry it."""
    return frozenset(os.path.join(CHECKER_DIR, n) for n in os.listdir(CHECKER_DIR) if n.endswith(".py")) | frozenset(
        fn.__code__.co_filename for fn in (student_facing, fingerprint))


# --------------------------------------------------------------------------------------------
# What an exercise forbids
# --------------------------------------------------------------------------------------------

#: A verdict: None (allowed), ``_CHECKER`` (the checkers' code: allowed when the checkers call it),
#: or (display name, how it matched).
_CHECKER = ("the checkers' own code", "checker")


class Forbidden:
    """The code that a student's function may not run, for one exercise.

    Args:
        objects: display name -> a library function, class (its methods) or module (its own
            functions and classes), e.g. ``{"core.gae_advantages": core.gae_advantages}``.
        checkers: also forbid the checkers' own code (default; the plug-in trainers too).
    """

    def __init__(self, objects: Dict[str, object], checkers: bool = True):
        self.objects = dict(objects)
        self.checkers = checkers
        self._by_id: Dict[int, str] = {}  # id(code) -> display name
        self._keep: list = []  # the codes (and objects) whose ids are keys
        self._exact: Dict[tuple, str] = {}
        self._loose: Dict[tuple, str] = {}
        self._classes: Dict[int, str] = {}
        self._objects: Dict[int, str] = {}
        for given, obj in self.objects.items():
            if not isinstance(obj, types.ModuleType):  # a module stands for its functions, not itself
                self._objects[id(obj)] = given
            self._keep.append(obj)
            if isinstance(obj, type):
                self._classes[id(obj)] = given
            for fn in functions_of(obj):
                # a module stands for its functions: name each by its own name
                name = f"{given}.{fn.__qualname__}" if isinstance(obj, types.ModuleType) else given
                self._objects[id(fn)] = name
                for code in nested_codes(fn.__code__):
                    if not _package_code(code):
                        continue  # a decorator's wrapper (torch.no_grad): shared with everyone's code
                    self._by_id[id(code)] = name
                    self._keep.append(code)
                    exact, loose, size = code_info(code)
                    if has_docstring(code) or size >= LONG_CODE:
                        self._exact.setdefault(exact, name)
                    if size >= LONG_CODE:
                        self._loose.setdefault(loose, name)
        self._checker_files = checker_files()
        self._checker_exact, self._checker_loose = _checker_catalogue() if checkers else (frozenset(), frozenset())

    @property
    def names(self) -> list:
        return list(self.objects)

    def verdict(self, code: types.CodeType):
        """None if ``code`` may run; ``_CHECKER`` for the checkers' code; else (name, how)."""
        name = self._by_id.get(id(code))
        if name is not None:
            return name, "the same code"
        if code.co_filename in self._checker_files:
            return None if (id(code) in _STUDENT_FACING or not self.checkers) else _CHECKER
        if _package_code(code):
            return None  # the library's own code: allowed unless named above
        filename = os.path.abspath(code.co_filename)
        if filename.startswith(_THIRD_PARTY) or code.co_filename.startswith("<frozen"):
            return None  # torch, numpy, the standard library: no copies of ours live there
        exact, loose, size = code_info(code)
        name = self._exact.get(exact)
        if name is None and size >= LONG_CODE:
            name = self._loose.get(loose)
        if name is not None:
            return name, "a copy of its code"
        if self.checkers and (exact in self._checker_exact or (size >= LONG_CODE and loose in self._checker_loose)):
            return _CHECKER[0], "a copy of its code"
        return None

    # ---------------------------------------------------------------------------- static search
    def find(self, fn) -> Optional[Tuple[str, str]]:
        """(display name, how it is reached) if ``fn`` is or statically reaches forbidden code, else None."""
        seen: set = set()
        budget = [MAX_SEARCHED]

        def link(where: str, depth: int) -> str:
            return f"{where} is" if depth == 0 or where.endswith(("you passed", "in it")) and depth <= 1 else f"{where} reaches"

        def check_code(code, where, depth) -> Optional[Tuple[str, str]]:
            verdict = self.verdict(code)
            if verdict is None:
                return None
            name, how = verdict
            if how == "checker":
                return name, f"{link(where, depth)} the checkers' code `{code.co_qualname}`"
            return name, f"{link(where, depth)} {name}" + (", a copy of its code" if how != "the same code" else "")

        def search(obj, where: str, depth: int) -> Optional[Tuple[str, str]]:
            if id(obj) in self._objects:
                return self._objects[id(obj)], f"{link(where, depth)} {self._objects[id(obj)]}"
            if id(obj) in seen or budget[0] <= 0 or depth > 12:
                return None
            seen.add(id(obj))
            budget[0] -= 1
            found = []
            if isinstance(obj, functools.partial):
                found += [(obj.func, where), *((a, where) for a in obj.args), *((v, where) for v in obj.keywords.values())]
            elif inspect.ismethod(obj):
                found += [(obj.__func__, where), (obj.__self__, where)]
            elif isinstance(obj, types.FunctionType):
                hit = check_code(obj.__code__, where, depth)
                if hit is not None:
                    return hit
                if not _is_student_code(obj):
                    return None
                wrapped = getattr(obj, "__wrapped__", None)
                if wrapped is not None:
                    found.append((wrapped, where))
                for code in nested_codes(obj.__code__):
                    for name in code.co_names:
                        if name in obj.__globals__:
                            found.append((obj.__globals__[name], f"the name `{name}` in {obj.__qualname__}"))
                for cell, name in zip(obj.__closure__ or (), obj.__code__.co_freevars):
                    try:
                        found.append((cell.cell_contents, f"the variable `{name}` that {obj.__qualname__} closes over"))
                    except ValueError:  # an empty cell
                        pass
                for value in (obj.__defaults__ or ()) + tuple((obj.__kwdefaults__ or {}).values()):
                    found.append((value, f"a default argument of {obj.__qualname__}"))
            elif isinstance(obj, type):
                for base in obj.__mro__[1:]:
                    if id(base) in self._classes:
                        return self._classes[id(base)], f"{where}: your class {obj.__qualname__} subclasses it"
                if not _is_student_code(obj):
                    return None
                found += [(v, f"{where} ({obj.__qualname__}.{k})") for k, v in vars(obj).items()
                          if not (k.startswith("__") and k.endswith("__")) or callable(v)]
            elif isinstance(obj, (staticmethod, classmethod)):
                found.append((obj.__func__, where))
            elif isinstance(obj, property):
                found += [(f, where) for f in (obj.fget, obj.fset, obj.fdel) if f is not None]
            elif isinstance(obj, dict):
                found += [(v, where) for v in list(obj.values())]
            elif isinstance(obj, (list, tuple, set, frozenset)):
                found += [(v, where) for v in list(obj)]
            elif isinstance(obj, types.SimpleNamespace):
                found += [(v, where) for v in vars(obj).values()]
            elif isinstance(obj, types.ModuleType) or not hasattr(obj, "__dict__") and not callable(obj):
                return None
            else:  # an instance: its class, and its attributes when the class is the student's
                found.append((type(obj), where))
                if _is_student_code(type(obj)):
                    try:
                        found += [(v, where) for v in list(vars(obj).values())]
                    except TypeError:
                        pass
            for value, at in found:
                hit = search(value, at, depth + 1)
                if hit is not None:
                    return hit
            return None

        return search(fn, "the function you passed", 0)


def _is_student_code(obj) -> bool:
    module = getattr(obj, "__module__", None) or ""
    return module.split(".")[0] not in _NOT_STUDENT_CODE


# --------------------------------------------------------------------------------------------
# The run-time guard
# --------------------------------------------------------------------------------------------


class Violation(Exception):
    """Raised inside the student's call when forbidden code starts; the checker turns it into its message.

    Attributes:
        kind: ``"reference"`` (forbidden library code ran), ``"copy"`` (a copy of its code ran),
            ``"checker"`` (the checkers' own code ran), ``"limit"`` (a counted frame beyond its
            limit) or ``"switched_off"`` (the trace function was gone when the function returned).
        name: the display name of what was reached (or the counter's name).
        detail: the code's qualified name, or the limit.
    """

    def __init__(self, kind: str, name: str, detail: str = ""):
        super().__init__(f"{kind}: {name} {detail}".strip())
        self.kind, self.name, self.detail = kind, name, detail


class Guard:
    """Runs a student's function with every Python frame it starts checked against a ``Forbidden``.

    Args:
        forbidden: what may not run.
        on_violation: ``Violation -> exception`` to raise (the checker's one-line message).
        counted: code object -> counter name, or (counter name, ``weight(frame) -> int``): frames
            of these codes are counted (``counts``), each by its weight (1 without one), e.g. an
            environment's ``step`` to hold a training loop to its budget (a vector env's step
            weighs its number of cars).
        limits: counter name -> the most frames allowed; one more is a violation.

    ``guard.call(fn, *args, **kwargs)`` returns what ``fn`` returns. Nesting is allowed (the
    trace function already set, a debugger's or a coverage tool's, is called as well).
    """

    def __init__(self, forbidden: Forbidden, on_violation: Callable[[Violation], Exception],
                 counted: Optional[dict] = None, limits: Optional[dict] = None):
        self.forbidden, self.on_violation = forbidden, on_violation
        self._counted = {id(code): entry if isinstance(entry, tuple) else (entry, None)
                         for code, entry in (counted or {}).items()}
        self._counted_codes = list((counted or {}).keys())
        self.limits = dict(limits or {})
        self.counts = {name: 0 for name, _ in self._counted.values()}
        self._verdicts: Dict[int, object] = {}
        self._seen_codes: list = []  # keeps every code whose id is a key of _verdicts alive

    def call(self, fn: Callable, *args, **kwargs):
        violation: list = []
        verdicts, seen, verdict_of = self._verdicts, self._seen_codes, self.forbidden.verdict
        counted, counts, limits = self._counted, self.counts, self.limits
        files = self.forbidden._checker_files
        previous, previous_threads = sys.gettrace(), threading.gettrace()

        def tracer(frame, event, arg):
            local = previous(frame, event, arg) if previous is not None else None
            if event != "call":
                return local
            code = frame.f_code
            key = id(code)
            verdict = verdicts.get(key, seen)  # `seen` stands for "not looked at yet"
            if verdict is seen:
                verdict = verdicts[key] = verdict_of(code)
                seen.append(code)
            if verdict is not None:
                if verdict is _CHECKER:
                    back = frame.f_back
                    if back is None or back.f_code.co_filename not in files:
                        violation.append(Violation("checker", _CHECKER[0], code.co_qualname))
                        raise violation[-1]
                else:
                    kind = "reference" if verdict[1] == "the same code" else "copy"
                    violation.append(Violation(kind, verdict[0], code.co_qualname))
                    raise violation[-1]
            if key in counted:
                name, weight = counted[key]
                counts[name] += 1 if weight is None else int(weight(frame))
                if name in limits and counts[name] > limits[name]:
                    violation.append(Violation("limit", name, str(limits[name])))
                    raise violation[-1]
            return local

        sys.settrace(tracer)
        threading.settrace(tracer)
        try:
            result = fn(*args, **kwargs)
        except BaseException:
            sys.settrace(previous)
            threading.settrace(previous_threads)
            if violation:  # whatever the student's code made of it
                raise self.on_violation(violation[0]) from None
            raise
        still_ours = sys.gettrace() is tracer
        sys.settrace(previous)
        threading.settrace(previous_threads)
        if violation:  # caught and swallowed by the student's code: refused all the same
            raise self.on_violation(violation[0])
        if not still_ours:
            raise self.on_violation(Violation("switched_off", "sys.settrace"))
        return result

    def wrap(self, fn: Callable) -> Callable:
        """``fn`` that runs under this guard on every call."""

        @functools.wraps(fn)
        def guarded(*args, **kwargs):
            return self.call(fn, *args, **kwargs)

        return guarded
