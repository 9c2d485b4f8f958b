"""Every command's --help reads as plain text: no reST backticks or roles from docstrings."""

from __future__ import annotations

import argparse
import re

import pytest

MARKUP = re.compile(r"``|`[^`\s][^`]*`_?|:(mod|func|class|meth|data|attr):")


def _parsers(parser: argparse.ArgumentParser, name: str):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub, p in action.choices.items():
                yield from _parsers(p, f"{name} {sub}")


def _all():
    from memorytalker.cli import build_parser as cli
    from memorytalker_studio.main import build_parser as studio

    return list(_parsers(cli(), "memorytalker")) + list(_parsers(studio(), "memorytalker-studio"))


def test_every_help_is_plain_text():
    found = _all()
    names = [n for n, _ in found]
    assert {"memorytalker export", "memorytalker data synth", "memorytalker-studio"} <= set(names)
    for name, parser in found:
        text = parser.format_help()
        assert not MARKUP.search(text), f"{name} --help shows markup: {MARKUP.search(text).group(0)!r}"


@pytest.mark.parametrize("bad", ["``memorytalker-studio`` [AUDIO]", ":func:`x.y`", "see `export`"])
def test_the_check_sees_markup(bad):
    assert MARKUP.search(bad)
