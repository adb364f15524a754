"""Read an ``.rrd`` back: which entities it holds, how many rows each, how many instances per row.

Why: ``skillweave view --summary FILE.rrd`` tells a user (and the tests) what a saved view
contains without opening a viewer. Reads with rerun's own :class:`rerun.chunk.RrdReader`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class EntitySummary:
    """What one entity path holds across the recording."""

    path: str
    rows: int = 0
    static_rows: int = 0
    #: component column name (``"Archetype:field"``) → one value per row: the row's instance count
    instances: dict[str, list[int]] = field(default_factory=dict)
    #: component column name → the row values themselves (only for small columns, for inspection)
    values: dict[str, list[Any]] = field(default_factory=dict)

    @property
    def archetypes(self) -> set[str]:
        return {name.split(":", 1)[0] for name in self.instances}


_SMALL_BYTES = 256_000  # keep the values of columns up to this size (not images)


def summarize_rrd(path: str | Path) -> dict[str, EntitySummary]:
    """Entity path → :class:`EntitySummary` for the first recording store in ``path``.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for a file that is not an
    rrd or holds no recording.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such rrd file: {path}")
    try:
        chunks = list(RrdReader(path).stream())
    except Exception as exc:  # noqa: BLE001 - the reader raises several types for a bad file
        raise ValueError(f"{path} is not a readable rrd file: {exc}") from None
    out: dict[str, EntitySummary] = {}
    for chunk in chunks:
        summary = out.setdefault(chunk.entity_path, EntitySummary(chunk.entity_path))
        summary.rows += chunk.num_rows
        if chunk.is_static:
            summary.static_rows += chunk.num_rows
        batch = chunk.to_record_batch()
        for name, column in zip(batch.schema.names, batch.columns, strict=True):
            if ":" not in name or name.startswith("rerun."):
                continue
            if pa.types.is_list(column.type) or pa.types.is_large_list(column.type):
                counts = [int(n or 0) for n in pc.list_value_length(column).to_pylist()]
            else:
                counts = [0 if v is None else 1 for v in column.to_pylist()]
            summary.instances.setdefault(name, []).extend(counts)
            if column.nbytes <= _SMALL_BYTES:
                summary.values.setdefault(name, []).extend(column.to_pylist())
    return out


def blueprint_views(path: str | Path) -> list[tuple[str, str, str]]:
    """The views of the file's blueprint: ``(kind, name, origin)``, e.g. ``("3D", "Workspace", "/world")``.

    Empty when the file carries no blueprint.
    """
    from rerun.chunk import RrdReader

    reader = RrdReader(Path(path))
    views: list[tuple[str, str, str]] = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if "ViewBlueprint:class_identifier" not in names:
                continue
            cols = {n: batch.column(n).to_pylist() for n in names if n.startswith("ViewBlueprint:")}
            for i in range(batch.num_rows):
                kind, name, origin = (
                    _first(cols, f"ViewBlueprint:{c}", i)
                    for c in ("class_identifier", "display_name", "space_origin")
                )
                views.append((kind, name, origin))
    return sorted(views)


def _first(cols: dict[str, list[Any]], name: str, row: int) -> str:
    values = cols.get(name)
    value = values[row] if values is not None and row < len(values) else None
    return str(value[0]) if value else ""


def format_summary(summary: dict[str, EntitySummary]) -> str:
    """A table a person can read: entity, rows, archetypes, instances in the last row."""
    lines = [f"{'entity':48} {'rows':>6}  archetypes (instances in the last row)"]
    for path in sorted(summary):
        s = summary[path]
        parts = [
            f"{name.split(':', 1)[1] if ':' in name else name}={counts[-1] if counts else 0}"
            for name, counts in sorted(s.instances.items())
        ]
        arche = ",".join(sorted(s.archetypes))
        lines.append(f"{path:48} {s.rows:>6}  {arche} ({' '.join(parts)})")
    return "\n".join(lines)
