"""Plain-text tables drawn with ``rich``: one look for ``up``'s status table and the demo's result.

Why rich and not f-strings: column widths follow the content (a long prompt no longer shifts the
other columns by hand-tuned widths), and the same code draws both tables. The output is plain
text lines — no colour, no markup read from cells, no wrapping, no trailing blanks — because
scripts, logs and tests read these lines (``up``'s rows are matched by a regular expression).
"""

from __future__ import annotations

import io
from collections.abc import Sequence

#: Wide enough that rich never wraps a row: the lines are for logs, not for the terminal's width.
_WIDTH = 1000


def render_table(
    head: Sequence[str],
    body: Sequence[Sequence[str]],
    *,
    right: Sequence[int] = (),
    min_widths: Sequence[int] = (),
    ruled: bool = False,
) -> list[str]:
    """The table's lines: columns separated by two spaces (``ruled``: `` | `` and a rule under
    the header); the columns in ``right`` aligned right; column ``i`` at least ``min_widths[i]``
    wide."""
    from rich import box
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    table = Table(
        box=box.ASCII if ruled else None,
        show_edge=False,
        pad_edge=False,
        padding=(0, 1) if ruled else (0, 2, 0, 0),
        show_header=True,
        header_style="",
    )
    for i, name in enumerate(head):
        table.add_column(
            Text(name),
            justify="right" if i in right else "left",
            min_width=min_widths[i] if i < len(min_widths) else None,
            no_wrap=True,
        )
    for row in body:
        table.add_row(*(Text(str(cell)) for cell in row))
    buf = io.StringIO()
    Console(file=buf, width=_WIDTH, color_system=None, force_terminal=False, legacy_windows=False).print(
        table
    )
    return [line.rstrip() for line in buf.getvalue().splitlines()]
