"""Float networks for the converter tests."""

from __future__ import annotations

import numpy as np

from dsqn_converters import FloatLayer, FloatNetwork


def exact_float_network(sizes=(8, 16, 16, 2), *, seed=0, threshold=1.5, beta=0.75, beta_out=1.0, reset="subtract",
                        timing_mode="snntorch", reset_delay=True, bias=False, env_id="CartPole-v0",
                        generator="regular") -> FloatNetwork:
    """A float net whose weights are k * 2**-6 with max|k| = 127 in every layer.

    Per-layer lambda = 1 then has scale 2**6 exactly, so quantisation is lossless and
    the integer network is the float one times 64, bit for bit in float32.
    """
    rng = np.random.default_rng(seed)
    layers = []
    n = len(sizes) - 1
    for k, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        q = rng.integers(-90, 128, size=(b, a)).astype(np.float64)
        q[0, 0] = 127.0
        readout = k == n - 1
        layers.append(FloatLayer(
            name=f"fc{k + 1}", weight=q * 2.0 ** -6, threshold=np.asarray(1.0 if readout else threshold),
            beta=np.asarray(beta_out if readout else beta), reset="none" if readout else reset, spiking=not readout,
            bias=(rng.integers(-8, 9, size=b) * 2.0 ** -6) if bias else None))
    return FloatNetwork(layers=layers, env_id=env_id, feature_scale=np.array([2.4, 3.0, 0.21, 3.0][: sizes[0] // 2]),
                        T_sim=10, timing_mode=timing_mode, reset_delay=reset_delay, generator=generator)


def output_args(command: str, out) -> list[str]:
    """OUTPUT for a qsnn command: ``-o OUT`` where the command has that option, else the positional argument."""
    import click

    from dsqn_sdk.cli.main import cli

    params = cli.get_command(click.Context(cli), command).params  # the group loads its commands lazily
    return ["-o", str(out)] if any("--output" in p.opts for p in params) else [str(out)]
