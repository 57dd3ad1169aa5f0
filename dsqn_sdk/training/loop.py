"""The DQN training loop behind ``qsnn train``.

Bookkeeping decisions (documented in the training guide):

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
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..tasks import make_env
from ..torch_dsqn import DSQNConfig
from .agent import DQNAgent, encode_one
from .batch_encoding import encoder_for
from .budget import check_budget
from .checkpoints import last_checkpoint_path, write_checkpoint, write_safetensors
from .config import (
    INIT_FROM_FIELDS,
    RESUME_OVERRIDABLE,
    TRAIN_SEED_STRIDE,
    TrainConfig,
    TrainingInputError,
    TrainResult,
    eval_seeds,
    resolve_config,
)
from .distilled_run import train_distilled
from .evaluation import greedy_returns
from .replay import ReplayMemory
from .report import EvaluationRecord as Evaluation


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
    evals: list[Evaluation] = field(default_factory=list)
    wall_before: float = 0.0
    cpu_before: float = 0.0


def load_init_from(cfg: TrainConfig) -> tuple[TrainConfig, DSQNConfig, dict[str, torch.Tensor]]:
    """(cfg with the checkpoint's network and encoding fields, its DSQNConfig, its state_dict)."""
    from ..torch_dsqn import load_checkpoint

    try:
        net, _ = load_checkpoint(cfg.init_from)
    except (OSError, ValueError, RuntimeError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise TrainingInputError(f"--init-from {cfg.init_from}: cannot load a qsnn train checkpoint: {first}") \
            from None
    if net.cfg.env_id != cfg.env_id:
        raise TrainingInputError(f"--init-from {cfg.init_from} was trained on {net.cfg.env_id}, not {cfg.env_id}")
    if not net.cfg.reset_delay:
        raise TrainingInputError(f"--init-from {cfg.init_from}: reset_delay=False networks cannot be trained here")
    upd = {name: getattr(net.cfg, name) for name in INIT_FROM_FIELDS}
    return cfg.model_copy(update=upd), net.cfg, {k: v.clone() for k, v in net.state_dict().items()}


def _read_resume(resume: str | Path) -> tuple[dict, "TrainConfig"]:
    """The payload of a ``.last.pt`` file and its stored config (TrainingInputError, one line, when unusable)."""
    from pydantic import ValidationError

    from ..format.errors import validation_summary
    from ..input_files import safe_torch_load

    try:
        payload = safe_torch_load(resume, "--resume")
    except ValueError as exc:
        raise TrainingInputError(str(exc)) from None
    state = payload.get("resume") if isinstance(payload, dict) else None
    if not isinstance(state, dict) or not isinstance(state.get("train_config"), dict):
        raise TrainingInputError(f"{resume} holds no training state (use the run's .last.pt file)")
    try:
        return payload, TrainConfig.model_validate(state["train_config"])
    except ValidationError as exc:
        raise TrainingInputError(f"--resume {resume}: stored config: {validation_summary(exc)}") from None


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


def _seed_everything(seed: int, env) -> tuple[torch.Generator, np.random.Generator, np.random.Generator]:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    env.action_space.seed(seed)
    gen = torch.Generator().manual_seed(seed)
    explore_rng = np.random.default_rng([seed, 1])
    replay_rng = np.random.default_rng([seed, 2])
    return gen, explore_rng, replay_rng


def _load_resume(resume: str | Path, cfg: TrainConfig) -> tuple[TrainConfig, dict]:
    """(the stored run's config with the allowed overrides from ``cfg``, the ``.last.pt`` payload)."""
    payload, stored = _read_resume(resume)
    if stored.env_id != cfg.env_id:
        raise TrainingInputError(f"{resume} was trained on {stored.env_id}, not {cfg.env_id}")
    overrides = {k: getattr(cfg, k) for k in RESUME_OVERRIDABLE if k in cfg.model_fields_set}
    return stored.model_copy(update=overrides), payload


class _Run:
    """One training run's state and its named steps: episodes, evaluations, checkpoints, budget."""

    def __init__(self, cfg: TrainConfig, output: Path, *, resume_payload: dict | None, safetensors: bool):
        self.output, self.last_path, self.safetensors = output, last_checkpoint_path(output), safetensors
        self.env, self.eval_env = make_env(cfg.env_id), make_env(cfg.env_id)
        init_state = stored_net_cfg = None
        if cfg.init_from is not None and resume_payload is None:
            cfg, stored_net_cfg, init_state = load_init_from(cfg)
        elif resume_payload is not None:
            stored_net_cfg = DSQNConfig.model_validate(resume_payload["config"])
        cfg, net_cfg = resolve_config(cfg, self.env)
        if resume_payload is None:
            check_budget(cfg)
        if stored_net_cfg is not None:  # timing mode, tick and labels too, as the checkpoint has them
            net_cfg = stored_net_cfg
        self.cfg = cfg
        self.fine_tuning = init_state is not None
        self.encoder = encoder_for(cfg.generator, cfg.feature_scale, cfg.clip_max, cfg.T_sim)
        self.gen, self.explore_rng, self.replay_rng = _seed_everything(cfg.seed, self.env)
        self.agent = DQNAgent(net_cfg, self.encoder, lr=cfg.lr, gamma=cfg.gamma, loss=cfg.loss,
                              double_dqn=cfg.double_dqn, grad_clip=cfg.grad_clip,
                              fast_path=cfg.fast_path,
                              init=cfg.init, init_gain=cfg.init_gain, torch_generator=self.gen)
        if init_state is not None:
            self.agent.online.load_state_dict(init_state)
            self.agent.sync_target()
        self.quantizer = quantizer_for(cfg)
        self.agent.online.weight_transform = self.agent.target.weight_transform = self.quantizer
        self.memory = ReplayMemory(cfg.replay_size, int(self.env.observation_space.shape[0]))
        self.prog = _Progress()
        if resume_payload is not None:
            self._restore(resume_payload["resume"], resume_payload["state_dict"])
        self.solve_at = getattr(self.env.spec, "reward_threshold", None)
        self._t0, self._c0 = time.perf_counter(), time.process_time()

    def _restore(self, st: dict, state_dict: dict) -> None:
        """Continue from a ``.last.pt`` payload: weights, optimiser, replay, counters and every RNG state."""
        agent = self.agent
        agent.online.load_state_dict(st.get("latent_state_dict", state_dict))
        agent.target.load_state_dict(st["target_state_dict"])
        agent.optimizer.load_state_dict(st["optimizer"])
        for group in agent.optimizer.param_groups:  # a resumed run may lower the learning rate
            group["lr"] = self.cfg.lr
        self.memory.load_state_dict(st["replay"])
        c = st["counters"]
        self.prog = _Progress(episode=c["episode"], step=c["step"], updates=c["updates"], eval_round=c["eval_round"],
                              best_eval=c["best_eval"], best_at=tuple(c["best_at"]),
                              first_solved=st.get("first_solved"), returns=list(st["returns"]),
                              losses=list(st["losses"]), evals=[Evaluation.from_stored(e) for e in st["evals"]],
                              wall_before=c["wall_s"], cpu_before=c.get("cpu_s", 0.0))
        self.gen.set_state(st["rng"]["torch"])
        self.explore_rng.bit_generator.state = st["rng"]["explore"]
        self.replay_rng.bit_generator.state = st["rng"]["replay"]
        self.env.action_space.np_random.bit_generator.state = st["rng"]["action_space"]
        random.setstate(_as_random_state(st["rng"]["random"]))

    # ------------------------------------------------------------------ clocks, budget, summary
    def wall(self) -> float:
        return self.prog.wall_before + time.perf_counter() - self._t0

    def cpu(self) -> float:
        return self.prog.cpu_before + time.process_time() - self._c0

    def budget_left(self) -> bool:
        cfg, prog = self.cfg, self.prog
        return not ((cfg.max_episodes is not None and prog.episode >= cfg.max_episodes)
                    or (cfg.max_steps is not None and prog.step >= cfg.max_steps)
                    or (cfg.time_limit_s is not None and self.wall() >= cfg.time_limit_s)
                    or (cfg.cpu_limit_s is not None and self.cpu() >= cfg.cpu_limit_s))

    def summary(self) -> dict[str, Any]:
        prog = self.prog
        return {"env_id": self.cfg.env_id, "seed": self.cfg.seed, "episodes": prog.episode, "steps": prog.step,
                "updates": prog.updates, "wall_s": round(self.wall(), 2), "cpu_s": round(self.cpu(), 2),
                "best_eval_mean": None if prog.best_eval == -math.inf else prog.best_eval,
                "best_eval_episode": prog.best_at[0], "best_eval_step": prog.best_at[1],
                "first_solved": prog.first_solved, "reward_threshold": self.solve_at,
                "last_eval": prog.evals[-1].to_dict() if prog.evals else None,
                "recent_return_mean": float(np.mean(prog.returns[-10:])) if prog.returns else None,
                "output": str(self.output), "last_checkpoint": str(self.last_path)}

    # ------------------------------------------------------------------ checkpoints
    def _training_extra(self) -> dict[str, Any]:
        prog = self.prog
        extra: dict[str, Any] = {"training": {"summary": self.summary(), "train_config": self.cfg.model_dump(),
                                              "eval_history": [e.to_dict() for e in prog.evals],
                                              "returns": [float(r) for r in prog.returns]}}
        if self.quantizer is not None:
            from .quant_aware import FINE_TUNED_FOR_KEY

            extra[FINE_TUNED_FOR_KEY] = self.quantizer.settings.model_dump()
        return extra

    def save_last(self) -> None:
        """``<stem>.last.pt``: everything a resumed run needs."""
        prog, agent = self.prog, self.agent
        extra = self._training_extra()
        extra["resume"] = {
            "train_config": self.cfg.model_dump(),
            "target_state_dict": {k: v.clone() for k, v in agent.target.state_dict().items()},
            "latent_state_dict": {k: v.detach().clone() for k, v in agent.online.state_dict().items()},
            "optimizer": agent.optimizer.state_dict(),
            "replay": self.memory.state_dict(),
            "counters": {"episode": prog.episode, "step": prog.step, "updates": prog.updates,
                         "eval_round": prog.eval_round, "best_eval": prog.best_eval,
                         "best_at": list(prog.best_at), "wall_s": self.wall(), "cpu_s": self.cpu()},
            "first_solved": prog.first_solved,
            "returns": [float(r) for r in prog.returns], "losses": [float(x) for x in prog.losses],
            "evals": [e.to_dict() for e in prog.evals],
            "rng": {"torch": self.gen.get_state(), "explore": self.explore_rng.bit_generator.state,
                    "replay": self.replay_rng.bit_generator.state,
                    "action_space": self.env.action_space.np_random.bit_generator.state,
                    "random": _random_state_plain(random.getstate())},
        }
        write_checkpoint(self.last_path, agent.online, extra)

    def save_best(self) -> None:
        """The output file: the network of the best evaluation so far."""
        extra = self._training_extra()
        write_checkpoint(self.output, self.agent.online, extra)
        if self.safetensors:
            write_safetensors(self.output, self.agent.online, extra)

    # ------------------------------------------------------------------ the two steps of the loop
    def evaluate(self, on_event: Callable[[str, dict], None] | None = None) -> Evaluation:
        """A greedy evaluation round on fresh seeds; keeps the best network and notes the first solve."""
        prog, cfg = self.prog, self.cfg
        rets = evaluate(self.agent, self.eval_env, eval_seeds(cfg, prog.eval_round), cfg.seed)
        prog.eval_round += 1
        ev = Evaluation(episode=prog.episode, step=prog.step, mean=float(np.mean(rets)), std=float(np.std(rets)),
                        wall_s=round(self.wall(), 2), cpu_s=round(self.cpu(), 2))
        prog.evals.append(ev)
        if ev.mean > prog.best_eval:
            prog.best_eval, prog.best_at = ev.mean, (prog.episode, prog.step)
            self.save_best()
        if self.solve_at is not None and prog.first_solved is None and ev.mean >= self.solve_at:
            prog.first_solved = {"episode": prog.episode, "step": prog.step, "wall_s": ev.wall_s,
                                 "cpu_s": ev.cpu_s, "eval_mean": ev.mean}
        if on_event:
            on_event("eval", {"episode": prog.episode, "step": prog.step, "mean": ev.mean, "std": ev.std})
        return ev

    def train_episode(self) -> None:
        """One epsilon-greedy episode: act, store, learn, copy the target network on schedule."""
        cfg, prog, agent, env, memory = self.cfg, self.prog, self.agent, self.env, self.memory
        ep = prog.episode
        obs, _ = env.reset(seed=cfg.seed * TRAIN_SEED_STRIDE + ep)
        total, t, done, ep_losses = 0.0, 0, False, []
        while not done:
            if self.explore_rng.random() < epsilon(cfg, prog.step, ep):
                action = int(env.action_space.sample())
            else:
                action = agent.greedy_action(encode_one(self.encoder, obs, cfg.seed, ep, t))
            next_obs, r, term, trunc, _ = env.step(action)
            memory.push(obs, action, float(r), next_obs, bool(term))
            total += float(r)
            obs = next_obs
            t += 1
            prog.step += 1
            done = term or trunc
            if len(memory) >= max(cfg.learning_starts, cfg.batch_size) and prog.step % cfg.train_every == 0:
                ep_losses.append(agent.update(*memory.sample(cfg.batch_size, self.replay_rng)))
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

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()


class _ProgressBar:
    """The tqdm bar of ``qsnn train``: episodes, steps, epsilon, recent and greedy returns, updates/s."""

    def __init__(self, run: _Run):
        from tqdm import tqdm

        self.run = run
        self.bar = tqdm(total=run.cfg.max_episodes, initial=run.prog.episode, unit="ep", dynamic_ncols=True,
                        desc=f"{run.cfg.env_id} s{run.cfg.seed}")
        self._t0, self._n0 = time.perf_counter(), run.prog.updates

    def episode_done(self, last_eval_mean: float) -> None:
        prog = self.run.prog
        ups = (prog.updates - self._n0) / max(time.perf_counter() - self._t0, 1e-9)
        self.bar.update(1)
        self.bar.set_postfix(steps=prog.step, eps=f"{epsilon(self.run.cfg, prog.step, prog.episode):.3f}",
                             recent=f"{np.mean(prog.returns[-10:]):.1f}", greedy=f"{last_eval_mean:.1f}",
                             best=f"{prog.best_eval:.1f}", upd_s=f"{ups:.0f}", refresh=False)

    def close(self) -> None:
        self.bar.close()


def _train_until_done(run: _Run, bar: _ProgressBar | None, on_event) -> bool:
    """Episodes with an evaluation every ``eval_every``, until the budget or the stop reward; True if the latter."""
    cfg, prog = run.cfg, run.prog
    last_eval_mean = prog.evals[-1].mean if prog.evals else float("nan")
    if run.fine_tuning and cfg.eval_every > 0:
        last_eval_mean = run.evaluate(on_event).mean  # the starting point stays the output unless beaten
    while run.budget_left():
        run.train_episode()
        if cfg.eval_every > 0 and prog.episode % cfg.eval_every == 0:
            last_eval_mean = run.evaluate(on_event).mean
            run.save_last()
            if cfg.stop_reward is not None and last_eval_mean >= cfg.stop_reward:
                return True
        if bar is not None:
            bar.episode_done(last_eval_mean)
    return False


def train(cfg: TrainConfig, output: str | Path, *, resume: str | Path | None = None,
          safetensors: bool = False, progress: bool = True,
          on_event: Callable[[str, dict], None] | None = None) -> TrainResult:
    """Train a DSQN; returns the summary. Ctrl-C writes the last checkpoint, then re-raises.

    ``resume`` continues a ``<stem>.last.pt``; ``on_event("eval", {...})`` is called after every
    evaluation. The steps: :meth:`_Run.train_episode`, :meth:`_Run.evaluate`, :meth:`_Run.save_best`
    and :meth:`_Run.save_last` (module docstring for what each decides).
    """
    torch.set_flush_denormal(True)  # denormal gradients make CPU arithmetic ~20x slower
    resume_payload = None
    if resume is not None:
        cfg, resume_payload = _load_resume(resume, cfg)
        if cfg.method == "distill":
            raise TrainingInputError(f"{resume}: a distill run cannot be resumed; rerun it with --teacher "
                                     "<stem>.teacher.pt to reuse its teacher")
    if cfg.method == "distill":
        return train_distilled(cfg, output, safetensors=safetensors, progress=progress, on_event=on_event)
    run = _Run(cfg, Path(output), resume_payload=resume_payload, safetensors=safetensors)
    bar = _ProgressBar(run) if progress else None
    try:
        stopped_by_reward = _train_until_done(run, bar, on_event)
        if bar is not None and stopped_by_reward:
            bar.episode_done(run.prog.evals[-1].mean)
        if not run.prog.evals or run.prog.evals[-1].episode != run.prog.episode:
            run.evaluate(on_event)
        run.save_last()
    except KeyboardInterrupt:
        run.save_last()
        if not run.output.exists():
            run.save_best()
        raise
    finally:
        if bar is not None:
            bar.close()
        run.close()
    result = run.summary()
    result["stopped_by_reward"] = stopped_by_reward
    result["loss_history"] = [float(x) for x in run.prog.losses]
    return TrainResult(summary=result, output=run.output, last=run.last_path)


def _random_state_plain(state: tuple) -> list:
    version, internal, gauss = state
    return [version, list(internal), gauss]


def _as_random_state(plain: list) -> tuple:
    version, internal, gauss = plain
    return (int(version), tuple(int(x) for x in internal), gauss)
