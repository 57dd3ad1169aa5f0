"""Fidelity check: the float network against the converted file on the same inputs.

1. Observations come from the task itself: the float network's greedy policy
   runs episodes with env seeds ``seed + i`` until ``n_observations`` are
   collected (episode i, step j is encoded with key (seed, i, j), as ``qsnn run``).
2. Each observation is encoded once, with the converted file's encoder; the same
   raster goes to the float reference (:mod:`.float_reference`, same timing mode)
   and to the quantised model on a backend found through the registry
   (``emulator`` by default).
3. Reported: action agreement, and the potential error after mapping the
   integer-domain readout back to the float domain (divide by the readout's
   scale), normalised by the largest |Q| of the float network over the set.
   As a diagnostic, also the median gap between the float network's best and
   second-best Q (same normalisation) and the agreement on the 'clear'
   decisions, whose gap exceeds twice that observation's potential error: a
   DQN whose Q-values nearly tie flips actions under any small perturbation.
4. Ties: float Q-values closer than ``TIE_TOLERANCE`` x max|Q| count as tied and the
   float action is the lowest tied index, the decoder's rule for the integer readout
   (spec 'Decoding'). An integrating readout of spike counts ties exactly now and then;
   float32 rounding of the float weights (~1e-7 of max|Q|) would otherwise break such a
   tie at random. ``action_agreement_raw`` is the plain argmax comparison, ``float_ties``
   the number of tied observations.

``episodes > 0`` also runs that many greedy episodes of each (fresh seeds) and
reports both rewards.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from dsqn_sdk.encoding import Encoder
from dsqn_sdk.format.model import QSNNModel
from dsqn_sdk.tasks import make_env

from .float_network import FloatNetwork
from .float_reference import float_q_values

TIE_TOLERANCE = 1e-5
"""fraction of max|Q_float| below which two float Q-values are tied (float32 rounding is ~1e-7)"""
EPISODE_SEED_OFFSET = 10_000
"""greedy episodes run as ``qsnn run --seed (seed + 10000)``: env seed seed + 10000 + i, encoding keys
(seed + 10000, i, step), apart from the observation-collection episodes"""


def _float_episode(net: FloatNetwork, encoder: Encoder, timing_mode: str, env, seed: int, episode: int,
                   env_seed: int, max_obs: int | None = None) -> tuple[float, list[tuple[np.ndarray, int, int]]]:
    """One greedy episode of the float network; returns (reward, [(obs, episode, step)])."""
    obs, _ = env.reset(seed=env_seed)
    seen: list[tuple[np.ndarray, int, int]] = []
    total, step, done = 0.0, 0, False
    while not done:
        seen.append((np.asarray(obs, dtype=np.float64), episode, step))
        if max_obs is not None and len(seen) >= max_obs:
            break
        raster = encoder.raster(obs, seed, episode, step)[None]
        action = int(np.argmax(float_q_values(net, raster, timing_mode)[0]))
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        step += 1
        done = terminated or truncated
    return total, seen


def tie_aware_actions(q: np.ndarray, tolerance: float) -> np.ndarray:
    """Per row, the lowest index whose value is within ``tolerance`` of the row's max."""
    return np.argmax(q >= q.max(axis=1, keepdims=True) - tolerance, axis=1)


def collect_observations(net: FloatNetwork, encoder: Encoder, timing_mode: str, n_observations: int,
                         seed: int = 0) -> list[tuple[np.ndarray, int, int]]:
    """(observation, episode, step) triples visited by the float greedy policy."""
    env = make_env(net.env_id)
    out: list[tuple[np.ndarray, int, int]] = []
    try:
        episode = 0
        while len(out) < n_observations:
            _, seen = _float_episode(net, encoder, timing_mode, env, seed, episode, seed + episode,
                                     max_obs=n_observations - len(out))
            out.extend(seen)
            episode += 1
    finally:
        env.close()
    return out


