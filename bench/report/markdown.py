"""Text from sweep files and run records placed in Markdown: shown as written, never read
as markup (a question's text, a command, a stopping rule, a --where value)."""

from __future__ import annotations

import re

# The characters that would let text from a sweep file or a record open HTML, split a
# table row or close a code span; emphasis characters can only restyle it, and are left.
_MARKUP = str.maketrans({"&": "&amp;", "<": "&lt;", ">": "&gt;",
                         **{c: "\\" + c for c in "\\`|"}})


def plain(text) -> str:
    """Text from a sweep file or a run record as Markdown that shows it as written: HTML,
    bars and backticks escaped, line breaks as spaces (a table row is one line)."""
    return " ".join(str(text).split()).translate(_MARKUP)


def code(text) -> str:
    """Text from a sweep file or a run record as one code span: fenced with more backticks
    than any run of them it holds, on one line, its bars escaped so that a table keeps its
    columns (inside a code span, HTML is shown, not read)."""
    flat = " ".join(str(text).split()).replace("|", "\\|")
    fence = "`" * (1 + max(map(len, re.findall("`+", flat)), default=0))
    pad = " " if flat.startswith("`") or flat.endswith("`") else ""
    return f"{fence}{pad}{flat}{pad}{fence}"
