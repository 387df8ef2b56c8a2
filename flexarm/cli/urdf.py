"""The ``flexarm urdf show`` and ``flexarm urdf edit`` sub-commands (:mod:`flexarm.urdf.edit`).

:func:`register` adds both to the ``flexarm`` parser; they follow its conventions (the
handler is ``args.run(args)``, errors are :class:`~flexarm.errors.FlexarmError`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from flexarm.load import urdf_path
from flexarm.urdf.edit import EDITABLE_FIELDS, LENGTH_MODES, edit_urdf, parse_changes
from flexarm.urdf.summary import format_summary, urdf_summary


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add ``flexarm urdf show`` and ``flexarm urdf edit`` to the CLI's subparsers."""
    urdf = subparsers.add_parser("urdf", help="inspect or edit a URDF (masses, lengths)")
    actions = urdf.add_subparsers(dest="urdf_command", required=True, metavar="ACTION")

    show = actions.add_parser("show", help="joints, links, masses, lengths, inertias, chain")
    show.add_argument("file", help="the URDF file, or flexarm:NAME for a shipped one")
    show.add_argument("--end-effector", help="tip link for lengths and the chain")
    show.add_argument("--json", action="store_true", help="print the summary as JSON")
    show.set_defaults(run=_show)

    edit = actions.add_parser("edit", help="write a copy with link masses or lengths changed")
    edit.add_argument("input", help="the URDF to edit (a file, or flexarm:NAME)")
    edit.add_argument("output", type=Path, help="the URDF to write")
    edit.add_argument(
        "--set", dest="changes", action="append", required=True, metavar="LINK.FIELD=VALUE",
        help=f"a change, FIELD one of {', '.join(EDITABLE_FIELDS)} (kg, m); repeatable",
    )
    edit.add_argument(
        "--length-mode", choices=LENGTH_MODES, default="axial",
        help="axial: stretch the link along its axis (default); uniform: scale it whole",
    )
    edit.add_argument("--end-effector", help="tip link that defines each link's next joint")
    edit.add_argument("--overwrite", action="store_true", help="replace an existing OUTPUT")
    edit.set_defaults(run=_edit)


def _show(args: argparse.Namespace) -> None:
    summary = urdf_summary(urdf_path(args.file), args.end_effector)
    print(json.dumps(summary, indent=2) if args.json else format_summary(summary))


def _edit(args: argparse.Namespace) -> None:
    done = edit_urdf(
        urdf_path(args.input), args.output, parse_changes(args.changes),
        length_mode=args.length_mode, end_effector=args.end_effector, overwrite=args.overwrite,
    )
    for key, (old, new) in done.items():
        unit = "kg" if key.endswith(".mass") else "m"
        print(f"{key}: {old:.10g} -> {new:.10g} {unit}")
    print(f"-> {args.output}")
