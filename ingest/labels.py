"""Labels given at ingest (`trajcheck ingest --set key=value`): checked, stored, selectable.

Every run an ingest adds carries the labels as the JSON object in runs/`labels`. The keys
`behavior`, `scenario` and `seed` also set those runs/ columns (over the ground truth's values,
with a note where they differ); any other key becomes a column of `Lake.runs()`, so that
`--where key=value` selects on it in fit and score. A run already in the lake keeps the labels
it was added with.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping

from trajcheck.ingest.errors import MappingError
from trajcheck.ingest.layout import RUNS_SCHEMA

#: Label keys that set runs/ columns of their own.
COLUMN_LABELS = ("behavior", "scenario", "seed")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")


def check_labels(labels: Mapping[str, str] | None) -> dict[str, str]:
    """The labels, checked: MappingError for a key that is not a name, a key that is another
    runs/ column (e.g. `robot`, `run_id`), or a `seed` that is not an integer."""
    out: dict[str, str] = {}
    for key, value in (labels or {}).items():
        if not _KEY.match(key):
            raise MappingError(f"--set {key}={value}: a label key is a name (letters, digits, _.-)")
        if key in RUNS_SCHEMA.names and key not in COLUMN_LABELS:
            raise MappingError(
                f"--set {key}={value}: {key!r} is a runs column ingest fills itself; "
                f"labels may set {', '.join(COLUMN_LABELS)} or keys of their own"
            )
        if key == "seed":
            try:
                int(value)
            except ValueError:
                raise MappingError(f"--set seed={value}: seed must be an integer") from None
        out[key] = str(value)
    return out


def apply_labels(row: dict[str, object], labels: dict[str, str], notes: list[str]) -> None:
    """Put `labels` into a runs/ row (in place): `labels` JSON, the column labels' columns."""
    if not labels:
        return
    row["labels"] = json.dumps(labels, sort_keys=True)
    for key in COLUMN_LABELS:
        if key not in labels:
            continue
        value: object = int(labels[key]) if key == "seed" else labels[key]
        if row.get(key) is not None and row[key] != value:
            notes.append(f"label {key}={value} (--set) replaces the ground truth's {row[key]}")
        row[key] = value


def label_columns(labels_json: list[str | None]) -> dict[str, list[str | None]]:
    """Per label key outside the runs/ columns, its value in each row (None where absent)."""
    docs = [json.loads(x) if isinstance(x, str) else {} for x in labels_json]
    keys = sorted({k for d in docs for k in d if k not in RUNS_SCHEMA.names})
    return {k: [d.get(k) for d in docs] for k in keys}
