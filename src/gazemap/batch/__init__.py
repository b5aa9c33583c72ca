"""Whole studies: ``gazemap batch STUDY.toml``, on Dask distributed, resumable.

:func:`read_study` reads the study file (:mod:`~gazemap.batch.study`),
:func:`plan_study` splits it into keyed tasks and says which must run
(:mod:`~gazemap.batch.plan`), :func:`run_study` runs them on a local cluster or an
existing scheduler (:mod:`~gazemap.batch.runner`); the tasks themselves are in
:mod:`~gazemap.batch.tasks` and the study's own outputs in :mod:`~gazemap.batch.outputs`.
"""

from .plan import plan_study
from .runner import StudyRun, dry_run_lines, run_study
from .study import RecordingPlan, Study, read_study

__all__ = ["read_study", "plan_study", "run_study", "dry_run_lines", "Study", "RecordingPlan", "StudyRun"]
