"""``qsnn finetune``: a thin shell over :func:`dsqn_sdk.finetune.finetune_weights`."""

from __future__ import annotations

import os

import click

from dsqn_sdk.atomic_write import check_output_path

from .errors import EXIT_USAGE, fail
from .params import MAX_EPISODES, backend_options_option, comma_list, episode_count
from .run_cmd import closed_loop_errors, require_available_backend


@click.command(name="finetune")
@click.argument("model")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="fine-tuned .qsnn (may be MODEL itself; written atomically)")
@click.option("--backend", default="emulator", show_default=True, help="registered backend to fine-tune on")
@click.option("--layers", help="layers whose weights move, e.g. 1 or 0,1 (default: the hidden layers)")
@click.option("--iterations", type=click.IntRange(min=1, max=MAX_EPISODES), default=40, show_default=True,
              help="evolution-strategy steps (each runs 2 x pairs candidates)")
@click.option("--pairs", type=click.IntRange(min=1, max=MAX_EPISODES), default=16, show_default=True,
              help="antithetic pairs of candidates per iteration")
@click.option("--episodes", type=episode_count(), default=100, show_default=True,
              help="greedy episodes per candidate per iteration (the same env seeds for all candidates)")
@click.option("--sigma", type=float, default=0.4, show_default=True,
              help="perturbation size, in integer weight steps")
@click.option("--lr", type=float, default=0.1, show_default=True, help="Adam step size, in integer weight steps")
@click.option("--select-every", type=click.IntRange(min=1, max=MAX_EPISODES), default=5, show_default=True,
              help="evaluate the current network on the selection set every N iterations")
@click.option("--select-episodes", type=episode_count(), default=200, show_default=True,
              help="episodes of the selection set (env seeds 6e9 + seed x 1e6 + i)")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="seed of the random directions, of the candidates' env seeds and of the selection set")
@click.option("--json", "as_json", is_flag=True, help="print the selections as JSON")
@backend_options_option
def finetune_cmd(model: str, output: str, backend: str, layers: str | None, iterations: int, pairs: int,
                 episodes: int, sigma: float, lr: float, select_every: int, select_episodes: int, seed: int,
                 as_json: bool, backend_options: dict[str, object]) -> None:
    """Fine-tune MODEL's int8 weights in closed loop on BACKEND (an evolution strategy) and keep the
    network that does best on a held-out selection set.

    MODEL is a .qsnn file or a shipped name. The run is recorded in the output's
    /provenance@tuning_json. Evaluate the result on fresh seeds with 'qsnn run'.
    """
    from ..atomic_write import check_writable_folder
    from ..finetune import FinetuneInputError, FinetuneSettings, finetune_weights
    from ..format import write_qsnn
    from ..runner import resolve_model

    layer_list = comma_list(layers, int, "--layers")
    settings = FinetuneSettings(layers=tuple(layer_list) if layer_list else None, iterations=iterations, pairs=pairs,
                                episodes=episodes, sigma=sigma, lr=lr, select_every=select_every,
                                select_episodes=select_episodes, seed=seed)

    def iteration_done(i, means) -> None:
        if not as_json:
            click.echo(f"  iteration {i}: candidates {means.mean():.2f} (best {means.max():.2f})", err=True)

    def selected(sel) -> None:
        if not as_json:
            click.echo(f"  selection set after iteration {sel.iteration}: {sel.mean_return:.2f}", err=True)

    with closed_loop_errors(backend):
        qmodel, _ = resolve_model(model)
        require_available_backend(backend)
        check_output_path(output)   # its folder must exist, as for every command's output file
        check_writable_folder(os.path.dirname(os.path.abspath(output)))
        try:
            result = finetune_weights(qmodel, backend, settings, backend_options=backend_options,
                                      on_iteration=iteration_done, on_selection=selected)
        except FinetuneInputError as exc:
            fail(str(exc), EXIT_USAGE)
        write_qsnn(result.model, output)
    start = result.selections[0]
    if as_json:
        from ..finetune import FinetuneReport, FinetuneSelection

        report = FinetuneReport(
            model=model, output=output, backend=backend,
            selections=[FinetuneSelection(iteration=s.iteration, mean_return=s.mean_return) for s in result.selections],
            chosen_iteration=result.chosen.iteration, input_mean_return=start.mean_return,
            chosen_mean_return=result.chosen.mean_return, record=result.record)
        click.echo(report.model_dump_json(indent=2, exclude_none=True))
        return
    if result.chosen.iteration == 0:
        click.echo(f"no iteration beat the input on the selection set ({start.mean_return:g}); "
                   "the output has the input's weights")
    else:
        click.echo(f"chose iteration {result.chosen.iteration}: selection mean {result.chosen.mean_return:g} "
                   f"(input {start.mean_return:g}); the selection set is part of the choice, so evaluate on "
                   "fresh seeds with 'qsnn run'")
    click.echo(f"wrote {output}")
