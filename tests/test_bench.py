"""qsnn bench: labelled figures per backend, sustained-window energy, the SpiNNaker2 paper check."""

from __future__ import annotations

import dataclasses
import json

import fake_spinnaker2
import pytest
from click.testing import CliRunner

from dsqn_backends.emulator import EmulatorBackend
from dsqn_sdk.cli.main import cli
from dsqn_sdk.energy import EnergyCounter, RaplCounter
from dsqn_sdk.models import shipped_model_path
from dsqn_sdk.platform_table import BenchInputError, run_bench, sustained_measurement


class FakeClock:
    def __init__(self) -> None:
        self.ns = 5_000_000

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += int(round(seconds * 1e9))


class FakeCounter(EnergyCounter):
    """A cumulative joule counter that the test drives: power_w flows while the fake clock advances."""

    name = "fake"
    method = "fake-counter"
    update_period_s = 0.1  # minimum window max(1 s, 10 x 0.1 s) = 1 s

    def __init__(self, clock: FakeClock) -> None:
        self.clock, self.joules = clock, 0.0

    def availability(self):
        return True, ""

    def read(self):
        return self.joules

    def joules_between(self, start, end):
        return end - start

    def run(self, seconds: float, power_w: float) -> None:
        self.clock.advance(seconds)
        self.joules += seconds * power_w


def test_sustained_window_gives_a_measured_figure_with_the_idle_baseline_subtracted():
    clock = FakeClock()
    counter = FakeCounter(clock)
    cpu = {"s": 0.0}

    def inference():  # 0.1 s at 30 W: 3 J each, of which the 5 W idle draw is 0.5 J
        counter.run(0.1, 30.0)
        cpu["s"] += 0.08

    m = sustained_measurement(inference, counter, window_s=1.5, core_power_w=10.0, clock_ns=clock,
                              cpu_clock=lambda: cpu["s"], idle=lambda s: counter.run(s, 5.0))
    assert m.calls == 15 and m.active_s == pytest.approx(1.5)
    assert m.energy_per_call.kind == "measured" and m.energy_per_call.value == pytest.approx(2.5)
    assert m.idle_power.value == pytest.approx(5.0) and m.dynamic_power.value == pytest.approx(25.0)
    assert "idle baseline" in m.energy_per_call.source
    assert m.cpu_energy_per_call.kind == "modelled" and m.cpu_energy_per_call.value == pytest.approx(0.8)


def test_a_window_shorter_than_the_counters_minimum_is_unavailable_not_zero():
    clock = FakeClock()
    counter = FakeCounter(clock)
    # the active loop stretches to the 1 s minimum, but the idle baseline comes back after 0.2 s
    m = sustained_measurement(lambda: counter.run(0.25, 30.0), counter, window_s=0.1, clock_ns=clock,
                              cpu_clock=lambda: 0.0, idle=lambda s: counter.run(0.2, 5.0))
    assert m.active_s == pytest.approx(1.0)
    assert m.energy_per_call.kind == "unavailable" and m.energy_per_call.value is None
    assert "shorter than the 1 s minimum" in m.energy_per_call.source
    assert m.dynamic_power.value is None and m.dynamic_power.kind == "unavailable"


def test_a_missing_counter_is_unavailable_with_the_reason_and_a_labelled_cpu_model_beside_it(tmp_path):
    clock = FakeClock()
    cpu = {"s": 0.0}

    def inference():
        clock.advance(0.5)
        cpu["s"] += 0.5

    m = sustained_measurement(inference, RaplCounter(tmp_path / "none"), window_s=1.0, core_power_w=7.0,
                              clock_ns=clock, cpu_clock=lambda: cpu["s"], idle=lambda s: None)
    assert m.energy_per_call.kind == "unavailable" and "powercap" in m.energy_per_call.source
    assert m.cpu_energy_per_call.kind == "modelled" and m.cpu_energy_per_call.value == pytest.approx(3.5)
    assert "7 W per core" in m.cpu_energy_per_call.source


def _figures(row):
    yield from (row.latency.per_inference_median, row.latency.per_inference_p95, row.latency.per_episode)
    for e in row.energy:
        yield from (e.per_inference, e.per_episode, e.power)


def test_bench_rows_are_labelled_never_zero_and_carry_what_reproduces_them(tmp_path):
    report = run_bench("cartpole", ["emulator", "torch"], episodes=2, warmup=5, window_s=0.3, out_dir=tmp_path)
    assert [r.backend for r in report.rows] == ["emulator", "torch"] and report.env_seeds == [0, 1]
    for row in report.rows:
        assert row.status == "ok" and row.reward_mean == 200 and len(row.rewards) == 2
        for fig in _figures(row):
            assert fig.kind in ("measured", "modelled", "unavailable") and fig.method
            assert (fig.value is None) == (fig.kind == "unavailable") and fig.value != 0
        assert row.headline.role == "headline"
        prov = row.provenance
        for key in ("model_sha256", "versions", "device", "threads", "load_average_1_5_15", "env_seeds", "seed",
                    "episodes", "warmup", "energy_window_s", "core_power_w", "command"):
            assert key in prov
        assert prov["model_sha256"] == report.model_sha256 and "dsqn-sdk" in prov["versions"]
    assert {(q.metric, q.backend) for q in report.ratios} == {
        ("latency per inference (median)", "torch"), ("energy per inference (headline)", "torch")}
    saved = json.loads((tmp_path / "bench.json").read_text())
    assert saved["rows"][1]["provenance"]["backend"] == "torch"


