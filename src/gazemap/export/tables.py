"""Every table of a mapping (and its analysis) as CSV or Parquet files."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..mapping.clock import with_t
from ..mapping.result import MappingResult
from ..ownership import owned_file

__all__ = ["TABLE_FORMATS", "result_tables", "write_tables"]

TABLE_FORMATS = ("csv", "parquet")


def result_tables(result: MappingResult, extra: dict[str, pd.DataFrame] | None = None
                  ) -> dict[str, pd.DataFrame]:
    """Table name -> DataFrame: gaze, scene_gaze, <reference>_gaze,
    <reference>_homographies, <reference>_planes (keyframe mode), and ``extra``
    (fixations, aoi_metrics); every time column followed by its time from the first frame
    (``t``, ``onset_t``, ``offset_t``)."""
    tables = {"gaze": result.gaze}
    if result.scene_gaze is not None:
        tables["scene_gaze"] = result.scene_gaze
    for ref in result.references:
        tables[f"{ref.name}_gaze"] = result.per_reference[ref.name]
        tables[f"{ref.name}_homographies"] = result.homographies[ref.name]
        if ref.name in result.planes:
            tables[f"{ref.name}_planes"] = result.planes[ref.name]
    tables.update(extra or {})
    t0 = float(result.run.get("first_frame_time", 0.0))
    return {name: with_t(df, t0, ("timestamp", "onset", "offset")) for name, df in tables.items()}


def write_tables(tables: dict[str, pd.DataFrame], folder: Path, fmt: str) -> list[Path]:
    """Write ``tables`` (name -> table) into ``folder`` as ``fmt`` (csv or parquet), each
    through a temporary name; returns the paths written."""
    if fmt not in TABLE_FORMATS:
        raise ValueError(f"table format must be one of {TABLE_FORMATS}, not {fmt!r}")
    paths = []
    for name, df in tables.items():
        path = Path(folder) / f"{name}.{fmt}"
        with owned_file(path, "export") as tmp:
            if fmt == "csv":
                df.to_csv(tmp, index=False)  # full precision: each value as it round-trips
            else:
                df.to_parquet(tmp, index=False)
        paths.append(path)
    return paths
