"""``qsnn bench``: a thin shell over :func:`dsqn_sdk.platform_table.run_bench` (the platform table)."""

from __future__ import annotations

import click

from .errors import EXIT_INVALID, EXIT_USAGE, fail
from .experiment_opts import experiment_errors, output_style, style_options
from .params import FiniteFloat, backend_options_option, episode_count, per_backend_options


@click.command(name="bench")
@click.argument("model")
@click.option("--backends", default="emulator,torch", show_default=True,
              help="comma-separated registered backends, e.g. emulator,torch,spinnaker2")
@click.option("--episodes", type=episode_count(), default=10, show_default=True,
              help="greedy episodes per backend, env seeds seed..seed+episodes-1")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="episode i uses env seed seed + i on every backend")
@click.option("--warmup", type=episode_count(0), default=50, show_default=True,
              help="untimed inferences before the timed episodes")
@click.option("--energy-window", "window_s", type=FiniteFloat(min=0, min_open=True), default=2.0,
              show_default=True, help="seconds of sustained replay (and of idle baseline) for host energy; at least "
                                      "the counter's minimum window is used")
@click.option("--core-power", "core_power_w", type=FiniteFloat(min=0, min_open=True), default=10.0,
              show_default=True, help="watts per busy CPU core for the modelled host figure (CPU s x this)")
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False),
              help="folder for journal.jsonl and bench.json (an interrupted bench then resumes)")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False),
              help="write bench_latency.png and bench_energy.png (log-scale bars) into this folder")
@style_options
@backend_options_option
def bench_cmd(model: str, backends: str, episodes: int, seed: int, warmup: int, window_s: float,
              core_power_w: float, out_dir: str | None, plot_dir: str | None, as_json: bool, markdown: bool,
              as_csv: bool, backend_options: dict[str, object]) -> None:
    """Reward, latency and energy of MODEL on each backend, with ratios (the paper's platform table).

    MODEL is a .qsnn file or a shipped name; --backend-opt takes BACKEND.KEY=VALUE (e.g.
    spinnaker2.eth_ip=192.168.1.2). Energy is labelled measured (NVML/RAPL over a
    sustained replay minus an idle baseline), modelled (CPU seconds x --core-power; the SpiNNaker2
    chip model) or unavailable with the reason.
    """
    from ..atomic_write import check_writable_folder
    from ..platform_table import BenchInputError, check_bench_inputs, plot_bench, run_bench

    style = output_style(as_json, markdown, as_csv)
    names = [b.strip() for b in backends.split(",") if b.strip()]
    with experiment_errors():
        per_backend = per_backend_options(backend_options, names)
        try:
            check_bench_inputs(names, episodes, warmup, window_s, core_power_w, per_backend)
        except BenchInputError as exc:
            fail(str(exc), EXIT_USAGE)
        for folder in filter(None, (out_dir, plot_dir)):
            check_writable_folder(folder)
        report = run_bench(model, names, episodes=episodes, seed=seed, warmup=warmup, window_s=window_s,
                           core_power_w=core_power_w, out_dir=out_dir, progress=True, backend_options=per_backend)
        plots = plot_bench(report, plot_dir) if plot_dir else []
    if style == "json":
        click.echo(report.to_json(), nl=False)
    else:
        click.echo(report.table().render(style))
        if report.ratios:
            click.echo("")
            click.echo(report.ratio_table().render(style))
    if style == "text":
        load = report.machine["load_average_1_5_15"]
        click.echo(f"\n{report.model} ({report.env_id}), {report.episodes} episodes, env seeds "
                   f"{report.env_seeds[0]}..{report.env_seeds[-1]}; {report.machine['cpu']}, "
                   f"{report.machine['cpu_count']} CPUs, load {load[0]:.2f}")
        for row in report.rows:
            for fig in row.energy[1:2]:
                if fig.per_inference.kind == "unavailable":
                    click.echo(f"{row.backend}: {fig.role} energy unavailable: {fig.per_inference.source}")
        for path in plots:
            click.echo(f"wrote {path}")
    if report.failed:
        for row in report.failed:
            click.echo(f"error: backend {row.backend} failed: {row.error}", err=True)
        raise SystemExit(EXIT_INVALID)
