"""Text and Markdown tables, CSV and JSON for convergence records."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from collections.abc import Sequence

from ._records import FIELD_NAMES, Record

DEFAULT_COLUMNS = (
    "estimator",
    "budget",
    "num_samples",
    "seconds",
    "compile_seconds",
    "rmse",
    "relative_rmse",
    "bias",
    "bias_standard_error",
    "mean_standard_error",
    "coverage",
    "efficiency",
    "num_invalid",
    "num_nonfinite",
)
SECONDS_COLUMNS = frozenset(
    ("seconds", "seconds_q25", "seconds_q75", "first_call_seconds", "compile_seconds")
)
TEXT_COLUMNS = frozenset(("estimator",))
MISSING = "—"
FORMAT_NAME = "jaxmc.report"
FORMAT_VERSION = 1


def format_seconds(seconds: float) -> str:
    """3 significant digits in s, ms, µs or ns, e.g. `1.23 ms`."""
    if not math.isfinite(seconds):
        return str(seconds)
    magnitude = abs(seconds)
    for scale, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "µs")):
        if magnitude >= scale:
            return f"{seconds / scale:.3g} {unit}"
    if magnitude == 0:
        return "0 s"
    return f"{seconds / 1e-9:.3g} ns"


def format_value(column: str, value) -> str:
    """One table cell: ints as ints, floats to 3 significant digits, times with units."""
    if value is None:
        return MISSING
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return str(value)
    if column in SECONDS_COLUMNS:
        return format_seconds(value)
    if isinstance(value, int) or (
        column == "num_samples" and float(value).is_integer() and abs(value) < 1e15
    ):
        return str(int(value))
    return f"{value:.3g}"


def check_columns(columns: Sequence[str] | None) -> tuple[str, ...]:
    if columns is None:
        return DEFAULT_COLUMNS
    if isinstance(columns, str):
        raise TypeError("columns must be a sequence of column names, not one string")
    columns = tuple(columns)
    unknown = [column for column in columns if column not in FIELD_NAMES]
    if unknown or not columns:
        raise ValueError(f"unknown columns {unknown}; choose from {list(FIELD_NAMES)}")
    return columns


def table(records: Sequence[Record], format: str = "text", columns=None) -> str:
    """The records as an aligned text table or a GitHub-flavoured Markdown table."""
    columns = check_columns(columns)
    rows = [[format_value(c, getattr(record, c)) for c in columns] for record in records]
    if format == "text":
        widths = [max([len(c)] + [len(row[i]) for row in rows]) for i, c in enumerate(columns)]

        def line(cells):
            return "  ".join(
                cell.ljust(width) if column in TEXT_COLUMNS else cell.rjust(width)
                for cell, width, column in zip(cells, widths, columns, strict=True)
            ).rstrip()

        rule = "  ".join("-" * width for width in widths)
        return "\n".join([line(columns), rule, *(line(row) for row in rows)])
    if format == "markdown":

        def line(cells):
            return "| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |"

        alignment = ["---" if c in TEXT_COLUMNS else "---:" for c in columns]
        return "\n".join(
            [line(columns), "| " + " | ".join(alignment) + " |"] + [line(row) for row in rows]
        )
    raise ValueError(f"format must be 'text' or 'markdown', got {format!r}")


def write_csv(records: Sequence[Record], path: str | os.PathLike) -> None:
    """One row per record, header = the `Record` field names; None is an empty cell."""
    with open(path, "w", newline="", encoding="utf-8") as file:
        writer = csv.writer(file)
        writer.writerow(FIELD_NAMES)
        for record in records:
            writer.writerow(
                ["" if value is None else value for value in dataclasses.astuple(record)]
            )


def to_document(report) -> dict:
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "title": report.title,
        "reference": report.reference,
        "replicates": report.replicates,
        "metadata": report.metadata,
        "records": [dataclasses.asdict(record) for record in report.records],
    }


def write_json(report, path: str | os.PathLike) -> None:
    # Python's json writes inf as Infinity (an extension of JSON); `relative_rmse` is inf
    # for a zero reference and `efficiency` for a zero variance, and they must round-trip.
    with open(path, "w", encoding="utf-8") as file:
        json.dump(to_document(report), file, indent=2, ensure_ascii=False)
        file.write("\n")


def read_json(path: str | os.PathLike) -> dict:
    with open(path, encoding="utf-8") as file:
        document = json.load(file)
    if not isinstance(document, dict) or document.get("format") != FORMAT_NAME:
        raise ValueError(f"{os.fspath(path)!r} is not a jaxmc.report JSON file")
    if document.get("version") != FORMAT_VERSION:
        raise ValueError(f"unsupported jaxmc.report JSON version {document.get('version')!r}")
    return document
