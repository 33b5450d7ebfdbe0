"""The published numbers (`published.toml`), each with its paper, table, row and provenance."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from karel_lang.errors import KarelError

__all__ = ["PublishedRow", "published_rows"]

DATA_FILE = Path(__file__).with_name("published.toml")
PROVENANCES = ("ran", "copied")


@dataclass(frozen=True)
class PublishedRow:
    """One row of one published table."""

    id: str
    paper: str  # the citation
    table: str
    row: str
    metric: str
    provenance: str  # "ran" or "copied"
    values: dict[str, float]  # task name (or latent size) -> number
    suite: str | None = None
    copied: tuple[str, ...] = ()  # keys copied from another paper when the row is "ran"
    copied_from: str | None = None
    seeds: int | None = None
    budget: int | None = None
    note: str = ""

    def value(self, key: str | int) -> float | None:
        return self.values.get(str(key))

    def provenance_of(self, key: str | int) -> str:
        return "copied" if self.provenance == "copied" or str(key) in self.copied else "ran"

    def source(self) -> str:
        """One line: paper, table, row, provenance."""
        text = f"{self.paper}, {self.table}, row “{self.row}”"
        if self.provenance == "copied":
            text += f"; copied by the authors from {self.copied_from}"
        elif self.copied:
            text += (
                f"; ran by the authors except {', '.join(self.copied)}, copied from "
                f"{self.copied_from}"
            )
        else:
            text += "; ran by the authors"
        details = [
            f"{self.seeds} seeds" if self.seeds else "",
            f"budget {self.budget:,}" if self.budget else "",
        ]
        details = [d for d in details if d]
        if details:
            text += f" ({', '.join(details)})"
        if self.note:
            text += f". {self.note}"
        return text


def _parse(data: dict[str, Any]) -> dict[str, PublishedRow]:
    papers = {key: value["citation"] for key, value in data.get("papers", {}).items()}
    rows: dict[str, PublishedRow] = {}
    for entry in data.get("rows", []):
        try:
            paper = papers[entry["paper"]]
            copied_from = entry.get("copied_from")
            row = PublishedRow(
                id=entry["id"],
                paper=paper,
                table=entry["table"],
                row=entry["row"],
                metric=entry["metric"],
                provenance=entry["provenance"],
                values={str(k): float(v) for k, v in entry["values"].items()},
                suite=entry.get("suite"),
                copied=tuple(entry.get("copied", ())),
                copied_from=None if copied_from is None else papers[copied_from],
                seeds=entry.get("seeds"),
                budget=entry.get("budget"),
                note=entry.get("note", ""),
            )
        except KeyError as error:
            raise KarelError(f"{DATA_FILE}: row {entry.get('id')!r}: missing {error}") from None
        if row.provenance not in PROVENANCES:
            raise KarelError(f"{DATA_FILE}: row {row.id}: provenance must be ran or copied")
        if row.id in rows:
            raise KarelError(f"{DATA_FILE}: row id {row.id} appears twice")
        rows[row.id] = row
    return rows


@cache
def published_rows() -> dict[str, PublishedRow]:
    """Every published row, by id."""
    return _parse(tomllib.loads(DATA_FILE.read_text(encoding="utf-8")))
