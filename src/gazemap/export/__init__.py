"""Exports of a mapping for other tools: Eyetrace (EyeRecToo journal layout), CSV, Parquet."""

from .eyetrace import JOURNAL_COLUMNS, eyetrace_tables, write_eyetrace
from .tables import TABLE_FORMATS, result_tables, write_tables

__all__ = ["JOURNAL_COLUMNS", "eyetrace_tables", "write_eyetrace", "TABLE_FORMATS",
           "result_tables", "write_tables"]
