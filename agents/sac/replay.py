"""A preallocated ring buffer of transitions, sampled uniformly with replacement.

Plain tensors instead of TorchRL's ``TensorDictReplayBuffer``: storing one transition there costs
about 0.18 ms and drawing a minibatch another 0.18 ms (TensorDict building and spec checks), a
tenth of a 64x64 SAC step. Here both are a few index operations. The sampler draws
``torch.randint(size, (batch,))`` from the global torch generator, as TorchRL's RandomSampler
does, so a resumed run that restores that generator draws the same minibatches.
"""
from __future__ import annotations

from typing import Any

import torch

#: field -> (trailing shape key, dtype); "obs" fields have the observation's size, "act" the
#: action's, "" a scalar per transition
FIELDS: dict[str, tuple[str, torch.dtype]] = {
    "obs": ("obs", torch.float32), "action": ("act", torch.float32),
    "reward": ("", torch.float32), "next_obs": ("obs", torch.float32),
    "terminated": ("", torch.float32),
}


class Replay:
    """Transitions (obs, action, reward, next_obs, terminated) in tensors of ``capacity`` rows.

    ``terminated`` is stored as 0/1 floats: the TD target multiplies by (1 - terminated).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity, self.obs_dim, self.act_dim = int(capacity), int(obs_dim), int(act_dim)
        dims = {"obs": (obs_dim,), "act": (act_dim,), "": ()}
        self.data = {k: torch.zeros((self.capacity, *dims[d]), dtype=t)
                     for k, (d, t) in FIELDS.items()}
        self.cursor = 0  # next row to write
        self.size = 0    # rows holding data

    def __len__(self) -> int:
        return self.size

    def extend(self, **batch: torch.Tensor) -> None:
        """Append a batch of transitions (every field of ``FIELDS``, batch-first)."""
        missing = sorted(set(FIELDS) - set(batch))
        if missing or set(batch) - set(FIELDS):
            raise ValueError(f"Replay.extend needs exactly the fields {sorted(FIELDS)}; "
                             f"got {sorted(batch)}")
        n = int(batch["obs"].reshape(-1, self.obs_dim).shape[0])
        if n > self.capacity:
            raise ValueError(f"a batch of {n} transitions does not fit a buffer of {self.capacity}")
        rows = (torch.arange(n) + self.cursor) % self.capacity if (
            self.cursor + n > self.capacity) else slice(self.cursor, self.cursor + n)
        for k, store in self.data.items():
            store[rows] = torch.as_tensor(batch[k], dtype=store.dtype).reshape(
                n, *store.shape[1:])
        self.cursor = (self.cursor + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> dict[str, torch.Tensor]:
        """A minibatch of ``batch_size`` rows drawn uniformly with replacement."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        idx = torch.randint(self.size, (batch_size,))
        return {k: v.index_select(0, idx) for k, v in self.data.items()}

    def observations(self) -> torch.Tensor:
        """Every stored observation, [size, obs_dim]."""
        return self.data["obs"][: self.size]

    # ------------------------------------------------------------- persistence
    def state_dict(self) -> dict[str, Any]:
        """The stored rows (in storage order), the cursor and the size; no unused capacity."""
        return {"data": {k: v[: self.size].clone() for k, v in self.data.items()},
                "cursor": self.cursor, "size": self.size, "capacity": self.capacity}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity {state['capacity']} (this buffer: {self.capacity})")
        n = int(state["size"])
        for k, v in self.data.items():
            v.zero_()
            v[:n] = state["data"][k]
        self.size, self.cursor = n, int(state["cursor"])
