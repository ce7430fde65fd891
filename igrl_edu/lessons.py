"""The lessons and homework notebooks, for a student who installed the package with pip.

In a clone the notebooks live in ``notebooks/`` (lessons ``notebooks/0*.ipynb``, homework
``notebooks/homework/*.ipynb``, and ``notebooks/errata.md``, which they link to). The solutions,
answers and grading notes are not there: they are in ``instructors/``, outside the folder students
open. A wheel carries copies of the lessons, the homework and the errata, but nothing of
``instructors/``, as package data in ``igrl_edu/_lessons/`` (``setup.py`` copies them there at build
time), and the committed figures the lessons show, in ``igrl_edu/_lessons/figures/``.
``copy_lessons`` finds whichever is present and copies the notebooks and the errata into a folder
of the student's, where the lessons' links to ``errata.md`` keep working:

    >>> from igrl_edu.lessons import copy_lessons
    >>> copy_lessons("my-course")          # or, from a shell: igrl lessons my-course
    [PosixPath('my-course/01_driving_mdp.ipynb'), ..., PosixPath('my-course/errata.md')]

This module uses only the standard library: ``setup.py`` reads it while building, before any
dependency is installed.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import List, Optional, Tuple, Union

# Which notebooks a student gets, relative to ``notebooks/``.
LESSON_PATTERNS = ("0*.ipynb", "homework/*.ipynb")
# The pages beside the notebooks that they link to, relative to ``notebooks/``: copied with them.
LESSON_DOCUMENTS = ("errata.md",)
# Figures of committed runs that a lesson shows (lesson 09: the from-pixels reproduction), relative
# to ``docs/`` in a clone and to ``_lessons/figures/`` in a wheel.
LESSON_FIGURES = ("pixels/expert_labels.png", "pixels/learning_curves.png", "pixels/paths.png", "pixels/camera.png")
# Where a built wheel keeps them, relative to the ``igrl_edu`` package directory.
PACKAGED_DIR = "_lessons"
FIGURES_DIR = "figures"


class LessonsError(Exception):
    """The lessons cannot be copied (the destination is not empty, or no notebooks were found)."""


def lesson_files(root: Union[str, Path]) -> List[Path]:
    """The lesson and homework notebooks under ``root``, as paths relative to it, sorted."""
    root = Path(root)
    return sorted(p.relative_to(root) for pattern in LESSON_PATTERNS for p in root.glob(pattern) if p.is_file())


def packaged_files(repository: Union[str, Path]) -> List[Tuple[Path, str]]:
    """What a wheel carries in ``igrl_edu/_lessons/``: (file in the repository, its path there), sorted.

    The notebooks and the errata keep their paths relative to ``notebooks/``; the figures go to
    ``figures/`` under their names relative to ``docs/``.
    """
    repository = Path(repository)
    notebooks = repository / "notebooks"
    pairs = [(notebooks / rel, rel.as_posix()) for rel in lesson_files(notebooks)]
    pairs += [(notebooks / name, name) for name in LESSON_DOCUMENTS]
    pairs += [(repository / "docs" / name, f"{FIGURES_DIR}/{name}") for name in LESSON_FIGURES]
    return sorted(pairs, key=lambda pair: pair[1])


def lessons_source() -> Path:
    """The folder holding the notebooks: package data in a wheel, ``notebooks/`` in a clone."""
    package = Path(__file__).resolve().parent
    for candidate in (package / PACKAGED_DIR, package.parent / "notebooks"):
        if lesson_files(candidate):
            return candidate
    raise LessonsError(f"no lesson notebooks found in {package / PACKAGED_DIR} or {package.parent / 'notebooks'}; "
                       "expected an igrl_edu installed from a wheel or a clone of the repository")


def committed_figure(name: str) -> Path:
    """The file of a committed figure a lesson shows, e.g. ``committed_figure("pixels/camera.png")``.

    A wheel's copy (``igrl_edu/_lessons/figures/``) or, in a clone, ``docs/``. The lesson displays it
    with ``IPython.display.Image(filename=...)``.
    """
    if name not in LESSON_FIGURES:
        raise LessonsError(f"no committed figure {name!r}; expected one of {', '.join(LESSON_FIGURES)}")
    package = Path(__file__).resolve().parent
    candidates = (package / PACKAGED_DIR / FIGURES_DIR / name, package.parent / "docs" / name)
    for path in candidates:
        if path.is_file():
            return path
    raise LessonsError(f"figure {name!r} not found in {' or '.join(map(str, candidates))}; expected an igrl_edu "
                       "installed from a wheel or a clone of the repository")


def copy_lessons(dest: Union[str, Path], overwrite: bool = False, source: Optional[Union[str, Path]] = None) -> List[Path]:
    """Copy the lessons, the homework and the errata into ``dest``; return the paths written.

    ``dest`` is created if missing. A ``dest`` that exists and is not empty is refused (a student's
    edited notebooks are never overwritten by accident) unless ``overwrite=True``, which replaces
    only the files of the same name. ``source`` defaults to :func:`lessons_source`.
    """
    dest = Path(dest)
    source = Path(source) if source is not None else lessons_source()
    if dest.exists() and not dest.is_dir():
        raise LessonsError(f"{str(dest)!r} is a file; expected a new or empty directory")
    if dest.is_dir() and any(dest.iterdir()) and not overwrite:
        raise LessonsError(f"{str(dest)!r} is not empty; choose a new directory, or overwrite=True "
                           "(igrl lessons --overwrite) to replace the notebooks of the same name")
    files = lesson_files(source)
    if not files:
        raise LessonsError(f"no lesson notebooks in {source}; expected {' and '.join(LESSON_PATTERNS)} there")
    missing = [name for name in LESSON_DOCUMENTS if not (source / name).is_file()]
    if missing:
        raise LessonsError(f"{source} holds the notebooks but not {', '.join(missing)}, which they link to")
    from igrl_edu.runs.files import atomic  # here, not at the top: setup.py runs this file before igrl_edu's dependencies exist

    written = []
    for rel in files + [Path(name) for name in LESSON_DOCUMENTS]:
        target = dest / rel
        os.makedirs(target.parent, exist_ok=True)
        data = (source / rel).read_bytes()
        atomic(str(target), lambda f: f.write(data))  # a symlink at target is replaced, never written through
        written.append(target)
    return written
