"""Which pages the course site has, in which order, and the navigation added to its home page.

The home page is the README. The lessons and homework are the notebooks a student gets from
`igrl lessons` (igrl_edu/lessons.py defines which); nothing of instructors/ (solutions, answers,
grading notes) is published.
"""
import runpy
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# Read the definition rather than import igrl_edu: the site's venv has no torch.
_LESSONS = runpy.run_path(str(ROOT / "igrl_edu" / "lessons.py"))

HOME = "README"
_notebooks = [f"notebooks/{rel.with_suffix('').as_posix()}" for rel in _LESSONS["lesson_files"](ROOT / "notebooks")]
TOC = [
    ("Lessons", [doc for doc in _notebooks if "/homework/" not in doc]),
    ("Homework", [doc for doc in _notebooks if "/homework/" in doc]),
    # The errata sit beside the lessons, which link to them; the report is the committed from-pixels run,
    # the notes beside it the studies the README links to (guided methods, DAgger's labels).
    ("Reference", ["notebooks/errata", "docs/pixels/report", "docs/guided_notes", "docs/dagger_notes"]),
]


def add_navigation(app, docname, source):
    """Sphinx ``source-read`` hook: give the home page the site's table of contents.

    The toctrees are hidden (the sidebar shows them) and added at build time, so the README
    reads on GitHub as it always has.
    """
    if docname != HOME:
        return
    for caption, docs in TOC:
        source[0] += f"\n\n```{{toctree}}\n:hidden:\n:caption: {caption}\n\n" + "\n".join(docs) + "\n```\n"
