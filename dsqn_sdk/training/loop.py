"""The DQN training loop behind ``qsnn train``.

Bookkeeping decisions (README 'Training'):

* **Termination vs truncation**: only ``terminated`` (pole fell, goal reached) stops the
  bootstrap; a time-limit ``truncated`` transition is stored as non-terminal, so its target is
  ``r + gamma max_a Q_target(s', a)``. The episode still ends there.
* **Seeds**: training episode e resets with ``seed * 1_000_000 + e``; greedy evaluation round k
  uses fresh seeds ``10**9 + seed * 1_000_000 + k * eval_episodes + i`` (never a training seed).
  torch (weights, Poisson training rasters), numpy (exploration, replay sampling), ``random`` and
  the env's action space are all seeded from ``seed``; one thread -> identical runs.
* **Acting**: the raster of an acting step is ``Encoder.raster(obs, seed, episode, step)``, the
  deployment encoding (identical for regular/current; the documented key stream for poisson).
* **Epsilon**: ``max(eps_end, eps_start * eps_decay ** n)``, n = env steps so far (unit 'step',
  paper-style x0.999 per step) or episodes so far (unit 'episode').
* **Target network**: hard copy every ``target_update`` episodes (unit 'episode', paper default) or steps
  (Acrobot preset: every 250 steps).
* **Checkpoints**: the output file holds the best greedy evaluation so far (DQN forgets); the
  ``<stem>.last.pt`` file holds the latest state needed to resume.
* **Fine-tuning** (``init_from``): the network, its encoding and its weights come from a trained
  checkpoint; the replay memory starts empty. With ``quant_aware`` the forward pass (acting,
  learning, evaluation) uses the int8 grid weights of the conversion (:mod:`.quant_aware`), the
  checkpoints store those grid weights, and ``<stem>.last.pt`` also keeps the float weights behind them.
"""

from __future__ import annotations

import math
import random
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict

from ..torch_dsqn import DSQNConfig
from .agent import DQNAgent, encode_one
from .batch_encoding import encoder_for
from .checkpoints import last_checkpoint_path, write_checkpoint, write_safetensors
from .evaluation import greedy_returns
from .presets import TrainingInputError, check_architecture, default_feature_scale, make_env, preset_for
from .replay import ReplayMemory

TRAIN_SEED_STRIDE = 1_000_000
EVAL_SEED_BASE = 10**9

# fields a resumed run may change (budget and evaluation); everything else comes from the checkpoint
RESUME_OVERRIDABLE = ("max_episodes", "max_steps", "time_limit_s", "cpu_limit_s", "eval_every",
                      "eval_episodes", "stop_reward", "lr")


class TrainConfig(BaseModel):
    """Every option of ``qsnn train``; None means 'the task's preset'."""

    model_config = ConfigDict(extra="forbid")

    env_id: str
    seed: int = 0
    # network (paper: Leaky beta 0.8, threshold 0.5, subtract reset; readout non-spiking)
    layer_sizes: list[int] | None = None
    T_sim: int | None = None
    beta: float = 0.8
    threshold: float = 0.5
    reset: Literal["subtract", "zero"] = "subtract"
    reset_delay: bool = True
    """snnTorch's reset one tick after the spike; False (with reset 'zero') is NIR's LIF, which every NIR reader runs"""
    beta_out: float = 1.0
    bias: bool = False
    init: Literal["gain", "default"] = "gain"
    init_gain: float = 2.0
    # encoding
    generator: Literal["poisson", "regular", "current"] = "regular"
    feature_scale: list[float] | None = None
    clip_max: float = 1.0
    # DQN (paper: replay 10 000, gamma 0.999, Adam 1e-3, target every 10, eps 0.5 -> 0.05, batch 128, MSE)
    replay_size: int = 10_000
    gamma: float | None = None
    lr: float = 1e-3
    batch_size: int = 128
    loss: Literal["mse", "huber"] = "mse"
    double_dqn: bool = False
    grad_clip: float | None = None
    target_update: int | None = None
    target_update_unit: Literal["episode", "step"] | None = None
    eps_start: float = 0.5
    eps_end: float = 0.05
    eps_decay: float | None = None
    eps_decay_unit: Literal["step", "episode"] | None = None
    learning_starts: int | None = None
    train_every: int | None = None
    fast_path: bool = True
    # fine-tuning
    init_from: str | None = None
    quant_aware: bool = False
    quant_max: Literal["per-layer", "global"] = "per-layer"
    quant_rounding: Literal["floor", "nearest"] = "nearest"
    # budget and evaluation
    max_episodes: int | None = None
    max_steps: int | None = None
    time_limit_s: float | None = None
    cpu_limit_s: float | None = None
    eval_every: int = 10
    eval_episodes: int = 20
    stop_reward: float | None = None


