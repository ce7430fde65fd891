"""The lesson-assertion mutations (tools/break_library.py) still name code that exists, once."""
import importlib.util
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
spec = importlib.util.spec_from_file_location("break_library", os.path.join(ROOT, "tools", "break_library.py"))
break_library = importlib.util.module_from_spec(spec)
sys.modules["break_library"] = break_library  # dataclasses look their module up
spec.loader.exec_module(break_library)


@pytest.mark.parametrize("name", sorted(break_library.MUTATIONS))
def test_every_mutation_snippet_occurs_once(name):
    mutation = break_library.MUTATIONS[name]
    olds, news = mutation.old.split("\n---\n"), mutation.new.split("\n---\n")
    files = mutation.file.split("|")  # several files: one per snippet
    files = files * len(olds) if len(files) == 1 else files
    assert len(olds) == len(news) == len(files)
    for file, old in zip(files, olds):
        text = open(os.path.join(ROOT, file)).read()
        assert text.count(old) == 1, f"{name}: {file} holds {text.count(old)} copies of {old!r}"
