"""DQN agent around a :class:`DSQN`: online and target networks, acting, one gradient update."""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ..encoding import Encoder
from ..torch_dsqn import DSQN, DSQNConfig
from .batch_encoding import batch_rasters
from .fast_forward import fast_q_values, supports_fast_path


def init_weights(net: DSQN, scheme: str, gain: float, generator: torch.Generator) -> None:
    """``gain``: W ~ N(0, gain / sqrt(fan_in)) (std), biases 0; ``default``: PyTorch's Linear init, kept."""
    if scheme == "default":
        return
    if scheme != "gain":
        raise ValueError(f"unknown init scheme {scheme!r}")
    with torch.no_grad():
        for fc in net.fcs:
            fc.weight.normal_(0.0, gain / fc.in_features ** 0.5, generator=generator)
            if fc.bias is not None:
                fc.bias.zero_()


class DQNAgent:
    """Online + target DSQN with Adam; ``update`` is one DQN gradient step on a replay batch."""

    def __init__(self, cfg: DSQNConfig, encoder: Encoder, *, lr: float, gamma: float, loss: str,
                 double_dqn: bool, grad_clip: float | None, fast_path: bool, init: str, init_gain: float,
                 torch_generator: torch.Generator):
        self.encoder = encoder
        self.gamma = float(gamma)
        self.loss_kind = loss
        self.double_dqn = bool(double_dqn)
        self.grad_clip = grad_clip
        self.gen = torch_generator
        self.online = DSQN(cfg)
        init_weights(self.online, init, init_gain, torch_generator)
        self.target = copy.deepcopy(self.online)
        for p in self.target.parameters():
            p.requires_grad_(False)
        ok, why = supports_fast_path(self.online)
        if fast_path and not ok:
            raise ValueError(f"fast path unavailable: {why}")
        self.fast_path = fast_path
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=lr)

    def q_values(self, net: DSQN, raster: torch.Tensor) -> torch.Tensor:
        return fast_q_values(net, raster) if self.fast_path else net(raster)

    @torch.no_grad()
    def greedy_action(self, raster: torch.Tensor) -> int:
        """raster (T, n_in) -> argmax Q (lowest index on ties, as dsqn_sdk.decoding)."""
        q = self.q_values(self.online, raster.unsqueeze(0))[0]
        return int(torch.argmax(q).item())

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    def update(self, obs, action, reward, next_obs, terminated) -> float:
        """One gradient step; bootstraps unless ``terminated`` (time-limit truncation does bootstrap)."""
        ras = batch_rasters(self.encoder, obs, self.gen)
        ras_next = batch_rasters(self.encoder, next_obs, self.gen)
        a = torch.from_numpy(action).unsqueeze(1)
        r = torch.from_numpy(reward)
        not_done = 1.0 - torch.from_numpy(terminated)
        q_sa = self.q_values(self.online, ras).gather(1, a).squeeze(1)
        with torch.no_grad():
            q_next_target = self.q_values(self.target, ras_next)
            if self.double_dqn:
                a_star = self.q_values(self.online, ras_next).argmax(1, keepdim=True)
                v_next = q_next_target.gather(1, a_star).squeeze(1)
            else:
                v_next = q_next_target.max(1).values
            target = r + self.gamma * not_done * v_next
        loss = F.mse_loss(q_sa, target) if self.loss_kind == "mse" else F.smooth_l1_loss(q_sa, target)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.grad_clip is not None:
            nn.utils.clip_grad_norm_(self.online.parameters(), self.grad_clip)
        self.optimizer.step()
        return float(loss.item())


def encode_one(encoder: Encoder, obs: np.ndarray, seed: int, episode: int, step: int) -> torch.Tensor:
    """The acting raster (T, n_in): exactly ``Encoder.raster`` with the deployment key (seed, episode, step)."""
    return torch.from_numpy(encoder.raster(obs, seed=seed, episode=episode, step=step))