def check_fidelity(net: FloatNetwork, model: QSNNModel, *, n_observations: int = 300, episodes: int = 0,
                   seed: int = 0, backend: str = "emulator") -> dict[str, Any]:
    """Compare ``net`` (float) with ``model`` (quantised, on ``backend``); see the module docstring."""
    from dsqn_sdk.backend import BackendError
    from dsqn_sdk.registry import get_backend

    mode = model.metadata.timing.mode
    encoder = Encoder.for_model(model)
    result: dict[str, Any] = {"backend": backend, "timing_mode": mode, "seed": seed,
                              "float_reference": "snnTorch DSQN" if mode == "snntorch"
                              else "float64 NumPy, spinnaker2 tick equations"}
    try:
        be = get_backend(backend)
        be.prepare(model)
    except BackendError as exc:
        result.update(status="unavailable", reason=str(exc))
        return result
    import gymnasium as gym

    try:
        gym.spec(net.env_id)
    except gym.error.Error as exc:
        be.close()
        result.update(status="unavailable", reason=f"environment '{net.env_id}' cannot be made: {exc}")
        return result
    try:
        visited = collect_observations(net, encoder, mode, n_observations, seed)
        rasters = np.stack([encoder.raster(o, seed, e, s) for o, e, s in visited]).astype(np.float32)
        q_float = float_q_values(net, rasters, mode)
        batch = be.infer_batch(rasters)
        scale_out = float(model.metadata.quantization.scale[-1])
        q_quant = np.asarray(batch.output, dtype=np.float64) / scale_out
        a_quant = np.asarray(batch.actions)
        q_range = float(np.max(np.abs(q_float))) or 1.0
        a_float = tie_aware_actions(q_float, TIE_TOLERANCE * q_range)
        a_float_raw = np.argmax(q_float, axis=1)
        err = np.abs(q_quant - q_float)
        top2 = np.sort(q_float, axis=1)[:, -2:] if q_float.shape[1] > 1 else np.zeros((len(q_float), 2))
        gap = (top2[:, 1] - top2[:, 0]) / q_range
        clear = gap > 2 * (err.max(axis=1) / q_range)
        result.update(
            float_action_gap_median=float(np.median(gap)),
            clear_decisions=int(np.count_nonzero(clear)),
            action_agreement_clear=float(np.mean(a_float[clear] == a_quant[clear])) if clear.any() else None,
            status="ok", n_observations=len(visited), n_episodes_sampled=len({e for _, e, _ in visited}),
            action_agreement=float(np.mean(a_float == a_quant)),
            action_agreement_raw=float(np.mean(a_float_raw == a_quant)),
            float_ties=int(np.count_nonzero(gap <= TIE_TOLERANCE)),
            tie_tolerance=TIE_TOLERANCE,
            potential_error_max=float(err.max() / q_range),
            potential_error_rms=float(np.sqrt(np.mean(err ** 2)) / q_range),
            potential_error_normalisation="divided by max |Q_float| over the observations; quantised readout "
                                          "divided by its scale")
        if episodes > 0:
            env = make_env(net.env_id)
            try:
                ep_seed = seed + EPISODE_SEED_OFFSET
                float_rewards = [_float_episode(net, encoder, mode, env, ep_seed, i, ep_seed + i)[0]
                                 for i in range(episodes)]
            finally:
                env.close()
            from dsqn_sdk.runner import run_model

            run = run_model(model, be, episodes=episodes, seed=seed + EPISODE_SEED_OFFSET)
            quant_rewards = [float(ep.reward) for ep in run.episodes]
            result["episodes"] = {
                "n": episodes, "env_seeds": [seed + EPISODE_SEED_OFFSET + i for i in range(episodes)],
                "float_rewards": float_rewards, "quantised_rewards": quant_rewards,
                "float_mean_reward": float(np.mean(float_rewards)),
                "quantised_mean_reward": float(np.mean(quant_rewards))}
    finally:
        be.close()
    return result
