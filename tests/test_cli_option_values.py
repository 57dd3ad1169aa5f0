"""Option values the commands refuse before doing any work: not a finite number, a count beyond any
real run, or options that do not go together. Each is a usage error (exit 2) naming the option, with
no traceback and nothing written."""

from __future__ import annotations

import pytest
from cli_helpers import assert_refused

HUGE = "99999999999999999999"


@pytest.mark.parametrize("args,words", [
    (["check", "cartpole", "--timeout", "nan"], "'--timeout': 'nan' is not a finite number"),
    (["import-nir", "{nir}", "-o", "{out}", "--timeout", "inf"], "'--timeout': 'inf' is not a finite number"),
    (["import-nir", "{nir}", "-o", "{out}", "--dt", "-1"], "'--dt': -1.0 is not in the range x>0"),
    (["export-nir", "cartpole", "-o", "{out}", "--dt", "nan"], "'--dt': 'nan' is not a finite number"),
    (["export-nir", "cartpole", "-o", "{out}", "--dt", "0"], "'--dt': 0.0 is not in the range x>0"),
    (["tune", "cartpole", "-o", "{out}", "--seconds-per-run", "nan", "--dry-run"], "is not a finite number"),
    (["bench", "cartpole", "--energy-window", "nan", "-o", "{out}"], "'--energy-window': 'nan' is not a finite"),
    (["run", "cartpole", "--episodes", HUGE], "'--episodes': 99999999999999999999 is not in the range"),
    (["sweep", "cartpole", "--lambdas", "1", "-o", "{out}", "--episodes", HUGE], "is not in the range 1<=x<=10000000"),
    (["finetune", "cartpole", "-o", "{out}", "--episodes", HUGE], "is not in the range 1<=x<=10000000"),
    (["tune", "cartpole", "-o", "{out}", "--validate", HUGE], "'--validate'"),
    (["bench", "cartpole", "--warmup", HUGE, "-o", "{out}"], "'--warmup'"),
    (["train", "--env", "CartPole-v0", "-o", "{out}", "--final-eval", "-1"], "'--final-eval': -1 is not in the range"),
    (["tune", "cartpole", "-o", "{out}", "--workers", HUGE], "'--workers': 99999999999999999999 is not in the range"),
    (["tune", "cartpole", "-o", "{out}", "--ray-address", "10.0.0.1:6379"], "--ray-address needs --executor ray"),
    (["sweep", "cartpole", "--lambdas", "1", "-o", "{out}", "--ray-address", "10.0.0.1:6379"],
     "--ray-address needs --executor ray"),
])
def test_a_value_no_run_can_use_is_a_usage_error(args, words, tmp_path):
    from dsqn_sdk.models import shipped_model_path

    nir_file = tmp_path / "m.nir"
    out = tmp_path / "out"
    if "{nir}" in args:
        from dsqn_converters.nir_export import export_nir, write_nir_atomic
        from dsqn_sdk.format import read_qsnn

        write_nir_atomic(export_nir(read_qsnn(shipped_model_path("cartpole")))[0], str(nir_file))
    args = [a.format(nir=nir_file, out=out) for a in args]
    assert_refused(args, 2, words, out)


@pytest.mark.parametrize("command", [["convert", "cartpole", "-o", "{out}"], ["run", "cartpole"],
                                     ["train", "-o", "{out}"], ["import-nir", "{out}.nir", "-o", "{out}"]])
def test_a_blank_environment_id_is_refused(command, tmp_path):
    out = tmp_path / "out"
    assert_refused([a.format(out=out) for a in command] + ["--env", " "], 2, "an environment id cannot be blank",
                   out)
