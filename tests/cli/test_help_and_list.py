"""The command line's texts a new user reads first: ``redteleop list`` shortens the
descriptions at word boundaries; ``--help`` has no markup and every option of every
command has a help text."""

from __future__ import annotations

import argparse

import pytest

from redteleop import cli
from redteleop.sim import scenario as scn


def test_list_shortens_at_word_boundaries(capsys):
    assert cli.main(["list"]) == 0
    for line in capsys.readouterr().out.splitlines()[1:]:
        if not line.startswith("  "):
            continue
        name, text = line.split(maxsplit=1)
        full = " ".join(scn.load_scenario(name)["description"].split())
        shown = text.removesuffix(" ...")
        assert full.startswith(shown), (shown, full)
        assert len(full) == len(shown) or full[len(shown)] in " .;,", f"cut mid-word: {shown!r}"


def test_help_has_no_markup_and_every_option_a_help_text(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    assert "`" not in capsys.readouterr().out
    parser = cli._parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subs.choices.items():
        for action in sub._actions:
            if not isinstance(action, argparse._HelpAction):
                assert action.help, f"redteleop {name} {action.dest}: no help text"


def test_help_description_names_every_registered_command(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    description = " ".join(out.split("positional arguments:")[0].split("\n\n", 1)[1].split())
    subs = next(a for a in cli._parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = [name for name in subs.choices if f" {name}," not in description and f" {name}." not in description]
    assert not missing, (missing, description)
