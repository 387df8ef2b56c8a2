"""``python -m flexarm.cli``: the ``flexarm`` command."""

from flexarm.cli.commands import console

if __name__ == "__main__":
    console()
