"""Options and error handling shared by the experiment commands (``sweep``, ``bench``, ``tune``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

import click

from ..experiments.executors import MAX_WORKERS
from .errors import EXIT_INVALID, EXIT_USAGE, fail


def executor_options(fn: Callable) -> Callable:
    """``--workers``, ``--executor`` and ``--ray-address``."""
    fn = click.option("--ray-address", default=None, metavar="ADDR",
                      help="with --executor ray: a running cluster (host:port or ray://host:port); default: "
                           "a local Ray with --workers CPUs")(fn)
    fn = click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True,
                      help="where the jobs run: processes on this machine, or Ray (pip install 'dsqn-sdk[ray]')")(fn)
    fn = click.option("--workers", type=click.IntRange(min=1, max=MAX_WORKERS), default=1, show_default=True,
                      help="jobs run at once")(fn)
    return fn


def output_style(as_json: bool, markdown: bool, as_csv: bool) -> str:
    chosen = [name for name, on in (("json", as_json), ("markdown", markdown), ("csv", as_csv)) if on]
    if len(chosen) > 1:
        raise click.UsageError(f"choose one of --json, --markdown, --csv (got {', '.join(chosen)})")
    return chosen[0] if chosen else "text"


def style_options(fn: Callable) -> Callable:
    fn = click.option("--csv", "as_csv", is_flag=True, help="print the table as CSV")(fn)
    fn = click.option("--markdown", is_flag=True, help="print the table as Markdown")(fn)
    fn = click.option("--json", "as_json", is_flag=True, help="print the full result as JSON")(fn)
    return fn


@contextmanager
def experiment_errors() -> Iterator[None]:
    """Turn the engine's and the library's expected errors into one line and an exit code."""
    from ..atomic_write import OutputPathError
    from ..backend import BackendError, BackendOptionError
    from ..experiments import ExecutorError, ExecutorOptionError, GridError, JournalError
    from ..format import QSNNFormatError
    from ..registry import UnknownBackend

    try:
        yield
    except (GridError, UnknownBackend, click.BadParameter, ExecutorOptionError, BackendOptionError) as exc:
        fail(str(exc), EXIT_USAGE)
    except (ExecutorError, JournalError, BackendError, QSNNFormatError) as exc:
        fail(str(exc), EXIT_INVALID)
    except OutputPathError as exc:   # an output file that cannot be written where it was asked for
        fail(str(exc), EXIT_USAGE)
    except OSError as exc:
        fail(f"{exc.filename + ': ' if exc.filename else ''}{exc.strerror or exc}", EXIT_INVALID)
