"""qsnn sweep: a lambda grid over the shipped CartPole checkpoint through the experiment engine."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from dsqn_sdk.cli.main import cli
from dsqn_sdk.experiments import LocalExecutor, RayExecutor, check_ray_address
from dsqn_sdk.experiments.sweep import SweepInputError, SweepSpec, run_sweep
from dsqn_sdk.format import read_qsnn
from dsqn_sdk.models import shipped_model_path

CHECKPOINT = str(shipped_model_path("cartpole").with_suffix(".pt"))
QSNN = [sys.executable, "-c", "from dsqn_sdk.cli.main import cli; cli()"]


def small(**kw) -> SweepSpec:
    kw.setdefault("lambdas", [1, 32])
    return SweepSpec(checkpoint=CHECKPOINT, episodes=3, agreement_observations=40, **kw)


def test_points_use_common_seeds_and_report_reward_agreement_and_clipping(tmp_path):
    result = run_sweep(small(max_modes=["per-layer", "global"]), tmp_path)
    assert [(p.lam, p.max_mode) for p in result.points] == [(1, "per-layer"), (32, "per-layer"), (1, "global"),
                                                           (32, "global")]
    assert result.env_seeds == [0, 1, 2]
    lam1, lam32 = result.points[0], result.points[1]
    # the shipped checkpoint was fine-tuned for lambda 1, per-layer max: it quantises without loss
    assert lam1.clipped_fraction == [0.0, 0.0, 0.0] and lam1.action_agreement == 1.0 and lam1.reward_mean == 200
    assert all(c > 0.5 for c in lam32.clipped_fraction) and lam32.action_agreement < 0.9
    assert lam1.reward_std == pytest.approx(0.0) and len(lam32.rewards) == 3
    for p in result.points:
        assert (tmp_path / p.qsnn).is_file()
    saved = json.loads((tmp_path / "sweep.json").read_text())
    assert saved["points"][1]["clipped_fraction"] == lam32.clipped_fraction


def test_a_point_that_does_not_convert_is_failed_with_the_reason_and_the_others_kept(tmp_path):
    result = run_sweep(small(lambdas=[1, 1e40]), tmp_path)
    ok, bad = result.points
    assert ok.status == "ok" and ok.reward_mean == 200
    assert bad.status == "failed" and "lambda 1e+40" in bad.error and "threshold" in bad.error


@pytest.mark.parametrize("lambdas, message", [([], "empty"), ([1, 0], "lambda 0 is not"), ([1, -2], "lambda -2"),
                                              ([2, 2], "twice")])
def test_bad_lambda_grids_are_refused_before_anything_runs(tmp_path, lambdas, message):
    with pytest.raises(SweepInputError, match=message):
        run_sweep(small(lambdas=lambdas), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_bad_input_is_one_line_and_exit_2_before_the_first_job(tmp_path):
    runner = CliRunner()
    cases = [(["--lambdas", "1,x"], "comma-separated"), (["--lambdas", "0"], "lambda 0 is not"),
             (["--lambdas", "1", "--backend", "nosuch"], "unknown backend 'nosuch'"),
             (["--lambdas", "1", "--max-modes", "median"], "unknown max mode 'median'")]
    for extra, message in cases:
        res = runner.invoke(cli, ["sweep", CHECKPOINT, "-o", str(tmp_path / "o"), *extra])
        assert res.exit_code == 2 and message in res.output, res.output
        assert "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_cli_a_checkpoint_that_does_not_load_is_one_line_and_exit_1(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    res = CliRunner().invoke(cli, ["sweep", str(junk), "--lambdas", "1", "-o", str(tmp_path / "o")])
    assert res.exit_code == 1 and res.output == f"error: {junk} is neither a torch checkpoint nor a .safetensors file\n"
    assert not (tmp_path / "o").exists()


def test_cli_refuses_an_output_folder_that_cannot_be_written(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    res = CliRunner().invoke(cli, ["sweep", CHECKPOINT, "--lambdas", "1", "-o", str(blocker / "out")])
    assert res.exit_code == 1 and res.output.startswith("error: ") and res.output.count("\n") == 1
    assert blocker.read_text() == "not a folder"


def test_cli_ray_address_that_does_not_answer_exits_1_and_writes_nothing(tmp_path):
    start = time.monotonic()
    res = CliRunner().invoke(cli, ["sweep", CHECKPOINT, "--lambdas", "1", "-o", str(tmp_path / "o"),
                                   "--executor", "ray", "--ray-address", "127.0.0.1:9"])
    assert res.exit_code == 1 and "Ray address 127.0.0.1:9 does not answer" in res.output, res.output
    assert time.monotonic() - start < 30
    assert not (tmp_path / "o" / "journal.jsonl").exists()


def sweep_args(out: Path) -> list[str]:
    return ["sweep", CHECKPOINT, "--lambdas", "1,3,8,32", "--episodes", "3", "--workers", "2", "-o", str(out),
            "--json"]


def test_sweep_killed_with_sigkill_midway_resumes_to_the_uninterrupted_journal_and_output(tmp_path):
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    first = subprocess.run(QSNN + sweep_args(clean), capture_output=True, timeout=300)
    assert first.returncode == 0, first.stderr.decode()[-2000:]
    proc = subprocess.Popen(QSNN + sweep_args(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    journal = killed / "journal.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and (not journal.exists() or journal.read_bytes().count(b"\n") < 2):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert journal.read_bytes().count(b"\n") < 4 and not (killed / "sweep.json").exists()
    second = subprocess.run(QSNN + sweep_args(killed), capture_output=True, timeout=300)
    assert second.returncode == 0, second.stderr.decode()[-2000:]
    assert journal.read_bytes() == (clean / "journal.jsonl").read_bytes()
    assert (killed / "sweep.json").read_bytes() == (clean / "sweep.json").read_bytes()
    assert second.stdout == first.stdout


@pytest.mark.slow
def test_local_one_and_two_workers_and_a_real_local_ray_give_identical_records(tmp_path):
    spec = small(lambdas=[1, 3, 32])
    one = run_sweep(spec, tmp_path / "one", LocalExecutor(1))
    with LocalExecutor(2) as two_workers:
        two = run_sweep(spec, tmp_path / "two", two_workers)
    with RayExecutor(workers=2) as ray_ex:  # a local Ray with num_cpus=2, started here
        import ray

        check_ray_address(ray.get_runtime_context().gcs_address)  # a live Ray answers the address check
        on_ray = run_sweep(spec, tmp_path / "ray", ray_ex)
    assert one == two == on_ray
    journals = [(tmp_path / d / "journal.jsonl").read_bytes() for d in ("one", "two", "ray")]
    assert journals[0] == journals[1] == journals[2]


def test_cli_table_styles_and_plots(tmp_path):
    base = ["sweep", CHECKPOINT, "--lambdas", "1,3", "--max-modes", "per-layer,global", "--episodes", "2", "-o",
            str(tmp_path / "o")]
    runner = CliRunner()
    res = runner.invoke(cli, [*base, "--csv", "--plot", str(tmp_path / "plots")])
    assert res.exit_code == 0, res.output
    lines = res.stdout.splitlines()
    assert lines[0].startswith("lambda,max,rounding,tuned,reward mean,reward std,agreement,clipped fcs.0")
    assert len(lines) == 5
    for name in ("sweep_reward.png", "sweep_clipping.png"):
        assert (tmp_path / "plots" / name).read_bytes()[:4] == b"\x89PNG"
    md = runner.invoke(cli, [*base, "--markdown"])  # resumed: every point is in the journal already
    assert md.exit_code == 0 and md.stdout.startswith("| lambda | max |")


def test_tune_at_a_point_tunes_every_hidden_layer_on_seeds_apart_from_the_evaluation(tmp_path):
    result = run_sweep(small(lambdas=[3], tune=True, tune_episodes=1), tmp_path)
    (point,) = result.points
    assert point.status == "ok" and point.tuned and len(point.threshold_scales) == 2
    tuning = read_qsnn(tmp_path / point.qsnn).metadata.provenance.tuning
    assert [r.parameter for r in tuning] == ["threshold_scale.0", "threshold_scale.1"]
    assert [r.chosen for r in tuning] == point.threshold_scales
    assert all("env seeds 50000..50000" in r.note for r in tuning)
