"""The time convention of every output: ``timestamp`` on the recording's own clock, and
``t`` in seconds from its first scene frame."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

__all__ = ["CLOCK_NOTE", "with_t"]


CLOCK_NOTE = ("timestamp: seconds on the recording's own clock (the device's, as read); "
              "t: seconds from the recording's first scene frame (annotations, the report and "
              "the exports use t; the Eyetrace export its milliseconds)")
"""The time convention of every output, as ``run.json`` states it."""


def with_t(table: pd.DataFrame, first_frame_time: float, columns: Sequence[str] = ("timestamp",)
           ) -> pd.DataFrame:
    """``table`` with each time column ``c`` of ``columns`` followed by its time from the
    first frame: ``t`` for ``timestamp``, ``c_t`` for another (``onset_t``)."""
    out = table.copy()
    for col in columns:
        if col in out.columns:
            name = "t" if col == "timestamp" else f"{col}_t"
            out.insert(out.columns.get_loc(col) + 1, name, out[col].to_numpy(np.float64) - first_frame_time)
    return out
