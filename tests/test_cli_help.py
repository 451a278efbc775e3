"""The surface both command lines share: help text shown as written, --version, choices, number lists."""

from __future__ import annotations

import re
from importlib.metadata import version

import pytest
import typer
from typer.testing import CliRunner

from datagen.cli import app as datagen_app
from datagen.core.cli_common import parse_numbers
from datagen.core.errors import ConfigError
from sesdf.cli import app as sesdf_app

APPS = {"datagen": datagen_app, "sesdf": sesdf_app}
COMMANDS = [(prog, name) for prog, app in APPS.items() for name in typer.main.get_command(app).commands]


def _help(prog: str, *args: str) -> str:
    result = CliRunner().invoke(APPS[prog], [*args, "--help"], terminal_width=100)
    assert result.exit_code == 0, result.output
    return "".join(result.output.split())  # help is wrapped (also after hyphens): compare without whitespace


@pytest.mark.parametrize("prog,command", COMMANDS)
def test_every_help_text_is_shown_as_written(prog, command):
    """Brackets in help ("[seed, i]", "[perturb]", "[render] backend") are text, not markup to drop."""
    shown = _help(prog, command)
    params = typer.main.get_command(APPS[prog]).commands[command].params
    for text in (p.help for p in params if getattr(p, "help", None)):
        assert "".join(text.split()) in shown, text


def test_the_bracketed_texts_that_markup_used_to_eat():
    assert "generator[seed,i]." in _help("datagen", "synth")
    assert "(shardsbakedwith[perturb])" in _help("sesdf", "eval")
    assert "therecipe's[render]backend" in _help("datagen", "render")


@pytest.mark.parametrize("prog", sorted(APPS))
def test_version(prog):
    result = CliRunner().invoke(APPS[prog], ["--version"])
    assert result.exit_code == 0 and result.output == f"{prog} {version('datagen')}\n"


@pytest.mark.parametrize(
    "prog,args,refusal",
    [
        ("datagen", ["bake", "d", "--recipe", "r.toml", "--out", "o", "--engine", "spark"],
         "'spark' is not one of 'local', 'dask'"),
        ("datagen", ["render", "d", "--recipe", "r.toml", "--out", "o", "--backend", "vulkan"],
         "'vulkan' is not one of 'mitsuba', 'pyrender'"),
        ("sesdf", ["train", "--shards", "s", "--out", "o", "--preset", "huge"],
         "'huge' is not one of 'tiny', 'light', 'paper'"),
        ("sesdf", ["eval", "--ckpt", "c", "--shards", "s", "--mode", "max"], "'max' is not one of 'single', 'fused'"),
        ("sesdf", ["eval", "--ckpt", "c", "--shards", "s", "--body-fit", "mixed"],
         "'mixed' is not one of 'exact', 'perturbed'"),
    ],
)  # fmt: skip
def test_choices_are_refused_before_the_command_runs(prog, args, refusal):
    result = CliRunner().invoke(APPS[prog], args)
    assert result.exit_code == 2 and refusal in result.stderr, result.output


def test_number_lists():
    assert parse_numbers(" 0, 90.5 ,180,", "--yaws") == (0.0, 90.5, 180.0)
    assert parse_numbers("0,2", "--views", int) == (0, 2)
    for text, problem in [("0,one", "--yaws must be comma-separated numbers, got '0,one'"),
                          (" , ", "--yaws lists no value"), ("0,nan", "--yaws must be finite numbers")]:  # fmt: skip
        with pytest.raises(ConfigError, match=re.escape(problem)):
            parse_numbers(text, "--yaws")
    with pytest.raises(ConfigError, match="--views must be comma-separated integers, got '1.5'"):
        parse_numbers("1.5", "--views", int)
