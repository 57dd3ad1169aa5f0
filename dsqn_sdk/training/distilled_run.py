"""``qsnn train --method distill``: a float DQN teacher (:mod:`.teacher`), then DAgger into the DSQN (:mod:`.distill`).

The output checkpoint is an ordinary ``qsnn train`` checkpoint (the DSQN of the best selection
round), so ``qsnn convert`` and fine-tuning take it as they take a DQN-trained one. The teacher is
written beside it as ``<stem>.teacher.pt``; ``--teacher <stem>.teacher.pt`` reuses it. A distill run
has no ``<stem>.last.pt``: it is not resumable (its stages are minutes long).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import torch

from ..tasks import make_env
from ..torch_dsqn import DSQN
from .agent import init_weights
from .batch_encoding import encoder_for
from .budget import Deadline, check_budget
from .checkpoints import write_checkpoint, write_safetensors
from .config import TrainingInputError, TrainResult, eval_seeds, resolve_config
from .distill import DistillConfig, distill
from .teacher import TeacherConfig, load_teacher, save_teacher, train_teacher


def teacher_path(output: str | Path) -> Path:
    """Where a distill run writing ``output`` keeps its teacher: ``<stem>.teacher.pt``."""
    output = Path(output)
    return output.with_name(output.stem + ".teacher" + (output.suffix or ".pt"))


def _select_seeds(cfg) -> Callable[[int], list[int]]:
    return lambda rnd: eval_seeds(cfg, rnd)


def train_distilled(cfg, output: str | Path, *, safetensors: bool = False, progress: bool = True,
                    on_event: Callable[[str, dict], None] | None = None):
    """Teacher, lookahead labels (``cfg.lookahead`` > 0), DAgger rounds, best round -> ``output``."""
    t0, c0 = time.perf_counter(), time.process_time()
    env = make_env(cfg.env_id)
    try:
        cfg, net_cfg = resolve_config(cfg, env)
        check_budget(cfg)
        threshold = getattr(env.spec, "reward_threshold", None)
    finally:
        env.close()
    output = Path(output)
    report = _progress_printer(progress)
    torch.manual_seed(cfg.seed)
    teacher_cfg = TeacherConfig(steps=cfg.teacher_steps, episode_steps=cfg.teacher_episode_steps,
                                eval_every=max(500, cfg.teacher_steps // 15),
                                eval_episodes=min(cfg.eval_episodes, 30))
    if cfg.teacher is not None:
        try:
            teacher_net = load_teacher(cfg.teacher, cfg.env_id)
        except ValueError as exc:
            raise TrainingInputError(str(exc)) from None
        teacher_summary: dict[str, Any] = {"file": str(cfg.teacher), "reused": True}
    else:
        teacher = train_teacher(cfg.env_id, teacher_cfg, cfg.seed, deadline=Deadline.share_of(cfg, t0, c0, 0.5),
                                stop_reward=cfg.teacher_stop_reward, on_event=_chain(on_event, report))
        teacher_net = teacher.net
        save_teacher(teacher_path(output), teacher, cfg.env_id, teacher_cfg)
        teacher_summary = {"file": str(teacher_path(output)), "reused": False, "steps": teacher.steps,
                           "episodes": teacher.episodes, "best_eval_mean": teacher.best_eval_mean,
                           "best_eval_step": teacher.best_eval_step, "updates": teacher.updates,
                           "wall_s": teacher.wall_s}
    label_states = None
    if cfg.lookahead > 0:
        from .lookahead import LookaheadUnsupported, SimulatorLookahead

        try:
            search = SimulatorLookahead(cfg.env_id, cfg.lookahead, teacher_cfg.gamma)
        except LookaheadUnsupported as exc:
            raise TrainingInputError(str(exc)) from None
        label_states = lambda states: search.q_values(states, teacher_net.q_numpy)  # noqa: E731
    t_distill = time.perf_counter() - t0
    student = DSQN(net_cfg)
    init_weights(student, cfg.init, cfg.init_gain, torch.Generator().manual_seed(cfg.seed))
    encoder = encoder_for(cfg.generator, cfg.feature_scale, cfg.clip_max, cfg.T_sim)
    dcfg = DistillConfig(rounds=cfg.distill_rounds, epochs=cfg.distill_epochs, loss=cfg.distill_loss,
                         select_episodes=cfg.eval_episodes)
    result = distill(teacher_net.q_numpy, student, encoder, cfg.env_id, dcfg, seed=cfg.seed,
                     select_seeds=_select_seeds(cfg), label_states=label_states,
                     deadline=Deadline.share_of(cfg, t0, c0, 1.0), stop_reward=cfg.stop_reward,
                     on_event=_chain(on_event, report))
    student.load_state_dict(result.best_state)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    summary = {"env_id": cfg.env_id, "seed": cfg.seed, "episodes": teacher_summary.get("episodes", 0),
               "steps": teacher_summary.get("steps", 0),
               "updates": teacher_summary.get("updates", 0) + result.updates, "wall_s": round(wall, 2),
               "cpu_s": round(cpu, 2), "best_eval_mean": result.best_mean, "best_eval_episode": -1,
               "best_eval_step": -1, "first_solved": _first_solved(result.rounds, threshold, t_distill),
               "reward_threshold": threshold, "last_eval": None,
               "recent_return_mean": None, "output": str(output), "last_checkpoint": None,
               "distill": {"teacher": teacher_summary, "lookahead": cfg.lookahead, "best_round": result.best_round,
                           "states_labelled": result.states_labelled, "updates": result.updates,
                           "rounds": result.rounds}}
    extra = {"training": {"summary": summary, "train_config": cfg.model_dump(), "eval_history": [],
                          "returns": []}}
    write_checkpoint(output, student, extra)
    if safetensors:
        write_safetensors(output, student, extra)
    summary["stopped_by_reward"] = cfg.stop_reward is not None and result.best_mean >= cfg.stop_reward
    summary["loss_history"] = [r["loss"] for r in result.rounds]
    return TrainResult(summary=summary, output=output, last=None)


def _first_solved(rounds: list[dict], threshold: float | None, offset_s: float) -> dict | None:
    """The first distillation round whose selection mean reaches the task's threshold (wall time of the run)."""
    for r in rounds:
        if threshold is not None and r["select_mean"] >= threshold:
            return {"round": r["round"], "wall_s": round(offset_s + r["wall_s"], 2), "eval_mean": r["select_mean"]}
    return None


def _chain(*handlers):
    handlers = [h for h in handlers if h is not None]
    if not handlers:
        return None

    def call(kind: str, data: dict) -> None:
        for h in handlers:
            h(kind, data)
    return call


def _progress_printer(progress: bool):
    """One stderr line per teacher evaluation and distillation round (``qsnn train`` without --quiet)."""
    if not progress:
        return None
    import click

    def show(kind: str, data: dict) -> None:
        if kind == "teacher_eval":
            click.echo(f"teacher step {data['step']}: greedy mean {data['mean']:.1f} ({data['wall_s']:.0f} s)", err=True)
        elif kind == "distill_round":
            click.echo(f"distill round {data['round']}: {data['states']} states, loss {data['loss']:.3f}, "
                       f"greedy mean {data['select_mean']:.1f}", err=True)
    return show

