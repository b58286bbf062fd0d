"""The benches' shared table output: rows printed as JSON lines as they come, then a table."""

from __future__ import annotations

import json


class Rows(list):
    """Rows, each also printed as one JSON line when added (a long run keeps its figures)."""

    def append(self, row: dict) -> None:
        super().append(row)
        print("row: " + json.dumps(row, default=str), flush=True)


def fmt(v: object) -> str:
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def print_table(rows: list[dict]) -> None:
    """One column per key seen in any row, in order of first appearance."""
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    widths = {c: max(len(c), *(len(fmt(r.get(c, ""))) for r in rows)) for c in cols}
    print(" | ".join(c.ljust(widths[c]) for c in cols))
    print("-+-".join("-" * widths[c] for c in cols))
    for r in rows:
        print(" | ".join(fmt(r.get(c, "")).ljust(widths[c]) for c in cols))


def markdown_table(rows: list[dict]) -> str:
    """The same table as Markdown (for docs/)."""
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n"
