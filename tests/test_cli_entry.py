"""The installed `pia` command: the console script of pyproject.toml resolves to the same main
as `python cli.py`, and `pia --help` lists the same sub-commands."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = "pia"


def declared_entry_point() -> metadata.EntryPoint:
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    return metadata.EntryPoint(SCRIPT, scripts[SCRIPT], "console_scripts")


def subcommands(help_text: str) -> list[str]:
    """The {a,b,...} choice list of an argparse usage line."""
    m = re.search(r"\{([a-z0-9,-]+)\}", help_text)
    assert m, help_text
    return m.group(1).split(",")


def test_declared_entry_point_resolves_to_the_cli_main():
    import pia.commands

    target = declared_entry_point().load()
    assert target is pia.commands.console_main


def test_installed_entry_point_matches_pyproject():
    """In an install made from this checkout (CI's `pip install -e .`, a fresh venv) the
    console script is registered with the target pyproject.toml declares."""
    try:
        dist = metadata.distribution("pia")
    except metadata.PackageNotFoundError:
        pytest.skip("pia is not installed (run from a checkout with PYTHONPATH)")
    # An editable install leaves pia.egg-info in the checkout, or records it in direct_url.json.
    url = json.loads(dist.read_text("direct_url.json") or "{}").get("url", "")
    here = Path(dist.locate_file("")).resolve()
    if url.rstrip("/") != ROOT.as_uri() and here != ROOT:
        pytest.skip(f"the installed pia is not this checkout's ({url or here})")
    found = [ep for ep in dist.entry_points if ep.group == "console_scripts" and ep.name == SCRIPT]
    assert found, "pia is installed from this checkout without its console script: reinstall"
    assert found[0].value == declared_entry_point().value


def test_pia_help_lists_the_same_subcommands_as_cli_py():
    run = [sys.executable, "-c", "import sys; from pia.commands import console_main; "
           "sys.argv = ['pia', '--help']; sys.exit(console_main())"]  # fmt: skip
    pia_help = subprocess.run(run, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert pia_help.returncode == 0, pia_help.stderr[-2000:]
    assert pia_help.stdout.startswith("usage: pia ")
    cli = [sys.executable, str(ROOT / "cli.py"), "--help"]
    cli_help = subprocess.run(cli, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert cli_help.returncode == 0 and cli_help.stdout.startswith("usage: cli.py ")
    names = subcommands(pia_help.stdout)
    assert names == subcommands(cli_help.stdout)
    assert {"build-buffer", "pretrain", "finetune", "run", "eval", "data", "sac"} <= set(names)


def test_installed_pia_script_runs():
    """The `pia` executable beside this Python (a venv with pia installed) prints the help."""
    exe = shutil.which(SCRIPT, path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.skip("no `pia` script beside this Python: pia is not installed here")
    out = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.startswith("usage: pia "), out.stderr[-2000:]
    assert "build-buffer" in subcommands(out.stdout)


def _parsers(parser):
    """The parser and every (nested) sub-command parser under it."""
    import argparse

    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _parsers(sub)


def test_every_subcommand_help_formats():
    """`--help` of every sub-command renders (argparse %-formats help text: a '%' in a config
    docstring once broke `run --help` and `build-buffer --help`)."""
    import argparse

    from pia.commands import register_all

    root = argparse.ArgumentParser(prog="cli.py")
    register_all(root.add_subparsers(dest="command", required=True))
    names = []
    for parser in _parsers(root):
        text = parser.format_help()
        assert text.startswith("usage: "), parser.prog
        names.append(parser.prog)
    assert {"cli.py run", "cli.py build-buffer", "cli.py experiment"} <= set(names), names
