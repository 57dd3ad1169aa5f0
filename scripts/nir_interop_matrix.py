"""Print the NIR interop matrix: library x direction x agreement with the emulator.

Export: each shipped task's checkpoint converted with reset zero and no reset delay, exported with
qsnn export-nir --portable --reader LIB, run in LIB on the task's observations; compared with the
emulator. Import: a DSQN-shaped network built in LIB, exported with LIB's own exporter, written to a
file, read back with the safe reader and imported; the emulator compared with LIB's own forward pass.

    python scripts/nir_interop_matrix.py [--observations 300] [--uncorrected]
"""

from __future__ import annotations

import argparse
import platform
import warnings
from datetime import datetime, timezone
from importlib.metadata import version
from pathlib import Path
from tempfile import TemporaryDirectory

from dsqn_converters import nir_interop as interop

TASKS = ("cartpole", "acrobot")
NOT_TESTED = {
    "sinabs": "sinabs 3.1.3 requires nir<=1.0.4; the bridge needs nir>=1.0.6",
    "spyx": "spyx 1.0.0 installs beside torch 2.13 but brings jax and about 60 more packages (cloud storage "
            "clients, tensorstore, orbax); not in the test extra",
}


def _rockpool_loads(model) -> str:
    """Why rockpool's from_nir cannot run the portable export (its error, one line)."""
    from rockpool.nn.modules.torch.nir import from_nir

    from dsqn_converters.nir_bridge import export_nir

    graph, _ = export_nir(model, portable=True)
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
        model = interop.zero_reset_shipped_model(task)
        rasters = interop.task_rasters(model, args.observations)
        for lib in available:
            for corrected in (True, False) if args.uncorrected else (True,):
                a = interop.export_agreement(lib, model, rasters, corrected=corrected)
                rows.append(a.row().replace(f"| {lib} |", f"| {lib} ({task}) |", 1))
        if args.uncorrected:  # the shipped subtract-reset model exported as is
            from importlib.resources import files

            from dsqn_sdk.format import read_qsnn

            shipped = read_qsnn(files("dsqn_sdk.models") / f"{task}.qsnn")
            for lib in ("snntorch", "spikingjelly"):
                if lib in available:
                    a = interop.export_agreement(lib, shipped, interop.task_rasters(shipped, args.observations),
                                                 portable=False)
                    rows.append(a.row().replace(f"| {lib} |", f"| {lib} ({task}, shipped subtract reset) |", 1))
        if interop.library_status("rockpool") is None:
            rows.append(f"| rockpool ({task}) | export | - | does not load: {_rockpool_loads(model)} | - |")
    cartpole = interop.zero_reset_shipped_model("cartpole")
    rasters = interop.task_rasters(cartpole, args.observations)
    importers = [lib for lib in interop.IMPORT_LIBRARIES if interop.library_status(lib) is None]
    with TemporaryDirectory() as tmp:
        for lib in importers:
            rows.append(interop.import_agreement(lib, rasters, path=Path(tmp) / f"{lib}.nir").row())
    print(interop.MATRIX_HEADER)
    print("\n".join(rows))
    for lib in interop.IMPORT_LIBRARIES:
        reason = interop.library_status(lib)
        if reason:
            print(f"| {lib} | - | - | not run: {reason} | - |")
    for lib, reason in NOT_TESTED.items():
        print(f"| {lib} | - | - | not run: {reason} | - |")
    versions = ", ".join(f"{p} {version(p)}" for p in ("nir", "torch", *importers))
    print(f"\n{datetime.now(timezone.utc):%Y-%m-%d}, Python {platform.python_version()}, {versions}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
