"""Energy probes: labelled estimates, the RAPL counter (on a fake sysfs tree), window rules,
and the SpiNNaker2 model against the paper-calibration anchors."""

from __future__ import annotations

import pytest

from dsqn_sdk.energy import (
    E_NEURON_J,
    E_SYN_J,
    MIN_WINDOW_S,
    P_DYN_PAPER_W,
    P_STATIC_W,
    EnergyCounter,
    EnergyEstimate,
    EnergyWindow,
    NvmlCounter,
    RaplCounter,
    counter_delta,
    minimum_window_s,
    spinnaker2_model_energy,
)


class FakeClock:
    """A clock the test advances by hand: no real time is measured."""

    def __init__(self) -> None:
        self.ns = 1_000_000

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += int(seconds * 1e9)


def make_zone(root, name, label, energy_uj, max_range_uj=262_143_328_850):
    zone = root / name
    zone.mkdir()
    (zone / "name").write_text(label + "\n")
    (zone / "energy_uj").write_text(f"{energy_uj}\n")
    (zone / "max_energy_range_uj").write_text(f"{max_range_uj}\n")
    return zone


def set_energy(zone, energy_uj):
    (zone / "energy_uj").write_text(f"{energy_uj}\n")


# ----------------------------------------------------------------------------- EnergyEstimate
def test_estimate_value_must_match_kind():
    with pytest.raises(ValueError):
        EnergyEstimate(value=0.0, kind="unavailable", method="m", source="s")
    with pytest.raises(ValueError):
        EnergyEstimate(value=None, kind="measured", method="m", source="s")
    est = EnergyEstimate.unavailable("m", "no sensor")
    assert est.value is None and est.kind == "unavailable" and est.source == "no sensor"


# ----------------------------------------------------------------------------- counter arithmetic
def test_counter_delta_without_and_with_one_wrap():
    assert counter_delta(100, 250, 1000) == 150
    # counter went 900 -> (wrap at 1000) -> 50: 100 + 50 = 150 units
    assert counter_delta(900, 50, 1000) == 150


def test_minimum_window_is_floor_or_ten_update_periods():
    assert minimum_window_s(1e-3) == MIN_WINDOW_S
    assert minimum_window_s(0.5) == pytest.approx(5.0)
    assert minimum_window_s(None) == MIN_WINDOW_S


# ----------------------------------------------------------------------------- RAPL on a fake sysfs
def test_rapl_absent_powercap_is_unavailable_with_reason(tmp_path):
    counter = RaplCounter(tmp_path / "powercap")
    ok, reason = counter.availability()
    assert not ok and "no " in reason and "powercap" in reason
    window = EnergyWindow(counter, clock_ns=FakeClock())
    window.start()
    est = window.stop()
    assert est.kind == "unavailable" and est.value is None and "powercap" in est.source


def test_rapl_on_this_machine_reports_a_reason_not_a_number():
    est = EnergyWindow(RaplCounter()).start().stop()
    # whatever the host, a sub-second window is never a measured figure
    assert est.kind == "unavailable" and est.value is None and est.source


def test_rapl_measures_package_zones_only_and_handles_wrap(tmp_path):
    root = tmp_path / "powercap"
    root.mkdir()
    pkg0 = make_zone(root, "intel-rapl:0", "package-0", 5_000_000, max_range_uj=10_000_000)
    pkg1 = make_zone(root, "intel-rapl:1", "package-1", 1_000_000, max_range_uj=10_000_000)
    core = make_zone(root, "intel-rapl:0:0", "core", 7_000)
    psys = make_zone(root, "intel-rapl:2", "psys", 3_000)
    counter = RaplCounter(root)
    assert counter.availability() == (True, "")
    assert [z.name for z in counter.zones()] == ["intel-rapl:0", "intel-rapl:1"]

    clock = FakeClock()
    window = EnergyWindow(counter, clock_ns=clock).start()
    clock.advance(2.0)
    set_energy(pkg0, 1_500_000)    # 5 J -> wrap at 10 J -> 1.5 J: +6.5 J
    set_energy(pkg1, 1_750_000)                            # +0.75 J
    set_energy(core, 9_999_999)                            # overlaps package-0: must not be added
    set_energy(psys, 99_999_999)                           # contains the packages: must not be added
    est = window.stop()
    assert est.kind == "measured"
    assert est.value == pytest.approx(6.5 + 0.75)


