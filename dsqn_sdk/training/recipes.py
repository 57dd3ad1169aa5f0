"""Named training recipes (``qsnn train --preset NAME``): a task and the settings of one known run.

A :class:`Recipe` fixes the environment and a set of :class:`~dsqn_sdk.training.config.TrainConfig`
fields. Options a user gives explicitly win over the recipe's (:func:`apply_recipe` says which), except
the environment, which a recipe fixes. A budget option given explicitly replaces the recipe's whole
budget, since any one limit ends a run. Adding a recipe is one entry in :data:`RECIPES`.

Library use::

    from dsqn_sdk.training import TrainConfig, train
    from dsqn_sdk.training.recipes import apply_recipe, get_recipe

    fields, notes = apply_recipe(get_recipe("cartpole-paper"), {"seed": 3})
    train(TrainConfig(**fields), "cp.pt")
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from .config import TrainingInputError

BUDGET_FIELDS = ("max_episodes", "max_steps", "time_limit_s", "cpu_limit_s")
"""the limits that end a run (the first one reached ends it)"""

# TrainConfig field -> qsnn train flag, where the flag is not the field with '-' for '_'
_FLAGS = {"env_id": "--env", "T_sim": "--T", "generator": "--encoding", "replay_size": "--replay",
          "batch_size": "--batch", "time_limit_s": "--time-limit", "cpu_limit_s": "--cpu-limit",
          "quant_max": "--max", "quant_rounding": "--rounding"}
# boolean fields -> (flag when true, flag when false)
_SWITCHES = {"fast_path": ("--fast-path", "--module-path"), "quant_aware": ("--quant-aware", "")}


@dataclass(frozen=True)
class Recipe:
    """One named training recipe: the task, what it is, and the TrainConfig fields it sets."""

    name: str
    env_id: str
    description: str
    """one line: what the recipe is and where its settings come from"""
    settings: Mapping[str, Any] = field(default_factory=dict)
    """TrainConfig field -> value (every field not named keeps the qsnn train default)"""

    @property
    def command_parts(self) -> list[str]:
        """``["qsnn train", "--env CartPole-v0", "--lr 0.001", ...]``: :attr:`command` one option at a time."""
        parts = ["qsnn train", f"--env {self.env_id}"]
        return parts + [t for t in (_option_text(n, v) for n, v in self.settings.items()) if t]

    @property
    def command(self) -> str:
        """The ``qsnn train`` command line this recipe stands for (without ``-o``)."""
        return " ".join(self.command_parts)


def flag(name: str) -> str:
    """The ``qsnn train`` flag of a TrainConfig field (``batch_size`` -> ``--batch``)."""
    return _FLAGS.get(name) or _SWITCHES.get(name, (None,))[0] or "--" + name.replace("_", "-")


def _value_text(value: Any) -> str:
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, (list, tuple)):
        return ",".join(_value_text(v) for v in value)
    return str(value)


def _option_text(name: str, value: Any) -> str:
    if isinstance(value, bool):
        on, off = _SWITCHES.get(name, (flag(name), "--no-" + flag(name)[2:]))
        return on if value else off
    return f"{flag(name)} {_value_text(value)}"


PAPER_NETWORK = {"beta": 0.8, "threshold": 0.5, "reset": "subtract"}
"""Arfa, Vogginger, Mayr (arXiv:2507.23562), Table II: the hidden LIF layers of both tasks"""
PAPER_DQN = {"replay_size": 10_000, "gamma": 0.999, "lr": 1e-3, "target_update": 10,
             "target_update_unit": "episode", "eps_start": 0.5, "eps_end": 0.05, "batch_size": 128, "loss": "mse"}
"""the same paper, Table I (the DQN hyperparameters) and its mean-squared TD loss"""

RECIPES: dict[str, Recipe] = {r.name: r for r in (
    Recipe("cartpole-paper", "CartPole-v0",
           "The paper's CartPole-v0 network and DQN (Tables I and II), regular spike coding instead of Poisson",
           {"layer_sizes": [8, 64, 64, 2], "T_sim": 10, **PAPER_NETWORK, "generator": "regular",
            "feature_scale": [2.4, 3.0, 0.21, 3.0], **PAPER_DQN, "eps_decay": 0.999, "eps_decay_unit": "step",
            "train_every": 1, "max_episodes": 1000, "eval_every": 10, "eval_episodes": 20}),
    Recipe("acrobot-dqn", "Acrobot-v1",
           "The settings of the shipped acrobot.pt: the paper's Acrobot-v1 network, Double DQN, Huber loss, "
           "a target copy every 250 steps",
           {"layer_sizes": [12, 256, 256, 3], "T_sim": 20, **PAPER_NETWORK, "generator": "regular",
            "feature_scale": [1.0, 1.0, 1.0, 1.0, 2 * math.pi, 4 * math.pi], **PAPER_DQN,
            "lr": 3e-4, "loss": "huber", "double_dqn": True, "target_update": 250, "target_update_unit": "step",
            "eps_decay": 0.97, "eps_decay_unit": "episode", "train_every": 4, "max_episodes": 1860,
            "eval_every": 10, "eval_episodes": 50}),
    Recipe("acrobot-ft", "Acrobot-v1",
           "The settings of the shipped acrobot-ft.pt: the paper's Acrobot-v1 network with 40 ticks per step, "
           "policy-distilled from a float DQN teacher with a depth-2 lookahead (then convert and qsnn finetune)",
           {"layer_sizes": [12, 256, 256, 3], "T_sim": 40, **PAPER_NETWORK, "generator": "regular",
            "feature_scale": [1.0, 1.0, 1.0, 1.0, 2 * math.pi, 4 * math.pi], "method": "distill", "lookahead": 2,
            "distill_loss": "policy", "distill_epochs": 12, "distill_rounds": 14, "eval_episodes": 50,
            "time_limit_s": 3600.0}),
    Recipe("cartpole-poisson", "CartPole-v0",
           "The paper's CartPole-v0 network with its Poisson input, distilled from a float DQN teacher "
           "that trains on 500-step episodes (the shipped cartpole-poisson.pt)",
           {"layer_sizes": [8, 64, 64, 2], "T_sim": 10, **PAPER_NETWORK, "generator": "poisson",
            "feature_scale": [1.2, 1.0, 0.1, 1.0], "method": "distill", "teacher_steps": 20_000,
            "teacher_episode_steps": 500, "distill_rounds": 8, "eval_episodes": 50}),
    Recipe("cartpole-nir", "CartPole-v0",
           "The paper's CartPole-v0 network with NIR's LIF (reset to zero, no reset delay), which every NIR "
           "reader runs the same, distilled from a float DQN teacher (the shipped cartpole-nir.pt)",
           {"layer_sizes": [8, 64, 64, 2], "T_sim": 10, "beta": 0.8, "threshold": 0.5, "reset": "zero",
            "reset_delay": False, "generator": "regular", "feature_scale": [2.4, 3.0, 0.21, 3.0],
            "method": "distill", "teacher_steps": 20_000, "teacher_episode_steps": 500, "distill_rounds": 10,
            "eval_episodes": 50}),
    Recipe("cartpole-fast", "CartPole-v0",
           "The paper's CartPole-v0 network with regular input and finer input scales, distilled from a "
           "float DQN teacher trained until it plays 200; stops at a greedy 200 or after two minutes",
           {"layer_sizes": [8, 64, 64, 2], "T_sim": 10, **PAPER_NETWORK, "generator": "regular",
            "feature_scale": [1.2, 1.0, 0.1, 1.0], "method": "distill", "teacher_steps": 30_000,
            "teacher_stop_reward": 200.0, "distill_rounds": 16, "eval_episodes": 20, "stop_reward": 200.0,
            "time_limit_s": 120.0}),
)}
"""every named recipe, by name"""


def recipe_names() -> list[str]:
    """The names of the recipes, sorted."""
    return sorted(RECIPES)


def get_recipe(name: str) -> Recipe:
    """The recipe called ``name``; an unknown name is a TrainingInputError listing the valid ones."""
    try:
        return RECIPES[name]
    except KeyError:
        raise TrainingInputError(f"unknown preset {name!r}; presets: {', '.join(recipe_names())}") from None


class AppliedRecipe(NamedTuple):
    """The TrainConfig fields of a run from a recipe, and one note per recipe value the user's options replaced."""

    fields: dict[str, Any]
    notes: list[str]