@dataclass
class TrainResult:
    summary: dict[str, Any]
    output: Path
    last: Path


@dataclass
class _Progress:
    episode: int = 0
    step: int = 0
    updates: int = 0
    eval_round: int = 0
    best_eval: float = -math.inf
    best_at: tuple[int, int] = (-1, -1)
    first_solved: dict[str, Any] | None = None
    returns: list[float] = field(default_factory=list)
    losses: list[float] = field(default_factory=list)  # mean loss per episode (nan before learning)
    evals: list[list[float]] = field(default_factory=list)  # [episode, step, mean, std, wall_s, cpu_s]
    wall_before: float = 0.0
    cpu_before: float = 0.0


def resolve_config(cfg: TrainConfig, env) -> tuple[TrainConfig, DSQNConfig]:
    """Fill the preset fields and check the architecture against the environment."""
    n_obs = int(env.observation_space.shape[0])
    n_act = int(env.action_space.n)
    preset = preset_for(cfg.env_id, env.observation_space)
    upd: dict[str, Any] = {}
    if cfg.layer_sizes is None:
        upd["layer_sizes"] = [2 * n_obs, *preset.hidden, n_act]
    if cfg.T_sim is None:
        upd["T_sim"] = preset.T_sim
    if cfg.feature_scale is None:
        upd["feature_scale"] = default_feature_scale(cfg.env_id, env.observation_space)
    if cfg.eps_decay_unit is None:
        upd["eps_decay_unit"] = preset.eps_decay_unit
    if cfg.eps_decay is None:
        unit = upd.get("eps_decay_unit", cfg.eps_decay_unit)
        upd["eps_decay"] = preset.eps_decay if unit == preset.eps_decay_unit else (
            0.999 if unit == "step" else 0.97)
    if cfg.learning_starts is None:
        upd["learning_starts"] = cfg.batch_size
    for name in ("gamma", "target_update", "target_update_unit", "train_every"):
        if getattr(cfg, name) is None:
            upd[name] = getattr(preset, name)
    if all(v is None for v in (cfg.max_episodes, cfg.max_steps, cfg.time_limit_s, cfg.cpu_limit_s)):
        upd["max_episodes"] = preset.max_episodes
    cfg = cfg.model_copy(update=upd)
    check_architecture(cfg.layer_sizes, n_obs, n_act, cfg.env_id)
    if len(cfg.feature_scale) != n_obs or any(not (s > 0) for s in cfg.feature_scale):
        raise TrainingInputError(f"feature scale needs {n_obs} positive values for {cfg.env_id}, "
                                 f"got {cfg.feature_scale}")
    labels = None
    if cfg.env_id.startswith("CartPole"):
        labels = ["push_left", "push_right"]
    elif cfg.env_id.startswith("Acrobot"):
        labels = ["torque_-1", "torque_0", "torque_+1"]
    net_cfg = DSQNConfig(env_id=cfg.env_id, layer_sizes=cfg.layer_sizes, T_sim=cfg.T_sim, beta=cfg.beta,
                         threshold=cfg.threshold, reset=cfg.reset, reset_delay=cfg.reset_delay, beta_out=cfg.beta_out,
                         bias=cfg.bias,
                         generator=cfg.generator, feature_scale=cfg.feature_scale, clip_max=cfg.clip_max,
                         action_labels=labels)
    return cfg, net_cfg


INIT_FROM_FIELDS = ("layer_sizes", "T_sim", "beta", "threshold", "reset", "beta_out", "bias", "generator",
                    "feature_scale", "clip_max")
"""fields a fine-tuning run takes from its init_from checkpoint (same names in TrainConfig and DSQNConfig)"""


def load_init_from(cfg: TrainConfig) -> tuple[TrainConfig, DSQNConfig, dict[str, torch.Tensor]]:
    """(cfg with the checkpoint's network and encoding fields, its DSQNConfig, its state_dict)."""
    from ..torch_dsqn import load_checkpoint

    try:
        net, _ = load_checkpoint(cfg.init_from)
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        raise TrainingInputError(f"--init-from {cfg.init_from}: cannot load a qsnn train checkpoint: {exc}") \
            from None
    if net.cfg.env_id != cfg.env_id:
        raise TrainingInputError(f"--init-from {cfg.init_from} was trained on {net.cfg.env_id}, not {cfg.env_id}")
    if not net.cfg.reset_delay:
        raise TrainingInputError(f"--init-from {cfg.init_from}: reset_delay=False networks cannot be trained here")
    upd = {name: getattr(net.cfg, name) for name in INIT_FROM_FIELDS}
    return cfg.model_copy(update=upd), net.cfg, {k: v.clone() for k, v in net.state_dict().items()}


