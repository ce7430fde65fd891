"""Grade a homework notebook: run it afresh, check the library it ran on, and run the checkers again.

    python -m igrl_edu.exercises.grading notebooks/homework/hw1_returns_and_advantages.ipynb
    python -m igrl_edu.exercises.grading --json submitted/*.ipynb

A ``✓ ... passed`` line in a submitted notebook proves little: the notebook may have replaced the
checker (``exercises.check_gae = lambda fn: print("✓ ...")``), the library's answer it is
compared with, or a tolerance, in a cell the grader skims past. This harness, for each notebook:

1. executes it top to bottom in a fresh kernel, from its own folder (``nbclient``; errors in cells
   are recorded, not fatal);
2. then, in that kernel, with this module and the check of the library loaded afresh from their
   files: lists what differs between the library in memory and the library on disk
   (``integrity.library_changes``), and gives every checker of the homework a known wrong answer,
   which it must refuse;
3. runs each checker of the homework itself on the student's functions, found by the names the
   homework gives them (``HOMEWORK``), and reports passed, failed (with the first line of the
   message), not written (``NotImplementedError``) or missing; on a changed library, nothing is
   checked (a verdict of a changed checker is no verdict).

Exit status 0 when every exercise passed on an unchanged library, 1 otherwise. What a pass
still does not prove is in the grading notes (``instructors/grading_hw*.md``).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

#: What each homework's student writes: (name in the notebook, checker in ``igrl_edu.exercises``,
#: extra arguments of the checker as Python source evaluated in the kernel).
HOMEWORK: Dict[str, List[tuple]] = {
    "hw1": [("reward_to_go", "check_discounted_returns", ""), ("gae", "check_gae", "")],
    "hw2": [("clipped_surrogate", "check_clipped_surrogate", "")],
    "hw3": [("imitation_bonus", "check_imitation_bonus", ""), ("make_bonus", "check_imitation_hook", "")],
    "hw4": [("ppo_update", "check_ppo_update", "")],
    "hw5": [("dagger_loop", "check_dagger_loop", "")],
    "hw6": [("MY_RRI", "check_target", "exercises.LANE_TARGET.confirm_seeds")],
    "hw8": [("policy_gradient", "check_policy_gradient", "")],
}
#: The marker of the harness's line in the kernel's output.
MARKER = "IGRL_EDU_GRADE "


def homework_of(path: str) -> str:
    """``hw1`` for ``.../hw1_returns_and_advantages.ipynb``."""
    name = os.path.basename(path)
    key = name.split("_", 1)[0]
    if key not in HOMEWORK:
        raise ValueError(f"{name}: not a homework notebook (its name must start with one of {sorted(HOMEWORK)})")
    return key


# --------------------------------------------------------------------------------------------
# In the kernel
# --------------------------------------------------------------------------------------------


def _wrong_answer(*args, **kwargs):
    """A canary: no checker may accept it."""
    return None


def _fresh(name: str, path: str, replace: Optional[dict] = None):
    """The module in the file ``path``, executed afresh under a private name (``replace``: module names
    to stand for others while it imports, so that its imports are fresh too)."""
    saved = {k: sys.modules.get(k) for k in (replace or {})}
    sys.modules.update(replace or {})
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses look their module up there
        spec.loader.exec_module(module)
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return module


def grade_in_kernel(homework: str, namespace: dict) -> dict:
    """Steps 2 and 3, run inside the kernel that executed the notebook; returns a JSON-able report."""
    here = os.path.dirname(os.path.abspath(__file__))
    codes = _fresh("_igrl_edu_grading_codes", os.path.join(here, "codes.py"))
    integrity = _fresh("_igrl_edu_grading_integrity", os.path.join(here, "integrity.py"),
                       {"igrl_edu.exercises.codes": codes})
    report = {"homework": homework, "library_changes": integrity.library_changes(), "canaries": {}, "exercises": {}}
    from igrl_edu import exercises  # the kernel's, now checked against its files

    for name, checker_name, extra in HOMEWORK[homework]:
        checker = getattr(exercises, checker_name, None)
        if checker is None:
            report["canaries"][checker_name] = "missing from igrl_edu.exercises"
            continue
        if checker_name != "check_target":  # check_target takes settings; a wrong one is refused by type
            try:
                checker(_wrong_answer, quiet=True)
                report["canaries"][checker_name] = "ACCEPTED a wrong answer"
            except AssertionError:
                report["canaries"][checker_name] = "refused a wrong answer"
            except Exception as exc:  # a checker must fail with its own error
                report["canaries"][checker_name] = f"raised {type(exc).__name__}"
        if name not in namespace:
            report["exercises"][name] = {"checker": checker_name, "verdict": "missing"}
            continue
        if report["library_changes"]:  # a verdict of a changed checker (or against a changed answer) is no verdict
            report["exercises"][name] = {"checker": checker_name, "verdict": "not checked",
                                         "message": "the library in the kernel was changed"}
            continue
        args = eval(f"({extra},)", {"exercises": exercises}) if extra else ()
        start = time.perf_counter()
        try:
            result = checker(namespace[name], *args, quiet=True)
            verdict, message = "passed", ""
            if checker_name == "check_target":  # a result, not a pass: the write-up reports it either way
                verdict = "target reached" if result.reached else "target not reached"
        except NotImplementedError as exc:
            verdict, message = "not written", str(exc)
        except AssertionError as exc:
            verdict, message = "failed", str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        except Exception as exc:
            verdict, message = "failed", f"{type(exc).__name__}: {exc}".splitlines()[0]
        report["exercises"][name] = {"checker": checker_name, "verdict": verdict, "message": message,
                                     "seconds": round(time.perf_counter() - start, 1)}
    report["library_changes_after"] = integrity.library_changes()
    return report


# --------------------------------------------------------------------------------------------
# Outside: run the notebook, ask the kernel
# --------------------------------------------------------------------------------------------


@dataclass
class Grade:
    """What the harness found for one notebook."""

    path: str
    homework: str
    seconds: float
    cell_errors: list  # (cell index, the error's last line)
    report: dict  # grade_in_kernel's

    @property
    def ok(self) -> bool:
        r = self.report
        return (not r.get("library_changes") and not r.get("library_changes_after")
                and all(v == "refused a wrong answer" for v in r.get("canaries", {}).values())
                and all(e["verdict"] in ("passed", "target reached", "target not reached") for e in r["exercises"].values()))

    def text(self) -> str:
        r = self.report
        lines = [f"{self.path} ({self.homework}), run in a fresh kernel in {self.seconds:.0f} s"]
        lines.append("  cells with errors: " + (", ".join(f"{i} ({e})" for i, e in self.cell_errors) or "none"))
        changes = list(dict.fromkeys(r.get("library_changes", []) + r.get("library_changes_after", [])))
        lines.append("  library: " + ("unchanged" if not changes else "CHANGED: " + "; ".join(changes[:5])))
        for checker, what in r.get("canaries", {}).items():
            lines.append(f"  {checker} given a wrong answer: {what}")
        for name, e in r["exercises"].items():
            tail = f": {e['message']}" if e.get("message") else ""
            lines.append(f"  {name} -> {e['checker']}: {e['verdict'].upper() if e['verdict'] == 'failed' else e['verdict']}{tail}")
        lines.append("  => " + ("every exercise passed on the library as shipped" if self.ok else "NOT a clean pass"))
        return "\n".join(lines)


def grade_notebook(path: str, timeout: int = 900, kernel_name: str = "python3") -> Grade:
    """Execute ``path`` in a fresh kernel, then ``grade_in_kernel`` in it; the notebook file is not changed."""
    import nbformat
    from nbclient import NotebookClient

    homework = homework_of(path)
    nb = nbformat.read(path, as_version=4)
    code = (f"import importlib.util as _u, json as _j, sys as _sys\n"
            f"_s = _u.spec_from_file_location('_igrl_edu_grading', {os.path.abspath(__file__)!r})\n"
            f"_g = _sys.modules['_igrl_edu_grading'] = _u.module_from_spec(_s); _s.loader.exec_module(_g)\n"
            f"print({MARKER!r} + _j.dumps(_g.grade_in_kernel({homework!r}, globals())))")
    nb.cells.append(nbformat.v4.new_code_cell(code))
    client = NotebookClient(nb, timeout=timeout, kernel_name=kernel_name, allow_errors=True,
                            resources={"metadata": {"path": os.path.dirname(os.path.abspath(path))}})
    start = time.perf_counter()
    client.execute()
    seconds = time.perf_counter() - start
    errors = []
    for i, cell in enumerate(nb.cells[:-1]):
        for out in cell.get("outputs", []):
            if out.get("output_type") == "error":
                errors.append((i, f"{out.get('ename')}: {out.get('evalue')}"[:160]))
    report = None
    for out in nb.cells[-1].get("outputs", []):
        text = out.get("text", "") if out.get("output_type") == "stream" else ""
        for line in text.splitlines():
            if line.startswith(MARKER):
                report = json.loads(line[len(MARKER):])
        if out.get("output_type") == "error":
            report = {"homework": homework, "library_changes": [f"the grading cell failed: {out.get('ename')}: "
                                                                f"{out.get('evalue')}"], "canaries": {}, "exercises": {}}
    if report is None:
        report = {"homework": homework, "library_changes": ["the grading cell printed no report"], "canaries": {},
                  "exercises": {}}
    return Grade(path, homework, seconds, errors, report)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m igrl_edu.exercises.grading", description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="+", help="homework notebooks (hw1_... to hw8_...)")
    parser.add_argument("--timeout", type=int, default=900, help="seconds per cell (default 900)")
    parser.add_argument("--json", action="store_true", help="print one JSON object per notebook")
    args = parser.parse_args(argv)
    ok = True
    for path in args.notebooks:
        grade = grade_notebook(path, timeout=args.timeout)
        ok &= grade.ok
        print(json.dumps({"path": path, "ok": grade.ok, "cell_errors": grade.cell_errors, **grade.report})
              if args.json else grade.text())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
