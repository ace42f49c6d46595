"""The page's element ids are unique and every id its scripts look up is on it.

Two elements with one id break a script silently: ``getElementById`` returns the first, so the second's listeners,
text and visibility go to the first (the rewind "Live" button once took the "Follow live in rerun" button's id, and
the live link stayed hidden while "Live" opened rerun's viewer).
"""

from __future__ import annotations

import re
from collections import Counter
from html.parser import HTMLParser
from pathlib import Path

STATIC = Path(__file__).resolve().parents[2] / "static"
LOOKUP = re.compile(r"""(?:\$|getElementById)\(\s*["']([A-Za-z][\w-]*)["']\s*\)""")


class _Ids(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.ids: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.ids += [value for name, value in attrs if name == "id" and value]


def page_ids() -> list[str]:
    parser = _Ids()
    parser.feed((STATIC / "index.html").read_text())
    return parser.ids


def test_every_id_on_the_page_is_unique():
    twice = sorted(name for name, n in Counter(page_ids()).items() if n > 1)
    assert not twice, f"ids used more than once in static/index.html: {twice}"


def test_every_id_the_scripts_look_up_is_on_the_page():
    ids = set(page_ids())
    looked_up = {(m.group(1), js.name) for js in STATIC.glob("*.js") for m in LOOKUP.finditer(js.read_text())}
    assert looked_up, "no id lookups found: the pattern no longer matches the scripts"
    missing = sorted(f"{name} ({where})" for name, where in looked_up if name not in ids)
    assert not missing, f"ids the scripts look up that static/index.html lacks: {missing}"
