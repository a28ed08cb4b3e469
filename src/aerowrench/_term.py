"""Terminal output of the command line: tables and lines that fit the terminal's width.

Every function takes the width from a :class:`rich.console.Console`, which reads the terminal
(or the ``COLUMNS`` environment variable when the output is not a terminal, 80 otherwise).
Nothing here forces a width: a table that cannot fit without breaking words is printed as one
block per row instead.
"""

from __future__ import annotations

import os
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

__all__ = ["console", "print_scenarios", "print_table", "wrote_line"]


def console(file: IO[str] | None = None, width: int | None = None):
    """A rich console on ``file`` (default stdout) of the terminal's width, or ``width`` columns."""
    from rich.console import Console

    return Console(file=file, width=width, highlight=False)


def _table_fits(con, table) -> bool:
    """Whether ``table`` renders within the console's width (rendered, not only measured: a table
    whose minimum width fits can still lay out wider, and would then be cropped)."""
    import io

    from rich.cells import cell_len
    from rich.console import Console
    from rich.measure import Measurement

    # measured unclamped: Measurement.get clips to the console's width
    unclamped = con.options.update(max_width=10_000)
    if Measurement.get(con, unclamped, table).minimum > con.width:
        return False
    probe = Console(file=io.StringIO(), width=con.width, highlight=False, color_system=None)
    probe.print(table, crop=False)
    return max((cell_len(line) for line in probe.file.getvalue().splitlines()), default=0) <= con.width


def print_scenarios(con, rows: Sequence[Sequence[str]], title: str = "scenarios") -> None:
    """The scenario list: ``rows`` of (name, paper, vehicle, duration, description).

    Names are never broken and descriptions never cut: on a wide terminal a table whose
    description column wraps at word boundaries, on a narrow one (where the description column
    would be under 30 characters) one block per scenario: the name and its details on one line,
    the whole description wrapped below it.
    """
    from rich.padding import Padding
    from rich.table import Table
    from rich.text import Text

    tab = Table(title=title, title_justify="left", expand=False)
    tab.add_column("name", no_wrap=True, style="bold")
    tab.add_column("paper", min_width=8)
    tab.add_column("vehicle", no_wrap=True)
    tab.add_column("duration (s)", no_wrap=True, justify="right")
    tab.add_column("description", min_width=30, ratio=1, overflow="fold")
    for r in rows:
        tab.add_row(*(Text(str(c)) for c in r))  # Text: a "[section]" is not markup
    if _table_fits(con, tab) and _cells_fit(con, tab, [r[0] for r in rows]):
        con.print(tab)
        return
    con.print(Text(title, style="italic"))
    for name, paper, vehicle, duration, description in rows:
        head = Text()
        head.append(name, style="bold")
        details = [x for x in (paper, f"vehicle {vehicle}", f"{duration} s") if x]
        head.append("  " + " · ".join(details), style="dim")
        con.print(head)
        con.print(Padding(Text(description), (0, 0, 1, 4)))


def print_table(con, head: Sequence[str], rows: Sequence[Sequence[str]], title: str,
                key_columns: int = 1) -> None:
    """A summary table in the console's width.

    Every cell is kept whole (columns of numbers right-aligned); headers wrap at word
    boundaries. When even that does not fit, each row is printed as a block of
    ``header: value`` lines under its name.
    """
    from rich import box
    from rich.table import Table
    from rich.text import Text

    tab = Table(title=Text(title), title_justify="left", box=box.SIMPLE_HEAD, padding=(0, 1),
                show_edge=False, pad_edge=False, expand=False)
    rows = [[str(c) for c in r] for r in rows]
    for i, h in enumerate(head):
        widest = max((len(r[i]) for r in rows), default=0)  # cells never wrap, headers may
        numeric = i >= key_columns and bool(rows) and all(_is_number(r[i]) for r in rows)
        tab.add_column(Text(h), justify="right" if numeric else "left", min_width=widest)
    for r in rows:
        tab.add_row(*(Text(c) for c in r))  # Text: a "[section]" is not markup
    if _table_fits(con, tab) and _cells_fit(con, tab, [c for r in rows for c in r]):
        con.print(tab)
        return
    con.print(Text(title, style="italic"))
    label_w = max(len(h) for h in head[key_columns:]) if len(head) > key_columns else 0
    for r in rows:
        con.print(Text("  ".join(str(c) for c in r[:key_columns]), style="bold"))
        for h, c in zip(head[key_columns:], r[key_columns:], strict=True):
            con.print(Text(f"    {h:<{label_w}}  {c}"))


