"""The experiment engine: job keys, the journal (torn lines, atomic appends), executors, resume after kill -9."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from dsqn_sdk.experiments import (
    ExecutorError,
    GridError,
    Job,
    JobRecord,
    Journal,
    JournalError,
    LocalExecutor,
    check_ray_address,
    make_executor,
    run_grid,
)
from dsqn_sdk.experiments.jobs import group_jobs

TESTS = Path(__file__).parent
TASK = "experiment_tasks:square"


def squares(n: int, **extra) -> list[Job]:
    return [Job(task=TASK, params={"x": x, **extra}, point={"x": x}) for x in range(n)]


def test_job_key_hashes_task_and_params_but_not_paths():
    a = Job(task=TASK, params={"x": 1, "seed": 0}, point={"x": 1}, inputs={"path": "/a"})
    b = Job(task=TASK, params={"seed": 0, "x": 1}, point={"label": "other"}, inputs={"path": "/b"})
    c = Job(task=TASK, params={"x": 1, "seed": 1}, point={"x": 1})
    assert a.key == b.key  # key order, labels and paths do not matter
    assert a.key != c.key and len(a.key) == 64


def test_journal_ignores_and_cuts_a_torn_last_line(tmp_path):
    journal = Journal(tmp_path / "j.jsonl")
    rec = [JobRecord(key=f"k{i}", point={"x": i}, status="ok", result={"v": i}) for i in range(3)]
    journal.append(rec[0])
    journal.append(rec[1])
    full = journal.path.read_bytes()
    journal.path.write_bytes(full + rec[2].to_line()[:17])  # killed in the middle of the third write
    assert list(journal.load()) == ["k0", "k1"]
    assert journal.path.read_bytes() == full  # the torn bytes are gone, so the next append starts a fresh line
    journal.append(rec[2])
    assert list(journal.load()) == ["k0", "k1", "k2"]


def test_journal_complete_json_without_newline_is_still_torn(tmp_path):
    journal = Journal(tmp_path / "j.jsonl")
    line = JobRecord(key="k", point={}, status="ok", result={}).to_line()
    journal.path.write_bytes(line[:-1])
    assert journal.load() == {} and journal.path.read_bytes() == b""


def test_journal_damaged_in_the_middle_is_an_error_naming_file_and_line(tmp_path):
    journal = Journal(tmp_path / "j.jsonl")
    good = JobRecord(key="k", point={}, status="ok", result={}).to_line()
    journal.path.write_bytes(good + b"{not json\n" + good)
    with pytest.raises(JournalError, match=r"j\.jsonl: line 2"):
        journal.load()


def test_grid_runs_every_job_records_failures_with_their_point_and_keeps_the_rest(tmp_path):
    result = run_grid(squares(4, fail_at=2), tmp_path / "j.jsonl")
    assert [r.status for r in result.records] == ["ok", "ok", "failed", "ok"]
    assert [r.result["square"] for r in result.records if r.status == "ok"] == [0, 1, 9]
    assert result.failure_lines() == ["x=2: ValueError: point 2 is broken (at experiment_tasks.py:14)"]
    lines = (tmp_path / "j.jsonl").read_text().splitlines()
    assert [json.loads(line)["point"]["x"] for line in lines] == [0, 1, 2, 3]


def test_resume_skips_finished_jobs_and_retries_failed_ones(tmp_path, monkeypatch):
    path = tmp_path / "j.jsonl"
    run_grid(squares(3, fail_at=1), path)
    calls = []
    import experiment_tasks

    real = experiment_tasks.square
    monkeypatch.setattr(experiment_tasks, "square", lambda **kw: calls.append(kw["x"]) or real(**kw))
    again = run_grid(squares(3, fail_at=1), path)
    assert calls == [1] and again.resumed == 2


def test_two_jobs_with_one_key_are_refused(tmp_path):
    with pytest.raises(GridError):
        run_grid(squares(2) + squares(1), tmp_path / "j.jsonl")


def test_local_with_one_and_two_workers_give_identical_records_and_journals(tmp_path):
    one = run_grid(squares(5, fail_at=3), tmp_path / "one.jsonl", LocalExecutor(1))
    with LocalExecutor(2) as two_workers:
        two = run_grid(squares(5, fail_at=3), tmp_path / "two.jsonl", two_workers)
    assert one.records == two.records
    assert (tmp_path / "one.jsonl").read_bytes() == (tmp_path / "two.jsonl").read_bytes()


def grouped(n: int, **extra) -> list[Job]:
    return [Job(task="experiment_tasks:square_grouped", params={"x": x, **extra}, point={"x": x}) for x in range(n)]


def test_jobs_with_a_batched_form_go_in_one_contiguous_group_per_worker_and_others_alone():
    plain, batch = squares(2), grouped(5)
    groups = group_jobs([batch[0], plain[0], *batch[1:4], plain[1], batch[4]], 2)
    assert [[j.params["x"] for j in g] for g in groups] == [[0], [1], [0, 1, 2], [3, 4]]
    assert [g[0].task for g in groups] == [TASK, TASK, batch[0].task, batch[0].task]
    assert [[j.params["x"] for j in g] for g in group_jobs(batch[:2], 4)] == [[0], [1]]


def test_a_batched_task_runs_one_call_per_group_with_one_journal_record_per_job(tmp_path):
    one = run_grid(grouped(5), tmp_path / "one.jsonl", LocalExecutor(1))
    assert [r.result["group"] for r in one.records] == [[0, 1, 2, 3, 4]] * 5  # one worker: the whole grid
    with LocalExecutor(2) as two_workers:
        two = run_grid(grouped(5), tmp_path / "two.jsonl", two_workers)
    assert [r.result["group"] for r in two.records] == [[0, 1, 2]] * 3 + [[3, 4]] * 2
    assert [r.result["square"] for r in two.records] == [0, 1, 4, 9, 16]
    assert [r.point for r in two.records] == [{"x": x} for x in range(5)]
    assert len((tmp_path / "two.jsonl").read_bytes().splitlines()) == 5


def test_a_failing_group_fails_each_of_its_jobs_with_the_message_and_is_retried_on_resume(tmp_path):
    with LocalExecutor(2) as two_workers:
        first = run_grid(grouped(5, fail_at=4), tmp_path / "j.jsonl", two_workers)
    assert [r.status for r in first.records] == ["ok"] * 3 + ["failed"] * 2
    assert all("ValueError: a point of group [3, 4] is broken" in r.error for r in first.failed)
    again = run_grid(grouped(5, fail_at=4), tmp_path / "j.jsonl")
    assert again.resumed == 3 and [r.point for r in again.failed] == [{"x": 3}, {"x": 4}]
    assert all("group [3, 4]" in r.error for r in again.failed)  # only the failed ones ran again


def test_workers_import_nothing_from_the_working_directory(tmp_path, monkeypatch):
    """A dsqn_sdk package and a multiprocessing module lying in the cwd must not shadow the real ones."""
    for name in ("dsqn_sdk", "multiprocessing"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("raise ImportError('imported from the working directory')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend("")  # as `python -c` or an interactive session has it
    jobs = [Job(task="experiment_tasks:where_imported", params={"x": x}, point={"x": x}) for x in range(2)]
    with LocalExecutor(2) as two_workers:
        result = run_grid(jobs, tmp_path / "j.jsonl", two_workers)
    assert [r.status for r in result.records] == ["ok", "ok"], result.failure_lines()
    for r in result.records:
        assert not r.result["dsqn_sdk"].startswith(str(tmp_path)) and r.result["safe_path"] == "1"


KILL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from dsqn_sdk.experiments import Job, LocalExecutor, run_grid
    if __name__ == "__main__":  # worker processes are spawned: they import this file as a module
        jobs = [Job(task="experiment_tasks:square", params={{"x": x, "delay_s": 0.4}}, point={{"x": x}})
                for x in range(8)]
        with LocalExecutor(int(sys.argv[2])) as executor:
            run_grid(jobs, sys.argv[1], executor)
""")


