"""The figures: Figures returned, the decision visible in the readout panel, readable rate maps, saving."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from dsqn_sdk.figures import PNG_DPI, parse_formats, pyplot, save_figure
from dsqn_sdk.runner.plots import decision_signal, plot_output_voltage, plot_run, plot_spike_activity, rate_map
from dsqn_sdk.runner.traces import EpisodeTrace, RunTraces


def _traces(n_actions: int, hidden: int = 256, steps: int = 30, ticks: int = 5, offset: float = -10_000.0):
    rng = np.random.default_rng(0)
    ep = EpisodeTrace(index=0, env_seed=7)
    for s in range(steps):
        trace = offset + np.cumsum(rng.normal(size=(ticks, n_actions)), axis=0)
        spikes = [rng.random((ticks, 8)) < 0.3, rng.random((ticks, hidden)) < np.linspace(0, 0.6, hidden)]
        ep.add_step(rng.random(4), int(np.argmax(trace[-1])), trace[-1], trace, [a.astype(np.uint8) for a in spikes])
        ep.add_reward(-1.0)
    attrs = {"env_id": "Test-v0", "tick_s": 1e-3, "layer_names": ["input", "hidden_1"],
             "action_labels": [f"a{i}" for i in range(n_actions)]}
    return RunTraces(attrs=attrs, episodes=[ep])


def test_two_readouts_plot_their_difference_whose_sign_is_the_decision():
    trace = np.array([[[5.0, 7.0], [9.0, 4.0]]])  # (1 step, 2 ticks, 2 actions)
    signal, label = decision_signal(trace)
    np.testing.assert_array_equal(signal[..., 0], [[2.0, -5.0]])
    assert "readout 1 - readout 0" == label


def test_more_readouts_are_centred_per_tick_so_a_common_offset_vanishes():
    trace = np.array([[[-10_000.0, -10_003.0, -9_994.0]]])
    signal, _ = decision_signal(trace)
    np.testing.assert_allclose(signal[0, 0], [-1.0, -4.0, 5.0])  # mean -9,999
    assert np.argmax(signal[0, 0]) == np.argmax(trace[0, 0])  # the argmax (the decision) is unchanged


def test_voltage_figure_is_on_the_scale_of_the_decision_not_the_offset():
    traces = _traces(3)
    fig = plot_output_voltage(traces, traces.episodes[0])
    assert isinstance(fig, Figure)
    low, high = fig.axes[0].get_ylim()
    assert high - low < 100 and low > -100   # the -10,000 offset is gone
    pyplot().close(fig)


def test_rate_map_sorts_neurons_by_activity_and_counts_per_step():
    spikes = np.zeros((2, 4, 3), np.uint8)   # (steps, ticks, neurons)
    spikes[:, :, 2] = 1
    spikes[0, :2, 0] = 1
    counts, order = rate_map(spikes)
    assert list(order) == [2, 0, 1]
    np.testing.assert_array_equal(counts, [[4, 4], [2, 0], [0, 0]])


def test_spike_figure_shows_256_neurons_as_a_rate_map():
    traces = _traces(2, hidden=256)
    fig = plot_spike_activity(traces, traces.episodes[0])
    images = [im for ax in fig.axes for im in ax.get_images()]
    assert len(images) == 2 and images[1].get_array().shape == (256, 30)
    pyplot().close(fig)


def test_plot_run_returns_figures_and_saves_each_format(tmp_path):
    figures = plot_run(_traces(2), tmp_path, formats=("png", "svg", "pdf"))
    assert set(figures) == {"output_voltage", "spike_activity"} and all(isinstance(f, Figure)
                                                                        for f in figures.values())
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(f"{n}.{e}" for n in figures for e in ("png", "svg", "pdf"))
    assert "<text" in (tmp_path / "output_voltage.svg").read_text() or "font" in (tmp_path / "output_voltage.svg").read_text()
    for fig in figures.values():
        pyplot().close(fig)


def test_single_figures_save_when_given_a_path(tmp_path):
    traces = _traces(2, hidden=16)
    fig = plot_spike_activity(traces, traces.episodes[0], tmp_path / "spikes.png", formats=["png", "pdf"])
    assert isinstance(fig, Figure)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spikes.pdf", "spikes.png"]
    pyplot().close(fig)


def test_png_is_written_at_200_dpi(tmp_path):
    plt = pyplot()
    fig = plt.figure(figsize=(2, 1))
    fig.add_subplot().plot([0, 1])
    (path,) = save_figure(fig, tmp_path / "x", ["png"])
    plt.close(fig)
    data = path.read_bytes()
    idx = data.index(b"pHYs")
    ppm = int.from_bytes(data[idx + 4:idx + 8], "big")
    assert PNG_DPI == 200 and round(ppm * 0.0254) == 200


def test_unknown_format_is_refused():
    assert parse_formats("PNG, pdf") == ("png", "pdf")
    with pytest.raises(ValueError, match="gif"):
        parse_formats("png,gif")


def test_weight_histograms_return_figures():
    from dsqn_converters import convert_checkpoint
    from dsqn_converters.weight_plots import weight_histogram_figures
    from dsqn_sdk.models import shipped_model_path

    model, report, net = convert_checkpoint(shipped_model_path("cartpole").with_suffix(".pt"))
    figures = weight_histogram_figures(net, model, report.layers)
    assert len(figures) == 3 and all(isinstance(f, Figure) for f in figures.values())
    for fig in figures.values():
        pyplot().close(fig)
