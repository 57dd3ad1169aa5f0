"""What a ``qsnn train`` run is told: :class:`TrainConfig`, its resolution against the task, its seeds.

A config's fields left None are the task's training defaults (:func:`resolve_config`, from
:mod:`dsqn_sdk.tasks`). Training episode e resets with ``seed * TRAIN_SEED_STRIDE + e``; greedy
evaluation round k uses :func:`eval_seeds`, fresh seeds from ``EVAL_SEED_BASE`` on (never a training seed).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..format.model import Generator, HiddenResetKind
from ..tasks import action_labels, default_feature_scale, training_defaults
from ..torch_dsqn import DSQNConfig
from .lookahead import MAX_LOOKAHEAD_DEPTH


class TrainingInputError(ValueError):
    """Bad training input found before any training starts (CLI exit 2)."""


TRAIN_SEED_STRIDE = 1_000_000
EVAL_SEED_BASE = 10**9

# fields a resumed run may change (budget and evaluation); everything else comes from the checkpoint
RESUME_OVERRIDABLE = ("max_episodes", "max_steps", "time_limit_s", "cpu_limit_s", "eval_every",
                      "eval_episodes", "stop_reward", "lr")


MAX_LAYER_SIZE = 4096
"""Cap on one layer's neurons (the largest layer a .qsnn file holds)."""
MAX_TRAIN_T_SIM = 10_000
"""Cap on ticks per step in training (the format allows 100,000; backprop through time would not fit)."""
MAX_REPLAY = 10_000_000
"""Cap on the replay memory's transitions."""
MAX_BATCH = 65_536
"""Cap on the batch size."""
MAX_TRAIN_ACTIVATION_BYTES = 2 * 1024**3
"""Cap on the estimated activation memory of one batch (batch x T_sim x neurons)."""
MAX_REPLAY_BYTES = 2 * 1024**3
"""Cap on the replay memory's estimated size."""
_Finite = Annotated[float, Field(allow_inf_nan=False)]
_Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
_Unit = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]


