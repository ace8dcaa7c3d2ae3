"""``python -m hmpnm`` runs the command line."""

from .cli import entry

entry()