def apply_recipe(recipe: Recipe, given: Mapping[str, Any], names: Mapping[str, str] | None = None) -> AppliedRecipe:
    """The recipe's settings with the explicitly ``given`` TrainConfig fields on top.

    Each given value that differs from the recipe's makes a note ("--lr 0.001 overrides preset
    acrobot-dqn's 0.0003"); a given budget replaces the recipe's budget as a whole. ``names`` maps a
    field to the option that set it (default: the ``qsnn train`` flag). A given ``env_id`` other than
    the recipe's is a TrainingInputError naming both.
    """
    def label(name: str) -> str:
        return (names or {}).get(name) or flag(name)

    env_id = given.get("env_id")
    if env_id is not None and env_id != recipe.env_id:
        raise TrainingInputError(f"preset {recipe.name} trains {recipe.env_id}; drop --env {env_id} "
                                 f"or choose another preset")
    settings = dict(recipe.settings)
    notes = []
    if any(given.get(b) is not None for b in BUDGET_FIELDS):
        dropped = {b: settings.pop(b) for b in BUDGET_FIELDS if b in settings}
        if dropped:
            mine = ", ".join(f"{label(b)} {given[b]}" for b in BUDGET_FIELDS if given.get(b) is not None)
            theirs = ", ".join(f"{label(b)} {v}" for b, v in dropped.items())
            notes.append(f"{mine} replaces preset {recipe.name}'s budget ({theirs})")
    for name, value in given.items():
        if name in settings and settings[name] != value:
            notes.append(f"{label(name)} {_value_text(value)} overrides preset {recipe.name}'s "
                         f"{_value_text(settings[name])}")
    return AppliedRecipe(fields={**settings, **given, "env_id": recipe.env_id}, notes=notes)


def recipes() -> list[Recipe]:
    """Every recipe, by name."""
    return [RECIPES[n] for n in recipe_names()]


def recipes_markdown(width: int = 100) -> str:
    """The recipes as the training guide shows them (a test keeps the guide equal to this): a table of
    name, environment and description, then the command each stands for, wrapped at ``width``."""
    lines = ["| preset | environment | what it is |", "|---|---|---|"]
    lines += [f"| `{r.name}` | {r.env_id} | {r.description} |" for r in recipes()]
    lines += ["", "The command each preset stands for:", "", "```bash"]
    for r in recipes():
        lines.append(f"# --preset {r.name}")
        row = ""
        for part in r.command_parts:
            if row and len(row) + len(part) + 3 > width:
                lines.append(row + " \\")
                row = "    "
            row += (" " if row.strip() else "") + part
        lines.append(row)
    return "\n".join([*lines, "```"])
