"""``qsnn sweep``: a thin shell over :func:`dsqn_sdk.experiments.sweep.run_sweep`."""

from __future__ import annotations

import time
from pathlib import Path

import click

from dsqn_sdk.models import checkpoint_file

from .errors import EXIT_INVALID, EXIT_USAGE, fail
from .experiment_opts import executor_options, experiment_errors, output_style, style_options
from .params import backend_options_option, comma_list, episode_count


def _names(text: str, option: str) -> list[str]:
    names = [v.strip() for v in text.split(",") if v.strip()]
    if not names:
        raise click.BadParameter(f"{option} is empty")
    return names


@click.command(name="sweep")
@click.argument("model")
@click.option("--lambdas", required=True, help="lambda grid, e.g. 1,2,3,8,16,32")
@click.option("--max-modes", "max_modes", default="per-layer", show_default=True,
              help="comma list of max modes of the grid, e.g. per-layer,global")
@click.option("--roundings", "roundings", default="floor", show_default=True,
              help="comma list of weight roundings of the grid, e.g. floor,nearest")
@click.option("--tune", is_flag=True, help="tune the thresholds at every point before evaluating it")
@click.option("--backend", default="emulator", show_default=True, help="registered backend to evaluate on")
@click.option("--episodes", type=episode_count(), default=20, show_default=True,
              help="greedy episodes per point, env seeds seed..seed+episodes-1 at every point")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="episode i of every point uses env seed seed + i (common random numbers)")
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False),
              help="output folder: journal.jsonl (resume by running the same command), sweep.json, points/*.qsnn")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False), help="write sweep_reward.png and "
              "sweep_clipping.png into this folder")
@style_options
@executor_options
@backend_options_option
def sweep_cmd(model: str, lambdas: str, max_modes: str, roundings: str, tune: bool, backend: str, episodes: int,
              seed: int, out_dir: str, plot_dir: str | None, as_json: bool, markdown: bool, as_csv: bool,
              workers: int, executor: str, ray_address: str | None, backend_options: dict[str, object]) -> None:
    """Convert the snnTorch checkpoint MODEL at every lambda x max mode x rounding, evaluate each on BACKEND.

    MODEL is a checkpoint (.pt, .safetensors) or the name of a shipped model that comes with its checkpoint
    (cartpole, acrobot, cartpole-poisson, cartpole-nir, acrobot-ft). A killed sweep
    resumes from OUT/journal.jsonl when the same command is run again.
    """
    from ..atomic_write import check_writable_folder
    from ..experiments import check_executor_options, make_executor
    from ..experiments.sweep import SweepCheckpointError, SweepInputError, SweepSpec, check_sweep_inputs, run_sweep

    style = output_style(as_json, markdown, as_csv)
    try:
        checkpoint = checkpoint_file(model)
    except FileNotFoundError as exc:   # a bare word that names neither a file nor a shipped checkpoint
        fail(str(exc), EXIT_INVALID)
    spec = SweepSpec(checkpoint=str(checkpoint), lambdas=comma_list(lambdas, float, "--lambdas"),
                     max_modes=_names(max_modes, "--max-modes"), roundings=_names(roundings, "--roundings"),
                     tune=tune, backend=backend, episodes=episodes, seed=seed, backend_options=backend_options or None)
    with experiment_errors():
        try:
            check_sweep_inputs(spec)
        except SweepCheckpointError as exc:
            fail(str(exc), EXIT_INVALID)
        except SweepInputError as exc:
            fail(str(exc), EXIT_USAGE)
        check_executor_options(executor, workers=workers, ray_address=ray_address)
        check_writable_folder(out_dir)
        if plot_dir:
            check_writable_folder(plot_dir)
        t0 = time.perf_counter()
        with make_executor(executor, workers=workers, ray_address=ray_address) as ex:
            result = run_sweep(spec, out_dir, ex, progress=True)
        wall = time.perf_counter() - t0
        plots = []
        if plot_dir:
            from ..experiments.plots import plot_sweep
            plots = plot_sweep(result, plot_dir)
    if style == "json":
        click.echo(result.to_json(), nl=False)
    else:
        click.echo(result.table().render(style))
    if style == "text":
        click.echo(f"{len(result.points)} points, {result.episodes} episodes each on {result.backend}, env seeds "
                   f"{result.env_seeds[0]}..{result.env_seeds[-1]}; {wall:.1f} s; wrote {Path(out_dir) / 'sweep.json'}"
                   + "".join(f", {p}" for p in plots))
    if result.failed:
        for p in result.failed:
            click.echo(f"error: point lambda={p.lam:g} max={p.max_mode} rounding={p.rounding} failed: {p.error}",
                       err=True)
        raise SystemExit(EXIT_INVALID)
