"""``python -m flexarm.cli``: the ``flexarm`` command."""

from flexarm.cli.commands import console

console()