class TrainConfig(BaseModel):
    """Every option of ``qsnn train``; None means 'the task's preset'."""

    model_config = ConfigDict(extra="forbid")

    env_id: str
    seed: Annotated[int, Field(ge=0, lt=2**32)] = 0
    # network (paper: Leaky beta 0.8, threshold 0.5, subtract reset; readout non-spiking)
    layer_sizes: Annotated[list[Annotated[int, Field(ge=1, le=MAX_LAYER_SIZE)]], Field(min_length=2, max_length=16)] \
        | None = None
    T_sim: Annotated[int, Field(ge=1, le=MAX_TRAIN_T_SIM)] | None = None
    beta: _Unit = 0.8
    threshold: _Positive = 0.5
    reset: HiddenResetKind = "subtract"
    reset_delay: bool = True
    """snnTorch's reset one tick after the spike; False (with reset 'zero') is NIR's LIF, which every NIR reader runs"""
    beta_out: _Unit = 1.0
    bias: bool = False
    init: Literal["gain", "default"] = "gain"
    init_gain: _Positive = 2.0
    # encoding
    generator: Generator = "regular"
    feature_scale: Annotated[list[_Positive], Field(max_length=MAX_LAYER_SIZE)] | None = None
    clip_max: _Positive = 1.0
    # DQN (paper: replay 10 000, gamma 0.999, Adam 1e-3, target every 10, eps 0.5 -> 0.05, batch 128, MSE)
    replay_size: Annotated[int, Field(ge=1, le=MAX_REPLAY)] = 10_000
    gamma: _Unit | None = None
    lr: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 1e-3
    batch_size: Annotated[int, Field(ge=1, le=MAX_BATCH)] = 128
    loss: Literal["mse", "huber"] = "mse"
    double_dqn: bool = False
    grad_clip: _Positive | None = None
    target_update: Annotated[int, Field(ge=1)] | None = None
    target_update_unit: Literal["episode", "step"] | None = None
    eps_start: _Unit = 0.5
    eps_end: _Unit = 0.05
    eps_decay: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] | None = None
    eps_decay_unit: Literal["step", "episode"] | None = None
    learning_starts: Annotated[int, Field(ge=0)] | None = None
    train_every: Annotated[int, Field(ge=1)] | None = None
    fast_path: bool = True
    # fine-tuning
    init_from: str | None = None
    quant_aware: bool = False
    quant_max: Literal["per-layer", "global"] = "per-layer"
    quant_rounding: Literal["floor", "nearest"] = "floor"  # the paper's formula, as qsnn convert
    # --method distill (dsqn_sdk.training.distill): a float DQN teacher, then its Q-values into the DSQN
    method: Literal["dqn", "distill"] = "dqn"
    teacher: str | None = None
    """a teacher file of an earlier distill run (<stem>.teacher.pt) to reuse instead of training one"""
    teacher_steps: Annotated[int, Field(ge=1, le=100_000_000)] = 150_000
    teacher_episode_steps: Annotated[int, Field(ge=1, le=1_000_000)] | None = None
    """the teacher's episode time limit (None: the task's own)"""
    teacher_stop_reward: _Finite | None = None
    """end the teacher's training once one of its greedy evaluations reaches this mean"""
    lookahead: Annotated[int, Field(ge=0, le=MAX_LOOKAHEAD_DEPTH)] = 0
    """label states with a depth-d search in the task's simulator (0: the teacher's own Q-values)"""
    distill_rounds: Annotated[int, Field(ge=1, le=10_000)] = 12
    distill_epochs: Annotated[int, Field(ge=1, le=1_000)] = 4
    """passes over every labelled state per DAgger round"""
    distill_loss: Literal["q", "policy"] = "q"
    """the student's loss (dsqn_sdk.training.distill): fit the teacher's Q-values, or its policy (KL)"""
    # budget and evaluation
    max_episodes: Annotated[int, Field(ge=1)] | None = None
    max_steps: Annotated[int, Field(ge=1)] | None = None
    time_limit_s: _Positive | None = None
    cpu_limit_s: _Positive | None = None
    eval_every: Annotated[int, Field(ge=1)] = 10
    eval_episodes: Annotated[int, Field(ge=1, le=100_000)] = 20
    stop_reward: _Finite | None = None

    @model_validator(mode="after")
    def _method_options(self) -> "TrainConfig":
        if self.method == "dqn":
            fields = type(self).model_fields
            given = [name for name in ("teacher", "lookahead", "teacher_episode_steps", "teacher_stop_reward",
                                       "distill_epochs", "distill_loss")
                     if name in self.model_fields_set and getattr(self, name) != fields[name].default]
            if given:
                raise ValueError(f"{', '.join(given)} only apply to method 'distill'")
        elif self.quant_aware or self.init_from is not None:
            raise ValueError("method 'distill' trains a new network: it cannot be combined with init_from or "
                             "quant_aware (fine-tune its output afterwards with init_from)")
        elif any(getattr(self, name) is not None for name in ("max_episodes", "max_steps")):
            raise ValueError("method 'distill' has no episode or step budget: its budget is teacher_steps, "
                             "distill_rounds and time_limit_s / cpu_limit_s")
        return self

    @model_validator(mode="after")
    def _fits_in_memory(self) -> "TrainConfig":
        sizes = self.layer_sizes or [2 * MAX_LAYER_SIZE // 8]
        per_sample = (self.T_sim or 20) * sum(sizes) * 4 * 6  # float32 activations kept for backward, ~6 per neuron
        need = self.batch_size * per_sample
        if need > MAX_TRAIN_ACTIVATION_BYTES:
            raise ValueError(f"batch {self.batch_size} x T_sim {self.T_sim} x {sum(sizes)} neurons needs about "
                             f"{need // 2**20} MiB of activations, over the {MAX_TRAIN_ACTIVATION_BYTES // 2**20} MiB "
                             "cap: lower --batch, --T or the layer sizes")
        replay = self.replay_size * (sizes[0] + 3) * 8  # obs and next obs (sizes[0] = 2 x obs) as float64
        if replay > MAX_REPLAY_BYTES:
            raise ValueError(f"replay {self.replay_size} x {sizes[0] // 2} features needs about {replay // 2**20} MiB, "
                             f"over the {MAX_REPLAY_BYTES // 2**20} MiB cap: lower --replay")
        return self


@dataclass
class TrainResult:
    summary: dict[str, Any]
    """the JSON summary (``qsnn train --json``): see :class:`dsqn_sdk.training.report.TrainReport`"""
    output: Path
    last: Path | None
    """the resumable ``<stem>.last.pt`` (None for --method distill, which is not resumable)"""


def resolve_config(cfg: TrainConfig, env) -> tuple[TrainConfig, DSQNConfig]:
    """Fill the fields left None from the task's training defaults (:mod:`dsqn_sdk.tasks`) and check the
    architecture against the environment."""
    n_obs = int(env.observation_space.shape[0])
    n_act = int(env.action_space.n)
    preset = training_defaults(cfg.env_id)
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
    if cfg.method == "dqn" and all(v is None for v in (cfg.max_episodes, cfg.max_steps, cfg.time_limit_s,
                                                       cfg.cpu_limit_s)):
        upd["max_episodes"] = preset.max_episodes
    cfg = cfg.model_copy(update=upd)
    check_architecture(cfg.layer_sizes, n_obs, n_act, cfg.env_id)
    if len(cfg.feature_scale) != n_obs or any(not (s > 0) for s in cfg.feature_scale):
        raise TrainingInputError(f"feature scale needs {n_obs} positive values for {cfg.env_id}, "
                                 f"got {cfg.feature_scale}")
    net_cfg = DSQNConfig(env_id=cfg.env_id, layer_sizes=cfg.layer_sizes, T_sim=cfg.T_sim, beta=cfg.beta,
                         threshold=cfg.threshold, reset=cfg.reset, reset_delay=cfg.reset_delay, beta_out=cfg.beta_out,
                         bias=cfg.bias,
                         generator=cfg.generator, feature_scale=cfg.feature_scale, clip_max=cfg.clip_max,
                         action_labels=action_labels(cfg.env_id))
    return cfg, net_cfg


INIT_FROM_FIELDS = ("layer_sizes", "T_sim", "beta", "threshold", "reset", "beta_out", "bias", "generator",
                    "feature_scale", "clip_max")
"""fields a fine-tuning run takes from its init_from checkpoint (same names in TrainConfig and DSQNConfig)"""


def eval_seeds(cfg: TrainConfig, round_: int, n: int | None = None) -> list[int]:
    n = cfg.eval_episodes if n is None else n
    base = EVAL_SEED_BASE + cfg.seed * TRAIN_SEED_STRIDE + round_ * n
    return list(range(base, base + n))


def check_architecture(layer_sizes: list[int], n_obs: int, n_actions: int, env_id: str) -> None:
    if len(layer_sizes) < 3:
        raise TrainingInputError(f"architecture {layer_sizes} needs at least one hidden layer")
    if any(s <= 0 for s in layer_sizes):
        raise TrainingInputError(f"architecture {layer_sizes} has a non-positive size")
    if layer_sizes[0] != 2 * n_obs:
        raise TrainingInputError(f"architecture {layer_sizes}: first size must be 2 x {n_obs} observation "
                                 f"features = {2 * n_obs} (signed two-neuron split) for {env_id}")
    if layer_sizes[-1] != n_actions:
        raise TrainingInputError(f"architecture {layer_sizes}: last size must be {n_actions} "
                                 f"(actions of {env_id})")
