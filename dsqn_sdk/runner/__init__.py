"""Closed-loop runner: a .qsnn model controls its gymnasium task through a backend.

``run_model(...)`` returns a :class:`RunReport` (per-episode rows, summary); ``qsnn run`` is a thin
shell over it. Traces (``record=``) go to HDF5 (:mod:`.traces`); :func:`plot_run` draws them.
"""

from ..tasks import EnvMismatch
from .pacing import RealtimePacer
from .plots import plot_run
from .report import EpisodeReport, RunReport, Summary
from .run import TracedRunReport, resolve_model, run_model
from .traces import RunTraces, read_traces, write_traces

__all__ = ["EnvMismatch", "EpisodeReport", "RealtimePacer", "RunReport", "RunTraces", "Summary",
           "TracedRunReport", "plot_run", "read_traces", "resolve_model", "run_model", "write_traces"]
