"""Code objects and their fingerprints: what a copy of a function shares with the original.

A function copied with ``types.FunctionType(f.__code__, ...)`` has the very code object of ``f``;
one compiled again from its source (``inspect.getsource``, a notebook cell) has a new code object
with the same instructions. ``fingerprint`` is what they share: the instructions (jump targets as
instruction indices, locals by slot), the constants, the global and attribute names and the
arguments, without the name, the file, the line numbers and the local variables' names. The guard
(``reference``) and the check of the library against its files (``integrity``) both use it.

This module imports nothing from the package, so that a grader can load it afresh from its file.
"""
from __future__ import annotations

import dis
import inspect
import types
from typing import Dict, Iterable

def nested_codes(code: types.CodeType) -> Iterable[types.CodeType]:
    """``code`` and every code object compiled inside it (lambdas, inner functions, comprehensions)."""
    yield code
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from nested_codes(const)


def has_docstring(code: types.CodeType) -> bool:
    """A function's first constant is its docstring (or None); a comprehension's is just a constant."""
    return not code.co_name.startswith("<") and bool(code.co_consts) and isinstance(code.co_consts[0], str)


def _const_key(const):
    if isinstance(const, types.CodeType):
        return ("code", fingerprint(const))
    if isinstance(const, (tuple, frozenset)):
        return (type(const).__name__, tuple(_const_key(c) for c in const))
    return (type(const).__name__, const)


def _instructions(code: types.CodeType) -> tuple:
    """The instructions of ``code``, independent of where and how it was compiled.

    Jump targets become instruction indices, locals are named by slot, and the two ways 3.11
    compiles ``module.attr(...)`` (``LOAD_GLOBAL`` + ``LOAD_ATTR`` when the module was imported in the
    same file, ``LOAD_METHOD`` otherwise) are one: a function pasted into a notebook cell is
    compiled without the file's ``import torch``.
    """
    raw = [ins for ins in dis.get_instructions(code) if ins.opname not in ("CACHE", "EXTENDED_ARG", "NOP")]
    index = {ins.offset: i for i, ins in enumerate(raw)}
    out = []
    for ins in raw:
        op, arg = ins.opname, ins.argval
        if op == "LOAD_ATTR" and out and out[-1][0] == "LOAD_GLOBAL" and out[-1][2]:
            op = "LOAD_METHOD"  # NULL + module, then the attribute: a method-style call
        if ins.opcode in dis.hasjrel or ins.opcode in dis.hasjabs:
            arg = index.get(ins.argval, ins.argval)
        elif op in ("LOAD_CONST", "KW_NAMES", "RETURN_CONST"):
            arg = _const_key(ins.argval)
        elif ins.opcode in dis.haslocal or ins.opcode in dis.hasfree:
            arg = ins.arg  # the slot, not the name: renamed locals are the same code
        if op == "LOAD_GLOBAL":
            out.append((op, ins.argval, bool(ins.arg & 1)))
        else:
            out.append((op, arg))
    return tuple((entry[0], entry[1]) if entry[0] == "LOAD_GLOBAL" else entry for entry in out)


def fingerprint(code: types.CodeType, with_docstring: bool = True) -> tuple:
    """What a recompiled copy shares with the original: its instructions, constants, names and arguments.

    Not the name, the file, the line numbers, the local variables' names nor the way a module's
    attribute is loaded: a copy compiled from ``inspect.getsource`` text (renamed, its locals
    renamed, pasted into a cell) has the same fingerprint. ``with_docstring=False`` leaves the
    docstring out (a copy whose docstring was deleted).
    """
    doc = code.co_consts[0] if with_docstring and has_docstring(code) else None
    return (_instructions(code), doc, code.co_argcount, code.co_posonlyargcount, code.co_kwonlyargcount,
            code.co_flags & (inspect.CO_VARARGS | inspect.CO_VARKEYWORDS | inspect.CO_GENERATOR))


def code_size(code: types.CodeType) -> int:
    """Instructions in ``code`` (what ``LONG_CODE`` is measured in)."""
    return sum(1 for ins in dis.get_instructions(code) if ins.opname != "CACHE")


_INFO: Dict[int, tuple] = {}  # id(code) -> (code, fingerprint, fingerprint without docstring, size)


def code_info(code: types.CodeType) -> tuple:
    """(fingerprint, fingerprint without the docstring, size) of ``code``, computed once per code object."""
    entry = _INFO.get(id(code))
    if entry is None or entry[0] is not code:
        entry = _INFO[id(code)] = (code, fingerprint(code), fingerprint(code, with_docstring=False), code_size(code))
    return entry[1:]
