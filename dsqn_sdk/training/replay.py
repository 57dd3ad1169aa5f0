"""Uniform replay memory of (obs, action, reward, next_obs, terminated) in fixed numpy arrays."""

from __future__ import annotations

import numpy as np


class ReplayMemory:
    """Ring buffer; ``sample`` draws uniformly with replacement-free indices from a given Generator."""

    def __init__(self, capacity: int, obs_dim: int):
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.size = 0
        self.pos = 0

    def __len__(self) -> int:
        return self.size

    def push(self, obs, action: int, reward: float, next_obs, terminated: bool) -> None:
        i = self.pos
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator):
        idx = rng.choice(self.size, size=batch_size, replace=False)
        return self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx], self.terminated[idx]

    def state_dict(self) -> dict:
        """Tensors-and-ints form, storable in a weights_only checkpoint."""
        import torch
        n = self.size
        return {"capacity": self.capacity, "size": n, "pos": self.pos,
                "obs": torch.from_numpy(self.obs[:n].copy()), "next_obs": torch.from_numpy(self.next_obs[:n].copy()),
                "action": torch.from_numpy(self.action[:n].copy()), "reward": torch.from_numpy(self.reward[:n].copy()),
                "terminated": torch.from_numpy(self.terminated[:n].copy())}

    def load_state_dict(self, state: dict) -> None:
        n = int(state["size"])
        if n > self.capacity:
            raise ValueError(f"stored replay has {n} transitions, capacity is {self.capacity}")
        for name in ("obs", "next_obs", "action", "reward", "terminated"):
            getattr(self, name)[:n] = state[name].numpy()
        self.size = n
        self.pos = int(state["pos"]) % self.capacity if n == self.capacity else n
