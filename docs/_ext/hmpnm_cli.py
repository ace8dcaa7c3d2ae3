"""Sphinx directive ``hmpnm-help``: a command's ``--help`` text, from hmpnm's own parser.

``{hmpnm-help} run`` renders ``hmpnm run --help`` as a literal block, so the
manual's command reference is the parser's and cannot drift from it.
"""

from __future__ import annotations

import argparse
import os

from docutils import nodes
from sphinx.util.docutils import SphinxDirective


def _command_parser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) and name in action.choices:
            return action.choices[name]
    raise KeyError(name)


class HmpnmHelp(SphinxDirective):
    """The ``--help`` text of ``hmpnm`` (no argument) or of one of its commands."""

    optional_arguments = 1

    def run(self) -> list[nodes.Node]:
        from hmpnm.cli.parser import build_parser

        old = os.environ.get("COLUMNS")
        os.environ["COLUMNS"] = "88"  # argparse wraps to the terminal; fix it
        try:
            parser = build_parser()
            if self.arguments:
                try:
                    parser = _command_parser(parser, self.arguments[0])
                except KeyError:
                    raise self.error(f"hmpnm has no command {self.arguments[0]!r}") from None
            text = parser.format_help()
        finally:
            if old is None:
                os.environ.pop("COLUMNS", None)
            else:
                os.environ["COLUMNS"] = old
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return [block]


def setup(app):
    app.add_directive("hmpnm-help", HmpnmHelp)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
