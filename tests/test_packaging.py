"""Packaging: what the wheel and the sdist carry, `igrl lessons`, `igrl --version`, and pins that agree.

Wheels and sdists are built with pip and setuptools from a copy of the project in a temporary
folder (no network, no build isolation: the installed setuptools builds them), so the builds
neither write into the working tree nor race when pytest-xdist runs tests side by side.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement

import igrl_edu
from igrl_edu.lessons import (LESSON_DOCUMENTS, LESSON_FIGURES, PACKAGED_DIR, LessonsError, committed_figure,
                              copy_lessons, lesson_files, lessons_source, packaged_files)

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"
LESSONS = [p.as_posix() for p in lesson_files(NOTEBOOKS)]
# What `igrl lessons DIR` writes: the notebooks and the errata they link to.
COPIED = sorted(LESSONS + list(LESSON_DOCUMENTS))
# What the wheel carries in igrl_edu/_lessons/: those, and the committed figures the lessons show.
PACKAGED = {rel: source for source, rel in packaged_files(ROOT)}
# Solutions, answers and grading notes: for instructors, never on a student's path.
INSTRUCTORS = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "instructors").rglob("*") if p.is_file()
                     and ".ipynb_checkpoints" not in p.parts)
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
# Not part of a build: venvs, build outputs, caches, results of runs.
_ANYWHERE = shutil.ignore_patterns(".git", ".venv*", "*.egg-info", "__pycache__", ".pytest_cache", ".ipynb_checkpoints")
#: Build folders and run outputs of a working tree, at its top only (``igrl_edu/runs`` is source).
_TOP_LEVEL = {"build", "dist", "results", "runs"}


def _NOT_SOURCE(directory, names):
    """What ``shutil.copytree`` leaves out of the project copy."""
    ignored = set(_ANYWHERE(directory, names))
    return ignored | (_TOP_LEVEL & set(names)) if os.path.samefile(directory, ROOT) else ignored


def _pins(name):
    """The ``name==version`` lines of a requirements file, as {lower-case name: version}."""
    pins = {}
    for line in (ROOT / name).read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            req, version = line.split("==")
            pins[req.lower().replace("_", "-")] = version
    return pins


def _run(*args, cwd, env=None):
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def project_copy(tmp_path_factory):
    dest = tmp_path_factory.mktemp("project") / "igrl_edu"
    shutil.copytree(ROOT, dest, ignore=_NOT_SOURCE)
    return dest


@pytest.fixture(scope="module")
def wheel(project_copy, tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    res = _run(sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), cwd=project_copy)
    assert res.returncode == 0, res.stderr
    (path,) = out.glob("igrl_edu-*.whl")
    return path


@pytest.fixture(scope="module")
def sdist(project_copy, tmp_path_factory):
    out = tmp_path_factory.mktemp("sdist")
    code = f"from setuptools import build_meta; print(build_meta.build_sdist({str(out)!r}))"
    res = _run(sys.executable, "-c", code, cwd=project_copy)
    assert res.returncode == 0, res.stderr
    return out / res.stdout.strip().splitlines()[-1]


def _wheel_names(path):
    with zipfile.ZipFile(path) as zf:
        return set(zf.namelist())


def test_wheel_carries_lessons_homework_errata_and_figures_but_nothing_for_instructors(wheel):
    names = _wheel_names(wheel)
    packaged = sorted(n.removeprefix(f"igrl_edu/{PACKAGED_DIR}/") for n in names if n.startswith(f"igrl_edu/{PACKAGED_DIR}/"))
    assert packaged == sorted(PACKAGED)
    assert sorted(PACKAGED) == sorted(LESSONS + list(LESSON_DOCUMENTS) + [f"figures/{f}" for f in LESSON_FIGURES])
    lessons = sorted(p.name for p in NOTEBOOKS.glob("0*.ipynb"))
    homework = sorted(p.name for p in (NOTEBOOKS / "homework").glob("*.ipynb"))
    assert len(lessons) >= 8 and len(homework) >= 3 and "errata.md" in packaged
    assert [n for n in LESSONS if "/" not in n] == lessons
    assert [n.removeprefix("homework/") for n in LESSONS if n.startswith("homework/")] == homework
    assert len(INSTRUCTORS) >= 15 and any(n.startswith("instructors/solutions/") for n in INSTRUCTORS)
    assert not [n for n in names if any(w in n for w in ("solutions", "instructors", "answers_", "grading_"))]
    assert not [n for n in names if n.startswith("tests/")]
    with zipfile.ZipFile(wheel) as zf:  # byte for byte the committed files
        for rel, source in PACKAGED.items():
            assert zf.read(f"igrl_edu/{PACKAGED_DIR}/{rel}") == source.read_bytes(), rel


def test_no_solutions_or_grading_notes_beside_the_lessons():
    """`make lab` opens notebooks/ and `igrl lessons` copies from it: nothing for instructors there."""
    assert not [p for p in NOTEBOOKS.rglob("*") if any(w in p.name for w in ("solution", "answers_", "grading_"))
                or p.name in ("solutions", "instructors")]
    for path in NOTEBOOKS.rglob("*.ipynb"):
        text = path.read_text(encoding="utf-8")
        assert "notebooks/instructors" not in text and "homework/solutions" not in text, path


def test_wheel_metadata(wheel):
    version = igrl_edu.__version__
    assert wheel.name == f"igrl_edu-{version}-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as zf:
        meta = zf.read(f"igrl_edu-{version}.dist-info/METADATA").decode()
        assert zf.read(f"igrl_edu-{version}.dist-info/licenses/LICENSE") == (ROOT / "LICENSE").read_bytes()
    assert f"\nVersion: {version}\n" in meta
    assert "\nLicense-Expression: MIT\n" in meta
    assert "\nRequires-Python: >=3.11\n" in meta
    assert "Classifier: Programming Language :: Python :: 3.11" in meta
    assert "Provides-Extra: site" in meta and "Provides-Extra: lessons" in meta
    assert "Provides-Extra: cluster" in meta and "Provides-Extra: tensorboard" in meta


def test_one_version_source():
    assert "version" not in PYPROJECT["project"] and "version" in PYPROJECT["project"]["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "igrl_edu.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", igrl_edu.__version__)


def test_sdist_carries_every_test_the_notebooks_and_the_solutions(sdist):
    """The sdist is the source: `make test` runs from it, the homework solutions (nbval) included.

    The solutions are as public as the repository; what keeps them off a student's path is that the
    wheel, `igrl lessons`, the site and the folder `make lab` opens carry none of instructors/.
    """
    with tarfile.open(sdist) as tf:
        top = sdist.name.removesuffix(".tar.gz")
        names = {n.removeprefix(top + "/") for n in tf.getnames()}
    tests = {p.relative_to(ROOT).as_posix() for p in (ROOT / "tests").rglob("*.py")}
    assert tests <= names, sorted(tests - names)
    assert {"tests/conftest.py", "tests/test_cli.py", "tests/test_packaging.py"} <= names
    notebooks = {p.relative_to(ROOT).as_posix() for p in NOTEBOOKS.rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts}
    assert notebooks <= names
    assert set(INSTRUCTORS) <= names, sorted(set(INSTRUCTORS) - names)
    assert {"LICENSE", "README.md", "setup.py", "pyproject.toml", "Makefile", "requirements.lock", "requirements-test.lock",
            "requirements-oldest.txt", "notebooks/errata.md", "environment.yml", "environment-dev.yml"} <= names
    assert {f"docs/{name}" for name in LESSON_FIGURES} <= names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]


def test_wheel_built_from_the_sdist_carries_the_lessons(sdist, tmp_path):
    with tarfile.open(sdist) as tf:
        tf.extractall(tmp_path, filter="data")
    (src,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    res = _run(sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path / "out"), cwd=src)
    assert res.returncode == 0, res.stderr
    (path,) = (tmp_path / "out").glob("*.whl")
    assert sorted(n.removeprefix(f"igrl_edu/{PACKAGED_DIR}/") for n in _wheel_names(path)
                  if n.startswith(f"igrl_edu/{PACKAGED_DIR}/")) == sorted(PACKAGED)


def test_installed_wheel_gives_a_student_the_lessons(wheel, tmp_path):
    """The wheel installed on its own (no clone beside it): `igrl lessons` and `igrl --version` work."""
    site = tmp_path / "site-packages"
    res = _run(sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target", str(site), str(wheel), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    env = {**os.environ, "PYTHONPATH": str(site)}
    res = _run(sys.executable, "-c", "import igrl_edu.lessons as m; print(m.__file__); print(m.lessons_source())", cwd=tmp_path, env=env)
    module, source = res.stdout.split()
    assert Path(module).is_relative_to(site) and Path(source) == site / "igrl_edu" / PACKAGED_DIR, res.stderr
    res = _run(sys.executable, "-m", "igrl_edu.cli", "lessons", "course", cwd=tmp_path, env=env)
    assert res.returncode == 0, res.stderr
    course = tmp_path / "course"
    assert sorted(p.relative_to(course).as_posix() for p in course.rglob("*") if p.is_file()) == COPIED
    assert (course / "errata.md").read_bytes() == (NOTEBOOKS / "errata.md").read_bytes()
    assert _broken_links(course) == []  # the lessons' links to the errata work in the student's folder
    # The figures lesson 09 shows come from the installed package (no docs/ beside it).
    res = _run(sys.executable, "-c", "from igrl_edu.lessons import LESSON_FIGURES, committed_figure as f; "
               "print('\\n'.join(str(f(n)) for n in LESSON_FIGURES))", cwd=tmp_path, env=env)
    figures = [Path(line) for line in res.stdout.split()]
    assert len(figures) == len(LESSON_FIGURES) and all(p.is_relative_to(site / "igrl_edu" / PACKAGED_DIR) for p in figures), res.stderr
    assert [p.read_bytes() for p in figures] == [(ROOT / "docs" / n).read_bytes() for n in LESSON_FIGURES]
    res = _run(sys.executable, "-m", "igrl_edu.cli", "--version", cwd=tmp_path, env=env)
    assert res.stdout.strip() == f"igrl {igrl_edu.__version__}"


def test_igrl_lessons_command(tmp_path):
    dest = tmp_path / "course"
    res = _run(sys.executable, "-m", "igrl_edu.cli", "lessons", str(dest), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert f"copied {len(LESSONS)} notebooks and the errata" in res.stdout
    assert sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file()) == COPIED
    # A student's edits are never overwritten by accident: one line, status 2, nothing touched.
    (dest / "01_driving_mdp.ipynb").write_text("my work")
    res = _run(sys.executable, "-m", "igrl_edu.cli", "lessons", str(dest), cwd=tmp_path)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("igrl lessons: error: ") and "not empty" in res.stderr
    assert (dest / "01_driving_mdp.ipynb").read_text() == "my work"
    res = _run(sys.executable, "-m", "igrl_edu.cli", "lessons", str(dest), "--overwrite", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (dest / "01_driving_mdp.ipynb").read_bytes() == (NOTEBOOKS / "01_driving_mdp.ipynb").read_bytes()


_LINK = re.compile(r"\]\(([^)\s#]+\.(?:md|ipynb|png))(?:#[^)\s]*)?\)")


def _broken_links(folder):
    """Relative links of the notebooks' markdown cells (and the errata's) to files missing in ``folder``."""
    broken = []
    for path in sorted(folder.rglob("*.ipynb")) + sorted(folder.rglob("*.md")):
        if path.suffix == ".ipynb":
            text = "\n".join("".join(c["source"]) for c in json.loads(path.read_text(encoding="utf-8"))["cells"]
                             if c["cell_type"] == "markdown")
        else:
            text = path.read_text(encoding="utf-8")
        for target in _LINK.findall(text):
            resolved = (path.parent / target).resolve()
            if "://" in target or not resolved.is_file() or not resolved.is_relative_to(folder.resolve()):
                broken.append(f"{path.relative_to(folder)} -> {target}")
    return broken


def test_lessons_link_to_the_errata_within_their_folder():
    """The links work in the folder `make lab` opens (notebooks/) and so in the copy `igrl lessons` makes."""
    assert _broken_links(NOTEBOOKS) == []
    cited = [p for p in NOTEBOOKS.rglob("*.ipynb") if "erratum" in p.read_text(encoding="utf-8")]
    linked = [p for p in cited if "errata.md)" in p.read_text(encoding="utf-8")]
    assert len(cited) >= 10 and linked == cited  # every notebook that cites an erratum links to the page
    assert not [p for p in NOTEBOOKS.rglob("*.ipynb") if "docs/errata.md" in p.read_text(encoding="utf-8")]


def test_igrl_lessons_into_a_file_is_one_line(tmp_path):
    (tmp_path / "afile").write_text("x")
    res = _run(sys.executable, "-m", "igrl_edu.cli", "lessons", str(tmp_path / "afile"), cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "is a file" in res.stderr


def test_igrl_version():
    res = _run(sys.executable, "-m", "igrl_edu.cli", "--version", cwd=ROOT)
    assert res.returncode == 0 and res.stdout.strip() == f"igrl {igrl_edu.__version__}"


def test_copy_lessons_from_a_clone(tmp_path):
    # Editable install or a clone: the notebooks are read from notebooks/ itself.
    assert lessons_source() in (NOTEBOOKS, Path(igrl_edu.__file__).parent / PACKAGED_DIR)
    written = copy_lessons(tmp_path / "a")
    assert sorted(p.relative_to(tmp_path / "a").as_posix() for p in written) == COPIED
    assert all(p.is_file() for p in written)
    with pytest.raises(LessonsError, match="not empty"):
        copy_lessons(tmp_path / "a")
    assert copy_lessons(tmp_path / "a", overwrite=True) == written
    with pytest.raises(LessonsError, match="no lesson notebooks"):
        copy_lessons(tmp_path / "b", source=tmp_path / "empty")
    # A source with the notebooks but without the errata they link to is refused, naming it.
    partial = tmp_path / "partial"
    (partial / "homework").mkdir(parents=True)
    shutil.copyfile(NOTEBOOKS / "01_driving_mdp.ipynb", partial / "01_driving_mdp.ipynb")
    with pytest.raises(LessonsError, match="not errata.md"):
        copy_lessons(tmp_path / "c", source=partial)
    assert committed_figure(LESSON_FIGURES[0]) == ROOT / "docs" / LESSON_FIGURES[0]


# --- pins and floors ---------------------------------------------------------------------------

def test_lock_pins_satisfy_the_declared_ranges():
    pins = _pins("requirements.lock")
    for dep in PYPROJECT["project"]["dependencies"] + PYPROJECT["project"]["optional-dependencies"]["lessons"]:
        req = Requirement(dep)
        assert req.specifier.contains(pins[req.name.lower()]), (dep, pins[req.name.lower()])
    assert pins["torch"] == "2.13.0"


def _extra(name):
    """The requirements of an extra, with ``igrl_edu[other]`` replaced by the other extra's."""
    reqs = []
    for dep in PYPROJECT["project"]["optional-dependencies"][name]:
        req = Requirement(dep)
        reqs += [r for other in sorted(req.extras) for r in _extra(other)] if req.name == "igrl_edu" else [req]
    return reqs


