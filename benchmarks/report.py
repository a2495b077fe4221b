"""Shared output of the benchmarks: a Markdown table on stdout and rows for the JSON file."""

from __future__ import annotations

import json
from pathlib import Path


def print_table(columns: list[tuple[str, str, str]], rows: list[dict]) -> None:
    """``columns``: (header, row key, format spec); prints the header then each row."""
    print("| " + " | ".join(h for h, _, _ in columns) + " |")
    print("|" + "---|" * len(columns))
    for row in rows:
        print("| " + " | ".join(format(row[k], f) for _, k, f in columns) + " |", flush=True)


def write_json(path: str | None, rows: list[dict]) -> None:
    if path:
        Path(path).write_text(json.dumps(rows, indent=2))