def test_rapl_refuses_a_window_shorter_than_the_minimum(tmp_path):
    root = tmp_path / "powercap"
    root.mkdir()
    pkg = make_zone(root, "intel-rapl:0", "package-0", 0)
    clock = FakeClock()
    window = EnergyWindow(RaplCounter(root), clock_ns=clock).start()
    clock.advance(0.5)
    set_energy(pkg, 10_000_000)
    est = window.stop()
    assert est.kind == "unavailable" and est.value is None
    assert "shorter than" in est.source and "1 s" in est.source


def test_rapl_permission_error_names_the_cve(tmp_path, monkeypatch):
    root = tmp_path / "powercap"
    root.mkdir()
    zone = make_zone(root, "intel-rapl:0", "package-0", 0)
    real_read_text = type(zone).read_text

    def deny(self, *a, **k):
        if self.name == "energy_uj":
            raise PermissionError(13, "Permission denied")
        return real_read_text(self, *a, **k)

    monkeypatch.setattr(type(zone), "read_text", deny)
    ok, reason = RaplCounter(root).availability()
    assert not ok and "CVE-2020-8694" in reason


def test_window_uses_the_counters_update_period(tmp_path):
    class SlowCounter(EnergyCounter):
        name = method = "slow"
        update_period_s = 0.5   # -> minimum window 5 s

        def availability(self):
            return True, ""

        def read(self):
            return 0

        def joules_between(self, a, b):
            return 1.0

    clock = FakeClock()
    window = EnergyWindow(SlowCounter(), clock_ns=clock).start()
    clock.advance(4.0)
    assert window.stop().kind == "unavailable"
    window = EnergyWindow(SlowCounter(), clock_ns=clock).start()
    clock.advance(6.0)
    est = window.stop()
    assert est.kind == "measured" and est.value == 1.0


def test_nvml_without_bindings_is_unavailable_with_reason():
    try:
        import pynvml  # noqa: F401
    except ImportError:
        ok, reason = NvmlCounter().availability()
        assert not ok and "nvidia-ml-py" in reason
    else:
        pytest.skip("nvidia-ml-py installed here")


# ----------------------------------------------------------------------------- SpiNNaker2 model
def test_spinnaker2_model_terms_are_the_documented_formula():
    ops, paper = spinnaker2_model_energy(1000, 200, 0.013, sim_time_s=0.010)
    assert ops.kind == paper.kind == "modelled"
    assert ops.value == pytest.approx(1000 * 0.45e-9 + 200 * 2.19e-9 + 0.075 * 0.013, rel=1e-12)
    assert paper.value == pytest.approx(0.334 * (0.010 + 0.010), rel=1e-12)  # host round trip + T_sim x tick
    _, four = spinnaker2_model_energy(4000, 800, 4 * 0.013, sim_time_s=4 * 0.010, inferences=4)
    assert four.value == pytest.approx(4 * paper.value, rel=1e-12)
    assert (E_SYN_J, E_NEURON_J, P_STATIC_W, P_DYN_PAPER_W) == (0.45e-9, 2.19e-9, 0.075, 0.334)


def test_paper_calibrated_figure_reproduces_the_papers_table():
    """Arfa, Vogginger, Mayr 2025, latency/power/energy table.

    Chip time alone for CartPole T=10 at 1 ms ticks is 10 ms -> 0.334 W x 10 ms. The paper's
    latency is t_model = 10 ms host I/O + T x 1 ms (20 ms CartPole, 30 ms Acrobot); over that
    time the figure must match the paper's 6 mJ / 10 mJ. Tolerance +-15 %: the table prints
    energies rounded to whole mJ (6 mJ stands for 0.335 W x 20 ms = 6.7 mJ, 11 % apart) and the
    0.334 W constant is the mean of the two rows' powers.
    """
    _, cartpole = spinnaker2_model_energy(8_960, 1_300, 13 * 1e-3, sim_time_s=10 * 1e-3)
    _, acrobot = spinnaker2_model_energy(268_288, 10_300, 23 * 1e-3, sim_time_s=20 * 1e-3)
    assert cartpole.value == pytest.approx(6e-3, rel=0.15)
    assert acrobot.value == pytest.approx(10e-3, rel=0.15)