def test_test_tools_are_pinned_apart_from_runtime():
    runtime, test = _pins("requirements.lock"), _pins("requirements-test.lock")
    assert {"pytest", "nbval", "pytest-xdist", "coverage"} <= set(test)
    assert not set(runtime) & set(test)
    for req in _extra("test"):
        assert req.specifier.contains(test[req.name.lower()]), req
    assert "CPU" in (ROOT / "requirements.lock").read_text().split("\n\n")[0]  # the lock says what it is


def test_the_optional_extras_are_tested_and_stay_optional():
    """Ray and TensorBoard: extras of their own, pinned where the tests install them, never imported by the core."""
    test = _pins("requirements-test.lock")
    assert [r.name for r in _extra("cluster")] == ["ray"] and [r.name for r in _extra("tensorboard")] == ["tensorboard"]
    assert {r.name for r in _extra("cluster") + _extra("tensorboard")} <= {r.name for r in _extra("test")}
    for req in _extra("cluster") + _extra("tensorboard"):
        assert req.specifier.contains(test[req.name]), (str(req), test[req.name])
    core = {Requirement(d).name for d in PYPROJECT["project"]["dependencies"] + PYPROJECT["project"]["optional-dependencies"]["lessons"]}
    assert not core & {"ray", "tensorboard"}
    code = ("import sys, igrl_edu, igrl_edu.cli.main, igrl_edu.cli.train, igrl_edu.reproduce.driver, "
            "igrl_edu.reproduce.executors.ray, igrl_edu.runs.tensorboard; igrl_edu.cli.main._parser(); "
            "print(sorted(m for m in ('ray', 'tensorboard', 'torch.utils.tensorboard') if m in sys.modules))")
    res = _run(sys.executable, "-c", code, cwd=ROOT)
    assert res.returncode == 0 and res.stdout.strip() == "[]", res.stderr


