"""Print the NIR interop matrix: library x direction x agreement with the emulator.

Export: each shipped task's checkpoint converted with reset zero and no reset delay (for spyx, which reads
every LIF as subtract reset with a delay: the shipped model; for rockpool, which runs the spinnaker2
timing's neuron: the shipped spinnaker2 model), exported with qsnn export-nir --portable --reader LIB, run
in LIB on the task's observations; compared with the emulator. Import: a DSQN-shaped network built in LIB,
exported with LIB's own exporter, written to a file, read back with the safe reader and imported; the
emulator compared with LIB's own forward pass (spyx: on the rasters and one empty tick per spiking layer,
as its spikes leave each layer one tick late).

    python scripts/nir_interop_matrix.py [--observations 300] [--uncorrected]
"""

from __future__ import annotations

import argparse
import platform
import sys
import warnings
from datetime import datetime, timezone
from importlib.metadata import version
from pathlib import Path
from tempfile import TemporaryDirectory

# the interop harness is test support code (tests/support/nir_interop.py), not part of the installed packages
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from support import nir_interop as interop  # noqa: E402

TASKS = ("cartpole", "acrobot")
NOT_TESTED = {
    "sinabs": "sinabs 3.1.3 requires nir<=1.0.4; the bridge needs nir>=1.0.6",
}

SPYX_UNCORRECTED = {
    "uncorrected": interop.ImportCorrection(dt=interop.SPYX_DT),
    "no reset delay": interop.ImportCorrection(dt=None, reset_delay=False, writer="spyx"),
}


def _row(agreement: interop.Agreement, what: str) -> str:
    return agreement.row().replace(f"| {agreement.library} |", f"| {agreement.library} ({what}) |", 1)


def _rockpool_loads(task: str) -> str:
    """Why rockpool's from_nir cannot run the portable export without --reader rockpool (its error, one line)."""
    from rockpool.nn.modules.torch.nir import from_nir

    from dsqn_converters.nir_export import export_nir

    graph, _ = export_nir(interop.zero_reset_shipped_model(task), portable=True)
    try:
        from_nir(graph)
    except Exception as exc:  # report whatever rockpool raises
        return f"from_nir raises {type(exc).__name__}: {str(exc)[:60]}"
    return "it loaded (update this script)"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--observations", type=int, default=300)
    parser.add_argument("--uncorrected", action="store_true",
                        help="also show each export without its correction, and the shipped models exported as is")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    available = [lib for lib in interop.LIBRARIES if interop.library_status(lib) is None]
    rows = []
    for task in TASKS:
        for lib in available:
            model = interop.export_model(lib, task)
            rasters = interop.task_rasters(model, args.observations)
            rows.append(_row(interop.export_agreement(lib, model, rasters), task))
            if not args.uncorrected:
                continue
            if lib == "spyx":  # the zero-reset model, which spyx cannot run
                zero = interop.zero_reset_shipped_model(task)
                a = interop.export_agreement(lib, zero, interop.task_rasters(zero, args.observations), portable=False)
                rows.append(_row(a, f"{task}, zero reset"))
            elif lib == "rockpool":  # rockpool's default of many spikes per step; the LIF nodes it cannot load
                rows.append(_row(interop.rockpool_default_spikes_agreement(model, rasters), task))
                rows.append(f"| rockpool ({task}, zero reset) | export, uncorrected | - | does not load: "
                            f"{_rockpool_loads(task)} | - |")
            else:
                rows.append(_row(interop.export_agreement(lib, model, rasters, corrected=False), task))
            if lib in ("snntorch", "spikingjelly"):  # the shipped subtract-reset model exported as is
                shipped = interop.export_model("spyx", task)
                a = interop.export_agreement(lib, shipped, interop.task_rasters(shipped, args.observations),
                                             portable=False)
                rows.append(_row(a, f"{task}, shipped subtract reset"))
    cartpole = interop.zero_reset_shipped_model("cartpole")
    rasters = interop.task_rasters(cartpole, args.observations)
    importers = [lib for lib in interop.IMPORT_LIBRARIES if interop.library_status(lib) is None]
    with TemporaryDirectory() as tmp:
        for lib in importers:
            rows.append(interop.import_agreement(lib, rasters, path=Path(tmp) / f"{lib}.nir").row())
            if lib == "spyx" and args.uncorrected:  # read as NIR says (at spyx's dt), or without the reset delay
                for what, fix in SPYX_UNCORRECTED.items():
                    a = interop.import_agreement(lib, rasters, path=Path(tmp) / f"{lib}.nir", correction=fix)
                    rows.append(a.row().replace("| import |", f"| import, {what} |"))
    print(interop.MATRIX_HEADER)
    print("\n".join(rows))
    for lib in interop.IMPORT_LIBRARIES:
        reason = interop.library_status(lib)
        if reason:
            print(f"| {lib} | - | - | not run: {reason} | - |")
    for lib, reason in NOT_TESTED.items():
        print(f"| {lib} | - | - | not run: {reason} | - |")
    used = [lib for lib in interop.LIBRARIES if lib in available or lib in importers]
    versions = ", ".join(f"{p} {version(p)}" for p in ("nir", "torch", *used, *(["jax"] if "spyx" in used else [])))
    print(f"\n{datetime.now(timezone.utc):%Y-%m-%d}, Python {platform.python_version()}, {versions}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