def quantizer_for(cfg: TrainConfig):
    """The forward-pass weight transform of a quant-aware run, else None."""
    if not cfg.quant_aware:
        return None
    from .quant_aware import FakeQuantizer, QuantAwareSettings

    return FakeQuantizer(QuantAwareSettings(max_mode=cfg.quant_max, rounding=cfg.quant_rounding))


def epsilon(cfg: TrainConfig, step: int, episode: int) -> float:
    n = step if cfg.eps_decay_unit == "step" else episode
    return max(cfg.eps_end, cfg.eps_start * cfg.eps_decay ** n)


def evaluate(agent: DQNAgent, env, seeds: list[int], key_seed: int) -> list[float]:
    """Greedy (eps = 0) returns of the online network, one episode per reset seed."""
    return greedy_returns(agent.online, agent.encoder, env, seeds, key_seed)


def eval_seeds(cfg: TrainConfig, round_: int, n: int | None = None) -> list[int]:
    n = cfg.eval_episodes if n is None else n
    base = EVAL_SEED_BASE + cfg.seed * TRAIN_SEED_STRIDE + round_ * n
    return list(range(base, base + n))


def _seed_everything(seed: int, env) -> tuple[torch.Generator, np.random.Generator, np.random.Generator]:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    env.action_space.seed(seed)
    gen = torch.Generator().manual_seed(seed)
    explore_rng = np.random.default_rng([seed, 1])
    replay_rng = np.random.default_rng([seed, 2])
    return gen, explore_rng, replay_rng