def test_oldest_requirements_are_the_declared_floors():
    oldest = _pins("requirements-oldest.txt")
    floors = {}
    for dep in PYPROJECT["project"]["dependencies"]:
        req = Requirement(dep)
        (floor,) = [s.version for s in req.specifier if s.operator == ">="]
        floors[req.name.lower()] = floor
    assert set(oldest) == set(floors)
    for name, floor in floors.items():
        # "torch>=2.9" is tested as torch==2.9.0: the lowest release the range admits
        assert oldest[name].split(".")[:len(floor.split("."))] == floor.split(".") and set(oldest[name][len(floor):]) <= {".", "0"}, (name, floor, oldest[name])


def test_supported_pythons_agree():
    assert PYPROJECT["project"]["requires-python"] == ">=3.11"
    ci_python = re.search(r"command -v (python3\.\d+)", (ROOT / "Makefile").read_text()).group(1)
    assert ci_python == "python3.11"
    for name in ("environment.yml", "environment-dev.yml"):
        assert "  - python=3.11\n" in (ROOT / name).read_text(), name


def _pip_lines(name):
    text = (ROOT / name).read_text()
    return [line.strip().removeprefix("- ") for line in text.split("  - pip:\n")[1].splitlines() if line.strip()]


def test_student_and_developer_environments():
    """environment.yml: the library and Jupyter, pinned; environment-dev.yml adds the tests, Ray, TensorBoard."""
    student, dev = _pip_lines("environment.yml"), _pip_lines("environment-dev.yml")
    assert student == ["--extra-index-url https://download.pytorch.org/whl/cpu", "-r requirements.lock", "-e ."]
    assert dev == student[:2] + ["-r requirements-test.lock"] + student[2:]
    assert "jupyterlab" in _pins("requirements.lock") and "pytest" not in _pins("requirements.lock")
    assert {"pytest", "ray", "tensorboard"} <= set(_pins("requirements-test.lock"))
    assert "name: igrl_edu\n" in (ROOT / "environment.yml").read_text()
    assert "name: igrl_edu-dev\n" in (ROOT / "environment-dev.yml").read_text()


