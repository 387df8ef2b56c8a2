"""Test helper: every URL-like string of a page, in linear time.

Found from each "://" outwards: a single ``re.findall`` of ``scheme://...`` backtracks
quadratically over the long base64 runs (meshes, animation data) of an exported page.
"""

from __future__ import annotations

import re


def urls_in(page: str) -> set[str]:
    """The ``scheme://rest`` strings of ``page`` (rest up to white space or a quote)."""
    urls = set()
    for hit in re.finditer("://", page):
        before = page[max(0, hit.start() - 16) : hit.start()]
        scheme = re.search(r"[a-zA-Z][a-zA-Z0-9+.-]*$", before)
        rest = re.match(r"[^\s\"'`)]*", page[hit.end() : hit.end() + 200])
        urls.add((scheme.group(0) if scheme else "") + "://" + rest.group(0))
    return urls