def train(cfg: TrainConfig, output: str | Path, *, resume: str | Path | None = None,
          safetensors: bool = False, progress: bool = True,
          on_event: Callable[[str, dict], None] | None = None) -> TrainResult:
    """Train a DSQN; returns the summary. Ctrl-C writes the last checkpoint, then re-raises."""
    torch.set_flush_denormal(True)  # denormal gradients make CPU arithmetic ~20x slower
    output = Path(output)
    last_path = last_checkpoint_path(output)
    resume_payload = None
    if resume is not None:
        resume_payload = torch.load(str(resume), map_location="cpu", weights_only=True)
        if not isinstance(resume_payload, dict) or "resume" not in resume_payload:
            raise TrainingInputError(f"{resume} holds no training state (use the run's .last.pt file)")
        stored = TrainConfig.model_validate(resume_payload["resume"]["train_config"])
        if stored.env_id != cfg.env_id:
            raise TrainingInputError(f"{resume} was trained on {stored.env_id}, not {cfg.env_id}")
        overrides = {k: getattr(cfg, k) for k in RESUME_OVERRIDABLE if k in cfg.model_fields_set}
        cfg = stored.model_copy(update=overrides)
    env = make_env(cfg.env_id)
    eval_env = make_env(cfg.env_id)
    init_state = stored_net_cfg = None
    if cfg.init_from is not None and resume_payload is None:
        cfg, stored_net_cfg, init_state = load_init_from(cfg)
    elif resume_payload is not None:
        stored_net_cfg = DSQNConfig.model_validate(resume_payload["config"])
    cfg, net_cfg = resolve_config(cfg, env)
    if stored_net_cfg is not None:  # timing mode, tick and labels too, as the checkpoint has them
        net_cfg = stored_net_cfg
    encoder = encoder_for(cfg.generator, cfg.feature_scale, cfg.clip_max, cfg.T_sim)
    gen, explore_rng, replay_rng = _seed_everything(cfg.seed, env)
    agent = DQNAgent(net_cfg, encoder, lr=cfg.lr, gamma=cfg.gamma, loss=cfg.loss, double_dqn=cfg.double_dqn,
                     grad_clip=cfg.grad_clip, fast_path=cfg.fast_path and cfg.reset_delay,  # it has reset_delay only
                     init=cfg.init, init_gain=cfg.init_gain, torch_generator=gen)
    if init_state is not None:
        agent.online.load_state_dict(init_state)
        agent.sync_target()
    quantizer = quantizer_for(cfg)
    agent.online.weight_transform = agent.target.weight_transform = quantizer
    memory = ReplayMemory(cfg.replay_size, int(env.observation_space.shape[0]))
    prog = _Progress()
    if resume_payload is not None:
        st = resume_payload["resume"]
        agent.online.load_state_dict(st.get("latent_state_dict", resume_payload["state_dict"]))
        agent.target.load_state_dict(st["target_state_dict"])
        agent.optimizer.load_state_dict(st["optimizer"])
        for group in agent.optimizer.param_groups:  # a resumed run may lower the learning rate
            group["lr"] = cfg.lr
        memory.load_state_dict(st["replay"])
        c = st["counters"]
        prog = _Progress(episode=c["episode"], step=c["step"], updates=c["updates"], eval_round=c["eval_round"],
                         best_eval=c["best_eval"], best_at=tuple(c["best_at"]),
                         first_solved=st.get("first_solved"), returns=list(st["returns"]),
                         losses=list(st["losses"]), evals=[list(e) for e in st["evals"]],
                         wall_before=c["wall_s"], cpu_before=c.get("cpu_s", 0.0))
        gen.set_state(st["rng"]["torch"])
        explore_rng.bit_generator.state = st["rng"]["explore"]
        replay_rng.bit_generator.state = st["rng"]["replay"]
        env.action_space.np_random.bit_generator.state = st["rng"]["action_space"]
        random.setstate(_as_random_state(st["rng"]["random"]))
    threshold = cfg.stop_reward
    solve_at = getattr(env.spec, "reward_threshold", None)
    t0 = time.perf_counter()
    c0 = time.process_time()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.max_episodes, initial=prog.episode, unit="ep", dynamic_ncols=True,
                   desc=f"{cfg.env_id} s{cfg.seed}")
    upd_t0, upd_n0 = time.perf_counter(), prog.updates

    def wall() -> float:
        return prog.wall_before + time.perf_counter() - t0

    def cpu() -> float:
        return prog.cpu_before + time.process_time() - c0

    def summary() -> dict[str, Any]:
        return {"env_id": cfg.env_id, "seed": cfg.seed, "episodes": prog.episode, "steps": prog.step,
                "updates": prog.updates, "wall_s": round(wall(), 2), "cpu_s": round(cpu(), 2),
                "best_eval_mean": None if prog.best_eval == -math.inf else prog.best_eval,
                "best_eval_episode": prog.best_at[0], "best_eval_step": prog.best_at[1],
                "first_solved": prog.first_solved, "reward_threshold": solve_at,
                "last_eval": prog.evals[-1] if prog.evals else None,
                "recent_return_mean": float(np.mean(prog.returns[-10:])) if prog.returns else None,
                "output": str(output), "last_checkpoint": str(last_path)}

    def training_extra() -> dict[str, Any]:
        extra: dict[str, Any] = {"training": {"summary": summary(), "train_config": cfg.model_dump(),
                                              "eval_history": [list(map(float, e)) for e in prog.evals],
                                              "returns": [float(r) for r in prog.returns]}}
        if quantizer is not None:
            from .quant_aware import FINE_TUNED_FOR_KEY

            extra[FINE_TUNED_FOR_KEY] = quantizer.settings.model_dump()
        return extra

    def save_last() -> None:
        extra = training_extra()
        extra["resume"] = {
            "train_config": cfg.model_dump(),
            "target_state_dict": {k: v.clone() for k, v in agent.target.state_dict().items()},
            "latent_state_dict": {k: v.detach().clone() for k, v in agent.online.state_dict().items()},
            "optimizer": agent.optimizer.state_dict(),
            "replay": memory.state_dict(),
            "counters": {"episode": prog.episode, "step": prog.step, "updates": prog.updates,
                         "eval_round": prog.eval_round, "best_eval": prog.best_eval,
                         "best_at": list(prog.best_at), "wall_s": wall(), "cpu_s": cpu()},
            "first_solved": prog.first_solved,
            "returns": [float(r) for r in prog.returns], "losses": [float(x) for x in prog.losses],
            "evals": [list(map(float, e)) for e in prog.evals],
            "rng": {"torch": gen.get_state(), "explore": explore_rng.bit_generator.state,
                    "replay": replay_rng.bit_generator.state,
                    "action_space": env.action_space.np_random.bit_generator.state,
                    "random": _random_state_plain(random.getstate())},
        }
        write_checkpoint(last_path, agent.online, extra)

    def save_best() -> None:
        extra = training_extra()
        write_checkpoint(output, agent.online, extra)
        if safetensors:
            write_safetensors(output, agent.online, extra)

    def run_eval() -> float:
        rets = evaluate(agent, eval_env, eval_seeds(cfg, prog.eval_round), cfg.seed)
        prog.eval_round += 1
        mean, std = float(np.mean(rets)), float(np.std(rets))
        prog.evals.append([prog.episode, prog.step, mean, std, round(wall(), 2), round(cpu(), 2)])
        if mean > prog.best_eval:
            prog.best_eval, prog.best_at = mean, (prog.episode, prog.step)
            save_best()
        if solve_at is not None and prog.first_solved is None and mean >= solve_at:
            prog.first_solved = {"episode": prog.episode, "step": prog.step, "wall_s": round(wall(), 2),
                                 "cpu_s": round(cpu(), 2), "eval_mean": mean}
        if on_event:
            on_event("eval", {"episode": prog.episode, "step": prog.step, "mean": mean, "std": std})
        return mean

    def budget_left() -> bool:
        if cfg.max_episodes is not None and prog.episode >= cfg.max_episodes:
            return False
        if cfg.max_steps is not None and prog.step >= cfg.max_steps:
            return False
        if cfg.time_limit_s is not None and wall() >= cfg.time_limit_s:
            return False
        if cfg.cpu_limit_s is not None and cpu() >= cfg.cpu_limit_s:
            return False
        return True

    last_eval_mean = prog.evals[-1][2] if prog.evals else float("nan")
    if init_state is not None and cfg.eval_every > 0:
        last_eval_mean = run_eval()  # the starting point: it stays the output unless an evaluation beats it
    stopped_by_reward = False
    try:
        while budget_left() and not stopped_by_reward:
            ep = prog.episode
            obs, _ = env.reset(seed=cfg.seed * TRAIN_SEED_STRIDE + ep)
            total, t, done, ep_losses = 0.0, 0, False, []
            while not done:
                eps = epsilon(cfg, prog.step, ep)
                if explore_rng.random() < eps:
                    action = int(env.action_space.sample())
                else:
                    action = agent.greedy_action(encode_one(encoder, obs, cfg.seed, ep, t))
                next_obs, r, term, trunc, _ = env.step(action)
                memory.push(obs, action, float(r), next_obs, bool(term))
                total += float(r)
                obs = next_obs
                t += 1
                prog.step += 1
                done = term or trunc
                if len(memory) >= max(cfg.learning_starts, cfg.batch_size) and prog.step % cfg.train_every == 0:
                    ep_losses.append(agent.update(*memory.sample(cfg.batch_size, replay_rng)))
                    prog.updates += 1
                if cfg.target_update_unit == "step" and prog.step % cfg.target_update == 0:
                    agent.sync_target()
                if cfg.max_steps is not None and prog.step >= cfg.max_steps:
                    break
            prog.episode += 1
            prog.returns.append(total)
            prog.losses.append(float(np.mean(ep_losses)) if ep_losses else float("nan"))
            if cfg.target_update_unit == "episode" and prog.episode % cfg.target_update == 0:
                agent.sync_target()
            if cfg.eval_every > 0 and prog.episode % cfg.eval_every == 0:
                last_eval_mean = run_eval()
                save_last()
                if threshold is not None and last_eval_mean >= threshold:
                    stopped_by_reward = True
            if bar is not None:
                now = time.perf_counter()
                ups = (prog.updates - upd_n0) / max(now - upd_t0, 1e-9)
                bar.update(1)
                bar.set_postfix(steps=prog.step, eps=f"{epsilon(cfg, prog.step, prog.episode):.3f}",
                                recent=f"{np.mean(prog.returns[-10:]):.1f}", greedy=f"{last_eval_mean:.1f}",
                                best=f"{prog.best_eval:.1f}", upd_s=f"{ups:.0f}", refresh=False)
        if not prog.evals or prog.evals[-1][0] != prog.episode:
            run_eval()
        save_last()
    except KeyboardInterrupt:
        save_last()
        if not output.exists():
            save_best()
        raise
    finally:
        if bar is not None:
            bar.close()
        env.close()
        eval_env.close()
    result = summary()
    result["stopped_by_reward"] = stopped_by_reward
    result["loss_history"] = [float(x) for x in prog.losses]
    return TrainResult(summary=result, output=output, last=last_path)


def _random_state_plain(state: tuple) -> list:
    version, internal, gauss = state
    return [version, list(internal), gauss]


def _as_random_state(plain: list) -> tuple:
    version, internal, gauss = plain
    return (int(version), tuple(int(x) for x in internal), gauss)