def test_cluster_extra_declares_the_tested_ray_series():
    """`[cluster]` admits the Ray series the tests run, not the next one (pip would take 2.61.0)."""
    (ray,) = _extra("cluster")
    tested = _pins("requirements-test.lock")["ray"]
    assert ray.specifier.contains(tested) and tested == "2.60.0"
    major, minor = (int(x) for x in tested.split(".")[:2])
    assert not ray.specifier.contains(f"{major}.{minor + 1}.0") and not ray.specifier.contains(f"{major}.{minor - 1}.0")


def test_site_tools_are_pinned_apart_from_the_core():
    site, runtime = _pins("requirements-site.lock"), _pins("requirements.lock")
    for dep in PYPROJECT["project"]["optional-dependencies"]["site"]:
        req = Requirement(dep)
        assert req.specifier.contains(site[req.name.lower()]), dep
    assert not {"sphinx", "myst-nb", "sphinx-book-theme", "playwright"} & set(runtime)
    assert "torch" not in site


def test_site_check_finds_broken_internal_links(tmp_path):
    """The link part of docs/site/check_site.py (the browser part runs in `make site-check`)."""
    sys.path.insert(0, str(ROOT / "docs" / "site"))
    try:
        import check_site
    finally:
        sys.path.pop(0)
    (tmp_path / "sub").mkdir()
    (tmp_path / "a.html").write_text('<h1 id="top">A</h1><a href="sub/b.html#part">ok</a><a href="#top">ok</a>'
                                     '<a href="https://example.org/x">other site</a><a href="missing.html">bad</a>'
                                     '<a href="sub/b.html#nowhere">bad</a><a href="../../etc/passwd">bad</a>')
    (tmp_path / "sub" / "b.html").write_text('<section id="part"><a href="../a.html">ok</a></section>')
    assert check_site.broken_links(tmp_path, tmp_path / "a.html") == [
        "missing.html (no such file)", "sub/b.html#nowhere (no id 'nowhere' there)", "../../etc/passwd (outside the site)"]
    assert check_site.broken_links(tmp_path, tmp_path / "sub" / "b.html") == []


def test_setup_py_reads_the_lessons_module_without_the_package_installed():
    """setup.py runs igrl_edu/lessons.py in a build environment that has neither igrl_edu nor its
    dependencies: the module must run with the standard library alone (no site-packages, -S -I)."""
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "igrl_edu", "lessons.py")
    proc = subprocess.run([sys.executable, "-S", "-I", "-c", f"import runpy; print(runpy.run_path({path!r})['PACKAGED_DIR'])"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "_lessons"