def _is_number(text: str) -> bool:
    if text in ("—", "∞", "-∞", "inf", "nan"):
        return True
    try:
        float(text.split(" ")[0])
    except ValueError:
        return False
    return True


def _cells_fit(con, tab, cells) -> bool:
    """Whether every cell comes out whole when ``tab`` is drawn in the console's width."""
    import io

    from rich.console import Console

    probe = Console(file=io.StringIO(), width=con.width, color_system=None, highlight=False)
    probe.print(tab)
    text = probe.file.getvalue()
    return all(str(c) in text for c in cells)


def _shown(path: Path, base: Path) -> str:
    try:
        rel = Path(os.path.relpath(path, base))
    except ValueError:  # another drive (Windows)
        return str(path)
    return str(path) if rel.parts[:1] == ("..",) else rel.as_posix()


def wrote_line(out_dir: str | os.PathLike[str] | None, files: Mapping[str, object] | Sequence,
               width: int | None = None) -> str:
    """``wrote DIR/: a.parquet, metrics.json, …``: the file names written, wrapped to ``width``.

    ``files`` holds paths (a mapping's values, or a sequence); those inside ``out_dir`` are shown
    relative to it, the others in full. Paths are never broken across lines.
    """
    paths = list(files.values()) if isinstance(files, Mapping) else list(files)
    base = Path(out_dir) if out_dir is not None else None
    names = [_shown(Path(p), base) if base is not None else str(p) for p in paths]
    head = f"wrote {base}/" if base is not None else "wrote"
    text = f"{head}: {', '.join(names)}" if names else head
    if width is None:
        width = console().width
    return "\n".join(textwrap.wrap(text, width=max(width, 20), subsequent_indent="  ",
                                   break_long_words=False, break_on_hyphens=False))


def add_observer_counts(total: dict, counts: Mapping | None) -> dict:
    """Add one run's validity counts (:meth:`aerowrench.observer.Observer.stats`, or a run's
    ``metrics.json`` with those keys) into ``total``, in place: ``dropped_samples`` per channel, and
    the coasted, invalid, saturated and out-of-model samples; returns ``total``."""
    counts = counts or {}
    d = total.setdefault("dropped_samples", {})
    for ch, n in (counts.get("dropped_samples") or {}).items():
        d[ch] = d.get(ch, 0) + int(n)
    for key in ("coasted_samples", "invalid_samples", "saturated_samples", "model_invalid_samples"):
        total[key] = total.get(key, 0) + int(counts.get(key, 0))
    return total


def observer_health_lines(metrics: Mapping, n_samples: int, indent: str = "  ") -> list[str]:
    """What the observer's validity layer did in a run or log, for the summary: dropped samples per
    channel, invalid, saturated and out-of-model samples (nothing when all were clean).

    ``metrics``: a run's or log's ``metrics.json`` content (``dropped_samples``, ``invalid_samples``,
    ``saturated_samples``, ``model_invalid_samples``); ``n_samples``: the observer's samples.
    """
    out = []
    n = max(int(n_samples), 1)
    dropped = {k: v for k, v in (metrics.get("dropped_samples") or {}).items() if v}
    if dropped:
        out.append(f"{indent}dropped samples (not finite, implausible, stuck or a jump no vehicle makes): "
                   + ", ".join(f"{k} {v}" for k, v in dropped.items())
                   + f"; estimate invalid on {metrics.get('invalid_samples', 0)} samples")
    if metrics.get("saturated_samples"):
        out.append(f"{indent}rotors at a speed limit on {metrics['saturated_samples']} samples "
                   f"({metrics['saturated_samples'] / n:.1%})")
    if metrics.get("model_invalid_samples"):
        out.append(f"{indent}outside the vehicle's or aerodynamic model's range on "
                   f"{metrics['model_invalid_samples']} samples ({metrics['model_invalid_samples'] / n:.1%}; "
                   "detectors off there)")
    return out