def test_operation_term_is_a_tiny_share_of_the_paper_figure():
    """Per-op energy ~6.9 uJ (CartPole) and ~143 uJ (Acrobot), 0.1 % and 1.4 % of the
    paper-calibrated figure. chip_time_s=0 isolates the per-operation terms."""
    ops_cp, _ = spinnaker2_model_energy(8_960, 1_300, 0.0)
    ops_ac, _ = spinnaker2_model_energy(268_288, 10_300, 0.0)
    assert ops_cp.value == pytest.approx(6.9e-6, rel=0.02)
    assert ops_ac.value == pytest.approx(143e-6, rel=0.01)
    _, cal_cp = spinnaker2_model_energy(8_960, 1_300, 0.0, sim_time_s=0.010)
    _, cal_ac = spinnaker2_model_energy(268_288, 10_300, 0.0, sim_time_s=0.020)
    assert ops_cp.value / cal_cp.value == pytest.approx(0.001, abs=0.0005)
    assert ops_ac.value / cal_ac.value == pytest.approx(0.014, abs=0.001)


def fake_pynvml(monkeypatch, supported=True):
    import types

    mod = types.ModuleType("pynvml")
    state = {"mj": 1_000}

    class NVMLError_NotSupported(Exception):
        pass

    def total_energy(handle):
        if not supported:
            raise NVMLError_NotSupported("Not Supported")
        return state["mj"]

    mod.nvmlInit = lambda: None
    mod.nvmlDeviceGetHandleByIndex = lambda i: f"gpu{i}"
    mod.nvmlDeviceGetTotalEnergyConsumption = total_energy
    monkeypatch.setitem(__import__("sys").modules, "pynvml", mod)
    return state


def test_nvml_counter_measures_millijoules_over_a_long_window(monkeypatch):
    state = fake_pynvml(monkeypatch)
    clock = FakeClock()
    window = EnergyWindow(NvmlCounter(), clock_ns=clock).start()
    assert window.min_window_s == pytest.approx(1.0)  # max(1 s, 10 x 100 ms)
    state["mj"] += 2_500
    clock.advance(1.5)
    est = window.stop()
    assert est.kind == "measured" and est.value == pytest.approx(2.5) and "nvml" in est.source


def test_nvml_counter_refuses_short_windows_and_unsupported_gpus(monkeypatch):
    state = fake_pynvml(monkeypatch)
    clock = FakeClock()
    window = EnergyWindow(NvmlCounter(), clock_ns=clock).start()
    state["mj"] += 40
    clock.advance(0.05)
    assert window.stop().kind == "unavailable"
    fake_pynvml(monkeypatch, supported=False)
    ok, reason = NvmlCounter().availability()
    assert not ok and "NotSupported" in reason


def test_sustained_energy_divides_a_long_window_by_the_calls(tmp_path):
    from dsqn_sdk.energy import sustained_energy

    root = tmp_path / "powercap"
    root.mkdir()
    zone = make_zone(root, "intel-rapl:0", "package-0", 0)
    clock = FakeClock()
    calls = []

    def one_inference():  # each call "takes" 0.5 s and 0.2 J
        calls.append(1)
        clock.advance(0.5)
        set_energy(zone, 200_000 * len(calls))

    est = sustained_energy(one_inference, RaplCounter(root), min_seconds=5.0, clock_ns=clock)
    assert len(calls) == 10
    assert est.kind == "measured" and est.value == pytest.approx(0.2) and "10 calls" in est.source


def test_sustained_energy_is_unavailable_when_the_counter_is(tmp_path):
    from dsqn_sdk.energy import sustained_energy

    clock = FakeClock()
    est = sustained_energy(lambda: clock.advance(1.0), RaplCounter(tmp_path / "none"), min_seconds=2,
                           clock_ns=clock)
    assert est.kind == "unavailable" and "powercap" in est.source