def test_grid_killed_with_sigkill_to_its_process_group_resumes_to_the_uninterrupted_journal(tmp_path):
    script = tmp_path / "grid.py"
    script.write_text(KILL_SCRIPT.format(tests=str(TESTS)))
    clean, killed = tmp_path / "clean.jsonl", tmp_path / "killed.jsonl"
    subprocess.run([sys.executable, str(script), str(clean), "2"], check=True, timeout=120)
    proc = subprocess.Popen([sys.executable, str(script), str(killed), "2"], start_new_session=True)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and (not killed.exists() or killed.read_bytes().count(b"\n") < 3):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    partial = killed.read_bytes().count(b"\n")
    assert 3 <= partial < 8, "the kill came too late to test a resume"
    subprocess.run([sys.executable, str(script), str(killed), "2"], check=True, timeout=120)
    assert killed.read_bytes() == clean.read_bytes()


def test_a_ray_address_that_does_not_answer_is_a_clear_error_in_bounded_time():
    start = time.monotonic()
    with pytest.raises(ExecutorError, match="does not answer"):
        check_ray_address("127.0.0.1:9", timeout_s=1.0)  # the discard port: closed here
    with socket.socket() as silent:  # accepts the connection but never says anything (a stuck server, a proxy)
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        with pytest.raises(ExecutorError, match="does not answer within 0.5 s"):
            check_ray_address(f"ray://127.0.0.1:{silent.getsockname()[1]}", timeout_s=0.5)
    assert time.monotonic() - start < 10
    with pytest.raises(ExecutorError, match="not host:port"):
        check_ray_address("nonsense")


def test_make_executor_refuses_a_ray_address_without_ray_and_unknown_names():
    with pytest.raises(ValueError, match="--executor ray"):
        make_executor("local", ray_address="127.0.0.1:6379")
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("cloud")
