"""The options of ``igrl train ALGORITHM``: generated from the config dataclasses and their comments.

Every field of every algorithm's config (the nested network config included) must be an option
whose help is the field's comment and shows the config's default; ``igrl --help`` and
``igrl --version`` must not import torch (they are instant).
"""
import dataclasses
import re
import subprocess
import sys
import typing
from typing import Optional, Sequence, Union

import pytest

from igrl_edu.cli.common import TRAINERS
from igrl_edu.cli.options import config_options, field_comments, given, with_values
from igrl_edu.cli.train import config_class, train_options
from tests.cli_helpers import ENV, igrl


# ---------------------------------------------------------------------------------------------
# Start-up: no torch for --help and --version
# ---------------------------------------------------------------------------------------------


def imported_modules(*argv) -> set:
    """The modules ``igrl ARGV`` imports, from ``python -X importtime`` (one line per module on stderr)."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "igrl_edu.cli", *argv], capture_output=True,
                          text=True, env=ENV, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return {line.rsplit("|", 1)[1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["train", "--help"], ["reproduce", "--help"]])
def test_help_and_version_do_not_import_torch(argv):
    modules = imported_modules(*argv)
    assert "igrl_edu.cli.main" in modules  # the measurement sees our imports
    assert not {m for m in modules if m == "torch" or m.startswith("torch.")}


def test_the_help_of_one_algorithm_imports_only_its_own_module():
    code = ("import sys\nfrom igrl_edu.cli.main import main\ntry:\n    main(['train', 'ppo', '--help'])\n"
            "except SystemExit:\n    pass\nprint(sorted(m for m in sys.modules if m.startswith('igrl_edu.algorithms.')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=120)
    ours = eval(proc.stdout.strip().splitlines()[-1])
    assert "igrl_edu.algorithms.ppo" in ours and "igrl_edu.algorithms.dagger" not in ours


# ---------------------------------------------------------------------------------------------
# The generator
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Inner:
    width: int = 8  # units per layer
    sizes: Sequence[int] = (4, 4)  # widths, () for none


@dataclasses.dataclass(frozen=True)
class Outer:
    rate: float = 0.5  # a rate in (0, 1)
    kl: Optional[float] = None  # stop above this;
    # the comment goes on here
    std: Union[str, float] = "fit"  # "fit" or a number
    flag: bool = True  # on or off
    names: Sequence[str] = ()  # some names
    hook: typing.Callable = print  # not a command-line value
    inner: Inner = dataclasses.field(default_factory=Inner)  # the nested one


def test_field_comments_are_read_from_the_source_with_their_continuation_lines():
    assert field_comments(Outer) == {
        "rate": "a rate in (0, 1)", "kl": "stop above this; the comment goes on here", "std": '"fit" or a number',
        "flag": "on or off", "names": "some names", "hook": "not a command-line value", "inner": "the nested one"}


def test_one_option_per_field_named_after_it_with_the_default_of_the_instance():
    options = {o.flag: o for o in config_options(Outer, default=Outer(rate=0.25))}
    assert list(options) == ["--rate", "--kl", "--std", "--flag", "--names", "--inner.width", "--inner.sizes"]
    assert options["--rate"].default == 0.25 and options["--inner.sizes"].default == (4, 4)
    assert options["--kl"].help == "stop above this; the comment goes on here"
    assert options["--kl"].parse("none") is None and options["--kl"].parse("0.02") == 0.02
    assert options["--std"].parse("fit") == "fit" and options["--std"].parse("0.3") == 0.3
    assert options["--inner.sizes"].nargs == "*" and options["--inner.width"].path == ("inner", "width")


def test_flatten_skip_and_rename():
    flags = [o.flag for o in config_options(Outer, flatten=["inner"], skip=["rate"], rename={"inner.width": "w"})]
    assert flags == ["--kl", "--std", "--flag", "--names", "--w", "--sizes"]


def test_only_the_options_given_change_the_config_and_nested_configs_are_rebuilt():
    config = with_values(Outer(), {("inner", "sizes"): (), ("rate",): 0.1})
    assert config == Outer(rate=0.1, inner=Inner(sizes=()))


def leaf_paths(cls, prefix=()) -> set:
    hints = typing.get_type_hints(cls)
    out = set()
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out |= leaf_paths(hints[f.name], prefix + (f.name,))
        else:
            out.add(prefix + (f.name,))
    return out


@pytest.mark.parametrize("name", list(TRAINERS))
def test_every_field_of_every_config_is_an_option(name):
    options, clone = train_options(name)
    trainer = TRAINERS[name]
    skipped = {tuple(s.split(".")) for s in trainer.skip}
    assert {o.path for o in options} == leaf_paths(config_class(name)) - skipped
    assert all(o.help for o in options), [o.flag for o in options if not o.help]  # every field has its comment
    assert [o.flag for o in options].count("--seed") == 1 and [o.flag for o in options].count("--device") == 1
    assert any(o.flag == "--network.hidden" for o in options)
    if trainer.clones_first:  # the clone's fields, but its network and seed: those of the RL run
        from igrl_edu.algorithms.imitation import ImitationConfig

        assert {o.path[1:] for o in clone} == {p for p in leaf_paths(ImitationConfig) if p[0] not in ("seed", "network")}


def words(text: str) -> str:
    return re.sub(r"\s+", " ", text)


@pytest.mark.parametrize("name", list(TRAINERS))
def test_the_help_lists_every_option_with_its_comment_and_default(name):
    proc = igrl("train", name, "--help")
    assert proc.returncode == 0, proc.stderr
    shown = words(proc.stdout)
    options, clone = train_options(name)
    for opt in options + clone:
        assert opt.flag in shown
        assert words(opt.help).replace("%", "%") in shown, opt.flag
    assert "--network.hidden [INT ...] MLP hidden widths" in shown and "(default: 64 64 64)" in shown
    if name == "ibrl":  # the default of the config as constructed: IBRL's PPO runs 150 epochs
        assert re.search(r"--epochs INT K: policy updates [^)]*\) \(default: 150\)", shown)
