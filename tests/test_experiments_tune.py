"""qsnn tune on the experiment engine: the same search as tune_thresholds, resumable, any executor."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from dsqn_sdk.cli.main import cli
from dsqn_sdk.experiments import LocalExecutor, RayExecutor
from dsqn_sdk.experiments.tuning_jobs import tune_on_engine
from dsqn_sdk.format import read_qsnn
from dsqn_sdk.models import shipped_model_path
from dsqn_sdk.tuning import tune_thresholds, with_threshold_scale

QSNN = [sys.executable, "-c", "from dsqn_sdk.cli.main import cli; cli()"]
SCALES = [0.25, 0.5, 2.0]


@pytest.fixture(scope="module")
def detuned():
    """CartPole with layer 0 barely firing: the search has something to find."""
    return with_threshold_scale(read_qsnn(shipped_model_path("cartpole")), 0, 3.0)


def sweeps(records):
    return [(r.parameter, r.values, r.results, r.chosen, r.backend, r.note) for r in records]


def test_engine_tune_makes_the_same_choices_and_records_as_tune_thresholds(tmp_path, detuned):
    serial, serial_records = tune_thresholds(detuned, "emulator", scales=SCALES, episodes=2)
    tuned, records = tune_on_engine(detuned, "emulator", journal=tmp_path / "j.jsonl", scales=SCALES, episodes=2)
    assert sweeps(records) == sweeps(serial_records)
    assert records[0].chosen < 1  # the detuned layer was tuned back
    for a, b in zip(tuned.layers, serial.layers):
        assert (a.threshold == b.threshold).all()
    assert len((tmp_path / "j.jsonl").read_text().splitlines()) == 2 * 4  # 2 stages x (3 scales + 1)


@pytest.mark.slow
def test_local_one_and_two_workers_and_a_real_local_ray_give_identical_records(tmp_path, detuned):
    _, one = tune_on_engine(detuned, journal=tmp_path / "one.jsonl", scales=SCALES, episodes=2)
    with LocalExecutor(2) as two_workers:
        _, two = tune_on_engine(detuned, journal=tmp_path / "two.jsonl", scales=SCALES, episodes=2,
                                executor=two_workers)
    with RayExecutor(workers=2) as ray_ex:  # a local Ray with num_cpus=2, started here
        _, on_ray = tune_on_engine(detuned, journal=tmp_path / "ray.jsonl", scales=SCALES, episodes=2,
                                   executor=ray_ex)
    assert sweeps(one) == sweeps(two) == sweeps(on_ray)
    journals = [(tmp_path / f"{n}.jsonl").read_bytes() for n in ("one", "two", "ray")]
    assert journals[0] == journals[1] == journals[2]


def without_timestamps(path):
    model = read_qsnn(path)
    return [r.model_copy(update={"created_utc": ""}) for r in model.metadata.provenance.tuning], \
        [layer.threshold.tolist() for layer in model.layers]


def test_tune_killed_with_sigkill_midway_resumes_to_the_uninterrupted_journal_and_output(tmp_path, detuned):
    from dsqn_sdk.format import write_qsnn

    source = tmp_path / "detuned.qsnn"
    write_qsnn(detuned, source)

    def args(out):  # two workers, each a group of a stage's candidates; in the second stage the group of
        # the high scales (episodes of about 10 steps) finishes long before that of the low ones (200 steps)
        return ["tune", str(source), "-o", str(out), "--episodes", "5", "--workers", "2", "--json",
                "--scales", "0.3,0.5,0.7,0.9,5,6,7,8"]

    clean, killed = tmp_path / "clean.qsnn", tmp_path / "killed.qsnn"
    first = subprocess.run(QSNN + args(clean), capture_output=True, timeout=300)
    assert first.returncode == 0, first.stderr.decode()[-2000:]
    proc = subprocess.Popen(QSNN + args(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    journal = tmp_path / "killed.qsnn.journal.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and (not journal.exists() or journal.read_bytes().count(b"\n") < 10):
        time.sleep(0.005)  # killed in the second stage: the first (9 candidates) complete, one group done
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert 10 <= journal.read_bytes().count(b"\n") < 18 and not killed.exists()
    second = subprocess.run(QSNN + args(killed), capture_output=True, timeout=300)
    assert second.returncode == 0, second.stderr.decode()[-2000:]
    assert journal.read_bytes() == (tmp_path / "clean.qsnn.journal.jsonl").read_bytes()
    assert without_timestamps(killed) == without_timestamps(clean)


def test_cli_refuses_an_unwritable_output_folder_before_the_first_evaluation(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = CliRunner().invoke(cli, ["tune", "cartpole", "-o", str(blocker / "sub" / "tuned.qsnn")])
    # as for every command's output file: the folder must exist (exit 2, usage), and nothing is evaluated
    assert res.exit_code == 2 and res.output.startswith("error: output folder ") and "does not exist" in res.output
    assert "Traceback" not in res.output
    assert not list(tmp_path.glob("**/*.jsonl"))
    res = CliRunner().invoke(cli, ["tune", "cartpole", "-o", str(tmp_path)])
    assert res.exit_code == 2 and "is a directory" in res.output


def test_cli_plot_writes_one_panel_per_stage(tmp_path):
    res = CliRunner().invoke(cli, ["tune", "cartpole", "-o", str(tmp_path / "t.qsnn"), "--scales", "0.9",
                                   "--episodes", "1", "--plot", str(tmp_path / "plots")])
    assert res.exit_code == 0, res.output
    png = tmp_path / "plots" / "tuning.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("options,words", [({"engine": "fortran"}, "option engine='fortran'"),
                                           ({"threads": 2}, "has no option 'threads'")])
def test_a_bad_backend_option_is_refused_before_the_first_evaluation(tmp_path, options, words):
    from dsqn_sdk.tuning import TuningInputError

    journal = tmp_path / "t.journal.jsonl"
    with pytest.raises(TuningInputError, match=words):
        tune_on_engine("cartpole", "emulator", journal=journal, episodes=1, backend_options=options)
    assert not journal.exists()
    res = CliRunner().invoke(cli, ["tune", "cartpole", "-o", str(tmp_path / "t.qsnn"), "--episodes", "1",
                                   "--backend-opt", "engine=fortran"])
    assert res.exit_code == 2 and "option engine='fortran'" in res.output and "failed:" not in res.output
    assert not (tmp_path / "t.qsnn").exists()


def test_cli_reads_the_model_file_once(tmp_path, monkeypatch, detuned):
    """One parse of the file and one hash of its bytes: the tune's jobs (in this process) and the
    validation use the model already read, in every stage."""
    import importlib

    import dsqn_sdk.format
    import dsqn_sdk.input_files
    from dsqn_sdk.format import write_qsnn

    source = tmp_path / "detuned.qsnn"
    write_qsnn(detuned, source)
    for name in ("dsqn_sdk.cli.tune_cmd", "dsqn_sdk.experiments.tuning_jobs", "dsqn_sdk.runner.run"):
        importlib.import_module(name)
    calls: dict[str, list[str]] = {}
    originals = {"read_qsnn": dsqn_sdk.format.read_qsnn, "read_qsnn_isolated": dsqn_sdk.format.read_qsnn_isolated,
                 "file_sha256": dsqn_sdk.input_files.file_sha256}

    def counting(name, fn):
        def wrapper(path, *args, **kwargs):
            calls.setdefault(name, []).append(os.fspath(path))
            return fn(path, *args, **kwargs)
        return wrapper

    for module in [m for n, m in sys.modules.items() if n.startswith("dsqn_sdk") and m is not None]:
        for name, fn in originals.items():
            if getattr(module, name, None) is fn:  # every binding of a reader, wherever it was imported to
                monkeypatch.setattr(module, name, counting(name, fn))
    res = CliRunner().invoke(cli, ["tune", str(source), "-o", str(tmp_path / "t.qsnn"), "--scales", "0.5",
                                   "--episodes", "1", "--validate", "1", "--json"])
    assert res.exit_code == 0, res.output
    reads = [p for name in ("read_qsnn", "read_qsnn_isolated") for p in calls.get(name, []) if p == str(source)]
    assert len(reads) == 1, calls  # (the output is read back once by the atomic writer: not the input)
    assert [p for p in calls.get("file_sha256", []) if p == str(source)] == [str(source)], calls
