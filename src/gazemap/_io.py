"""File helpers shared by readers and writers: validated CSV tables and atomic output."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .errors import FormatError, MissingFileError


def read_json(path: Path) -> Any:
    """A JSON file's content; a missing or malformed file raises an error naming it."""
    if not path.is_file():
        raise MissingFileError("file not found", path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise FormatError("not valid JSON", path) from None


DELIMITERS = {",": "comma-separated", "\t": "tab-separated", ";": "semicolon-separated"}


def sniff_delimiter(path: Path) -> str:
    """The delimiter of a table: of comma, tab and semicolon, the one its header line
    holds most of (a comma where it holds none)."""
    try:
        with path.open("r", encoding="utf-8", errors="replace") as fh:
            header = fh.readline()
    except OSError:
        return ","
    counts = {d: header.count(d) for d in DELIMITERS}
    best = max(counts, key=lambda d: counts[d])
    return best if counts[best] else ","


def read_table(path: Path, required: Sequence[str], sep: str | None = ",") -> pd.DataFrame:
    """Read a delimited text table and check that ``required`` columns exist and are
    numeric (empty cells become NaN; callers check finiteness where it matters).  Errors
    name the file, the column and the row.  ``sep=None``: the delimiter is found from the
    header line (:func:`sniff_delimiter`) and named in errors."""
    if not path.is_file():
        raise MissingFileError("file not found", path)
    sniffed = sep is None
    sep = sniff_delimiter(path) if sep is None else sep
    try:
        df = pd.read_csv(path, sep=sep, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise FormatError(f"cannot parse table ({exc.__class__.__name__})", path) from None
    df.columns = [str(c).strip() for c in df.columns]
    # a delimiter closing every line (EyeRecToo's TSVs) leaves an unnamed empty column
    df = df.loc[:, [c for c in df.columns if not c.startswith("Unnamed:")]]
    missing = [c for c in required if c not in df.columns]
    if missing:
        found = ", ".join(df.columns[:12]) or "none"
        how = f"{DELIMITERS.get(sep, repr(sep))} " if sniffed else ""
        raise FormatError(f"missing column(s) {', '.join(missing)} (found {how}columns: {found})", path)
    for col in required:
        values = pd.to_numeric(df[col], errors="coerce")
        bad = values.isna() & df[col].notna() & (df[col].astype(str).str.strip() != "")
        if bad.any():
            row = int(np.argmax(bad.to_numpy()))
            raise FormatError(f"column {col!r} is not numeric in data row {row + 1}", path)
        df[col] = values
    df.attrs["delimiter"] = sep  # as given or found
    return df


def text(values: pd.Series) -> pd.Series:
    """A column as strings, empty where a cell is empty (a column read with no text in
    it comes as float NaN, which ``fillna("")`` may no longer turn into text)."""
    return values.astype(object).where(values.notna(), "").astype(str)


def check_finite(df: pd.DataFrame, columns: Sequence[str], path: Path) -> None:
    for col in columns:
        bad = ~np.isfinite(df[col].to_numpy(dtype=np.float64))
        if bad.any():
            row = int(np.argmax(bad))
            raise FormatError(f"column {col!r} has a missing or NaN value in data row {row + 1}",
                              path)


def check_order(values: np.ndarray, path: Path, what: str, strict: bool) -> None:
    d = np.diff(values)
    bad = d <= 0 if strict else d < 0
    if bad.any():
        i = int(np.argmax(bad))
        raise FormatError(f"{what} out of order at data row {i + 2} "
                          f"({values[i + 1]!r} after {values[i]!r})", path)


@contextlib.contextmanager
def atomic_file(path: Path, suffix: str = ".part") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it into place on success.

    ``suffix`` ends the temporary name (writers that pick a format by extension need
    it, e.g. ``.part.mp4``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
