"""``python -m flexarm``: the ``flexarm`` command (:mod:`flexarm.cli`)."""

import sys

from flexarm.cli.commands import main

if __name__ == "__main__":
    sys.exit(main())
