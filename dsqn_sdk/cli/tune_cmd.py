"""``qsnn tune``: a thin shell over :func:`dsqn_sdk.experiments.tuning_jobs.tune_on_engine`
(the search of :func:`dsqn_sdk.tuning.tune_thresholds`, every candidate a resumable engine job)."""

from __future__ import annotations

import json
import os

import click

from dsqn_sdk.atomic_write import check_output_path

from .errors import EXIT_INVALID, EXIT_USAGE, fail
from .experiment_opts import executor_options, experiment_errors
from .params import FiniteFloat, backend_options_option, comma_list, episode_count
from .run_cmd import closed_loop_errors, require_available_backend


@click.command(name="tune")
@click.argument("model")
@click.option("-o", "--output", type=click.Path(dir_okay=False),
              help="tuned .qsnn (may be MODEL itself; written atomically); required unless --dry-run")
@click.option("--backend", default="emulator", show_default=True, help="registered backend to tune on")
@click.option("--layers", help="hidden layers to tune, in order, e.g. 0,1 (default: all, first to last)")
@click.option("--scales", help="threshold multipliers to try, e.g. 0.8,0.9,1.1 (default 0.5,0.6,...,1.5; 1 is "
                               "always tried)")
@click.option("--episodes", type=episode_count(), default=5, show_default=True,
              help="greedy episodes per candidate (the paper used 5)")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="env seeds seed..seed+episodes-1, the same for every candidate")
@click.option("--validate", type=episode_count(0), default=0, show_default=True,
              help="afterwards run the input and the tuned model on N held-out episodes (env seeds seed+100000+i)")
@click.option("--dry-run", is_flag=True, help="only print the number of backend runs the sweep needs at most and "
                                            "their estimated wall time; run and write nothing")
@click.option("--seconds-per-run", type=FiniteFloat(min=0), default=3.0, show_default=True,
              help="--dry-run: host cost of one backend run (a SpiNNaker2 chip run maps and loads the network)")
@click.option("--json", "as_json", is_flag=True, help="print the sweeps as JSON")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False),
              help="write tuning.png (mean return per threshold scale, one panel per layer) into this folder")
@click.option("--journal", type=click.Path(dir_okay=False),
              help="journal of finished candidates (default: OUTPUT.journal.jsonl); a killed tune resumes from it")
@executor_options
@backend_options_option
def tune_cmd(model: str, output: str | None, backend: str, layers: str | None, scales: str | None, episodes: int,
             seed: int, validate: int, dry_run: bool, seconds_per_run: float, as_json: bool, plot_dir: str | None,
             journal: str | None, workers: int, executor: str, ray_address: str | None,
             backend_options: dict[str, object]) -> None:
    """Sweep each hidden layer's threshold scale on BACKEND and keep the best (the paper's grid search).

    MODEL is a .qsnn file or a shipped name. Each sweep is recorded in the output's
    /provenance@tuning_json.
    """
    from ..atomic_write import check_writable_folder
    from ..experiments import check_executor_options, make_executor
    from ..experiments.model_inputs import open_model_file
    from ..experiments.tuning_jobs import TuningJobError, tune_on_engine
    from ..format import write_qsnn
    from ..runner import resolve_model
    from ..tuning import DEFAULT_SCALES, TuningInputError, holdout_returns, plan_tuning

    if output is None and not dry_run:
        fail("missing option -o / --output (the tuned .qsnn to write)", EXIT_USAGE)
    layer_list = comma_list(layers, int, "--layers")
    scale_list = comma_list(scales, float, "--scales") or list(DEFAULT_SCALES)

    def stage_done(record) -> None:
        if not as_json:
            click.echo(f"  {record.parameter}: x{record.chosen:g} of {len(record.values)} scales", err=True)

    if dry_run:
        with closed_loop_errors(backend):
            qmodel, _ = resolve_model(model)
            try:
                plan = plan_tuning(qmodel, backend, layers=layer_list, scales=scale_list, episodes=episodes,
                                   seconds_per_run=seconds_per_run, backend_options=backend_options)
            except TuningInputError as exc:
                fail(str(exc), EXIT_USAGE)
        _print_plan(plan, as_json)
        return
    with closed_loop_errors(backend), experiment_errors():
        source = open_model_file(model)  # read once: the tune and the validation use this model and hash
        require_available_backend(backend)
        check_executor_options(executor, workers=workers, ray_address=ray_address)
        check_output_path(output)   # its folder must exist, as for every command's output file
        check_writable_folder(os.path.dirname(os.path.abspath(output)))
        if plot_dir:
            check_writable_folder(plot_dir)
        try:
            with make_executor(executor, workers=workers, ray_address=ray_address) as ex:
                tuned, records = tune_on_engine(source, backend, journal=journal or f"{output}.journal.jsonl",
                                                layers=layer_list, scales=scale_list, episodes=episodes, seed=seed,
                                                executor=ex, progress=not as_json, on_stage=stage_done,
                                                backend_options=backend_options)
        except TuningInputError as exc:
            fail(str(exc), EXIT_USAGE)
        except TuningJobError as exc:
            fail(str(exc), EXIT_INVALID)
        write_qsnn(tuned, output)
        held_out = (holdout_returns([source.model, tuned], backend, episodes=validate, seed=seed,
                                    backend_options=backend_options) if validate else None)
        if plot_dir:
            from ..experiments.plots import plot_tuning
            plot_tuning(records, plot_dir, title=f"{model} on {backend}, {episodes} episodes per candidate")
    doc = {"model": model, "output": output, "backend": backend,
           "sweeps": [r.model_dump(exclude_none=True) for r in records]}
    if held_out is not None:
        doc["validation"] = {"episodes": validate, "input_mean_return": held_out[0],
                             "tuned_mean_return": held_out[1]}
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    for r in records:
        base = r.results[r.values.index(1.0)]
        best = r.results[r.values.index(r.chosen)]
        click.echo(f"{r.parameter}: chose x{r.chosen:g} (mean return {best:g}; x1: {base:g})")
    if held_out is not None:
        click.echo(f"validation over {validate} held-out episodes: input {held_out[0]:g}, tuned {held_out[1]:g}"
                   + ("" if held_out[1] >= held_out[0] else " (the sweep's gain does not hold: consider more "
                      "--episodes)"))
    click.echo(f"wrote {output}")


def _print_plan(plan, as_json: bool) -> None:
    import dataclasses

    doc = {**dataclasses.asdict(plan), "runs": plan.runs, "estimated_s": plan.estimated_s}
    if as_json:
        click.echo(json.dumps(doc, indent=2))
        return
    per_run = "the whole step in one call" if plan.copies_per_run is None else \
        f"{plan.copies_per_run} network copies per run"
    click.echo(f"{plan.stages} layer sweeps x {plan.candidates} threshold scales x {plan.episodes} episodes, "
               f"stepped together on backend '{plan.backend}' ({per_run}: {plan.runs_per_step} runs per step)")
    click.echo(f"at most {plan.runs:,} runs (every episode counted at the task's limit of {plan.max_steps} steps); "
               f"at {plan.seconds_per_run:g} s per run about {plan.estimated_s / 3600:.2f} h "
               f"({plan.estimated_s / 60:.0f} min)")