def test_unknown_and_unavailable_backends_are_named_before_anything_runs(tmp_path):
    with pytest.raises(BenchInputError) as err:
        run_bench("cartpole", ["emulator", "nosuch", "spinnaker2"], out_dir=tmp_path / "o")
    assert "unknown backend 'nosuch'" in str(err.value) and "py-spinnaker2 is not installed" in str(err.value)
    assert not (tmp_path / "o").exists()
    res = CliRunner().invoke(cli, ["bench", "cartpole", "--backends", "nosuch"])
    assert res.exit_code == 2 and res.output.startswith("error: unknown backend 'nosuch'")


def s2_model(tmp_path, name: str) -> str:
    from dsqn_converters import convert_checkpoint
    from dsqn_sdk.format import write_qsnn

    model, _, _ = convert_checkpoint(shipped_model_path(name).with_suffix(".pt"), timing_mode="spinnaker2")
    path = tmp_path / f"{name}-spinnaker2.qsnn"
    write_qsnn(model, path)
    return str(path)


@pytest.mark.parametrize("task, paper_j, paper_s", [
    ("cartpole", 6e-3, 0.020),
    pytest.param("acrobot", 10e-3, 0.030, marks=pytest.mark.slow),
])
def test_spinnaker2_row_reproduces_the_papers_energy_per_inference(tmp_path, monkeypatch, task, paper_j, paper_s):
    """Arfa, Vogginger, Mayr 2025: 6 mJ / 0.020 s per CartPole inference, 10 mJ / 0.030 s Acrobot (+-15 %)."""
    fake_spinnaker2.install(monkeypatch)
    report = run_bench(s2_model(tmp_path, task), ["spinnaker2"], episodes=1, warmup=1)
    row = report.rows[0]
    assert row.status == "ok", row.error
    head = row.headline
    assert head.per_inference.kind == "modelled" and "paper-calibrated" in head.per_inference.method
    assert head.per_inference.value == pytest.approx(paper_j, rel=0.15)
    assert row.latency.modelled_per_inference.value == pytest.approx(paper_s)
    assert head.power.value == pytest.approx(0.334)
    assert "py-spinnaker2" in row.provenance["device"]


class ChipBackend(EmulatorBackend):
    """A third-party chip backend: the emulator's numbers, declared as a device's own energy model."""

    name = "thirdpartychip"

    @property
    def capabilities(self):
        return dataclasses.replace(super().capabilities, device_energy=True)

    def platform_description(self) -> str:
        return "ThirdPartyChip board 7 (driver 0.1)"


def test_a_third_party_backend_declaring_device_energy_gets_the_device_treatment(monkeypatch):
    """Capabilities(device_energy=True) and platform_description(), not the name 'spinnaker2', decide:
    the backend's reported energy is the headline, no host replay, a modelled latency, its own device."""
    from importlib.metadata import EntryPoint

    import dsqn_sdk.registry as registry

    listed = registry.entry_points
    ours = EntryPoint(name=ChipBackend.name, value=f"{__name__}:ChipBackend", group=registry.GROUP)
    monkeypatch.setattr(registry, "entry_points", lambda group: [*listed(group=group), ours])
    row = run_bench("cartpole", [ChipBackend.name], episodes=1, warmup=1, window_s=0.2).rows[0]
    assert row.status == "ok", row.error
    assert [f.role for f in row.energy] == ["headline"] + ["reported by the backend"] * (len(row.energy) - 1)
    assert row.headline.per_inference.kind == "modelled" and row.headline.power.unit == "W"
    assert row.provenance["device"] == "ThirdPartyChip board 7 (driver 0.1)"
    assert row.provenance["replayed_inferences"] == 0
    assert row.latency.modelled_per_inference is not None
    plain = run_bench("cartpole", ["emulator"], episodes=1, warmup=1, window_s=0.2).rows[0]
    roles = [f.role for f in plain.energy]  # the host's measured and modelled figures, one the headline
    assert roles[0] == "headline" and len({"measured", "host model"} & set(roles[1:])) == 1
    assert plain.latency.modelled_per_inference is None and "(host CPU)" in plain.provenance["device"]


def test_cli_outputs_csv_markdown_json_and_log_scale_plots(tmp_path):
    base = ["bench", "cartpole", "--backends", "emulator", "--episodes", "1", "--warmup", "1", "--energy-window",
            "0.2"]
    runner = CliRunner()
    res = runner.invoke(cli, [*base, "--csv", "--plot", str(tmp_path / "plots")])
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith('backend,reward,"latency/inf (median, p95)",latency/episode,')
    assert "modelled: process CPU time x per-core power" in res.stdout
    for name in ("bench_latency.png", "bench_energy.png"):
        assert (tmp_path / "plots" / name).read_bytes()[:4] == b"\x89PNG"
    md = runner.invoke(cli, [*base, "--markdown"])
    assert md.exit_code == 0 and md.stdout.startswith("| backend | reward |")
    doc = json.loads(runner.invoke(cli, [*base, "--json"]).stdout)
    assert doc["rows"][0]["energy"][0]["role"] == "headline"
    assert runner.invoke(cli, [*base, "--json", "--csv"]).exit_code == 2
