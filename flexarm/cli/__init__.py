"""The ``flexarm`` command line.

:mod:`.commands` holds the parser and the run commands, :mod:`.sweep` the sweeps and
:mod:`.urdf` URDF inspection and editing.
"""

from flexarm.cli.commands import console, main

__all__ = ["console", "main"]
