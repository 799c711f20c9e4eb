"""SAC hyperparameters: one typed dataclass, shared by every learned method (dac, e2e, residual).

Fairness (docs/design.md#methods): the defaults are chosen once for all methods; nothing here
knows which method it trains. The paper's network is 256x256 (``hidden_sizes=(256, 256)``); a
smaller one is ``--sac.hidden-sizes 64 64`` on the command line.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Literal


@dataclass(frozen=True)
class SACConfig:
    """Soft Actor-Critic: TorchRL's networks and SACLoss's parameters, updated by the fast path
    (agents/sac/fast.py) or by SACLoss itself (``implementation``)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers of the actor and of each critic (depth = number of entries)."""
    activation: Literal["relu", "tanh", "elu"] = "relu"
    """Hidden-layer activation of actor and critics."""
    critic_layer_norm: bool = True
    """LayerNorm after each hidden layer of the critics (steadier Q-learning at high update
    ratios). With ``utd_ratio=2`` it took pendulum DAC from 3 to 4 of 5 seeds settled by
    episode 15 (seeds 0-4, and 4 of 5 on fresh seeds 5-9); relapses are rarer, not gone."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the two Q-networks."""
    alpha_lr: float = 3e-3
    """Adam learning rate of log(alpha), the entropy coefficient (ignored with ``fixed_alpha``)."""
    lr_half_life: int | None = None
    """Halve all learning rates every this many gradient updates (lr = lr0 * 0.5**(u / h));
    None: constant. A function of the update count only, so it needs no scheduler state."""
    batch_size: int = 128
    """Transitions per gradient update."""
    utd_ratio: float = 2.0
    """Gradient updates per environment step (update-to-data ratio); may be fractional."""
    min_updates_per_episode: int = 400
    """At each episode end, top the updates made during that episode up to this number. Early
    episodes that end in a fall after a few steps then still teach something; long episodes are
    governed by ``utd_ratio`` alone."""
    buffer_size: int = 100_000
    """Replay buffer capacity in transitions (tensor storage in memory)."""
    init_random_frames: int = 50
    """Environment steps with uniformly random actions before the policy acts and updates begin."""
    actor_warmup: int = 0
    """Gradient updates at the start of training that train the critics only; the actor and
    alpha wait (residual policy learning's critic burn-in, Silver et al. 2018). Without it
    the first actor steps follow an untrained critic: on arm2-reach the residual policy,
    which starts at the LHS law (1.07x the oracle), fell from every evaluation state after
    its first episode of updates."""
    gamma: float = 0.99
    """Discount factor per control period."""
    tau: float = 0.02
    """Target-network smoothing: target <- (1 - tau) target + tau online, after every update."""
    alpha_init: float = 0.1
    """Initial entropy coefficient alpha."""
    fixed_alpha: bool = False
    """Keep alpha at ``alpha_init`` instead of tuning it to the entropy target."""
    target_entropy: float | None = None
    """Entropy target of the alpha tuning in nats; None = -dim(action) (TorchRL's 'auto').
    Measured in ``entropy_units``."""
    entropy_units: Literal["normalized", "physical"] = "normalized"
    """Units the entropy target is measured in. ``normalized``: of the action mapped to
    [-1, 1]^d, the convention of SAC's paper and stable-baselines3, whatever the input's range.
    ``physical``: of the action in the plant's units (N.m, N), as SACLoss computes it on a
    box [low, high]: the target then shifts by sum log(half range), +6.8 nats on the arm's
    +-30 N.m, and alpha collapsed to about 1e-18 within 15 episodes while the policy stayed
    wide (the arms never held)."""
    min_alpha: float | None = None
    """Lower clamp of alpha (None: no clamp)."""
    eval_ema: float | None = 0.005
    """The deterministic (evaluation) policy is a Polyak average of the actor's weights,
    ema <- (1 - eval_ema) ema + eval_ema actor after every update (None: the actor itself).
    Collection always uses the actor. Averaging removes the update-to-update jitter of the
    policy's output, to which regulation costs under weak LHS gains are very sensitive."""
    reward_scale: float = 0.1
    """Rewards are multiplied by this inside the loss only (returns are reported unscaled)."""
    normalize_observations: bool = True
    """Standardize observations with mean/std frozen from the initial random frames."""
    max_grad_norm: float | None = None
    """Clip each network's gradient norm to this value (None: no clipping)."""
    implementation: Literal["fast", "torchrl"] = "fast"
    """How an update computes the losses. ``fast``: plain tensor code over SACLoss's parameters
    (agents/sac/fast.py), twin critics as batched matmuls. ``torchrl``: TorchRL's SACLoss itself,
    the reference (a test checks that both give the same losses and parameters on a batch)."""
    flush_denormal: bool = True
    """Flush subnormal floats to zero while updating (``torch.set_flush_denormal``, the calling
    thread's FTZ/DAZ mode, off again after each ``update``: environment steps never run with
    it). Adam's first moment of a dead ReLU unit decays by 0.9 an update into the subnormal
    range, where every arithmetic operation on it takes a slow microcode path: a trained
    256x256 pendulum agent had 19,201 of 65,536 such entries in one layer's moment."""
    compile: bool = False
    """``torch.compile`` the fast update (inductor, CPU). Off by default: on one CPU thread it
    pays at 64x64 (1.1 -> 0.87 ms an update) but not at 256x256, and compiling takes about 15 s
    per network shape and process before the disk cache has it (``dacph bench-sac --compile``)."""

    def __post_init__(self) -> None:
        problems = []
        if not self.hidden_sizes or any(int(h) <= 0 for h in self.hidden_sizes):
            problems.append(f"hidden_sizes must be positive widths, got {self.hidden_sizes}")
        for name in ("actor_lr", "critic_lr", "alpha_lr", "tau", "alpha_init", "reward_scale"):
            if not getattr(self, name) > 0:
                problems.append(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 < self.gamma <= 1:
            problems.append(f"gamma must be in (0, 1], got {self.gamma}")
        if self.lr_half_life is not None and self.lr_half_life < 1:
            problems.append(f"lr_half_life must be >= 1 update or None, got {self.lr_half_life}")
        if self.eval_ema is not None and not 0 < self.eval_ema <= 1:
            problems.append(f"eval_ema must be in (0, 1] or None, got {self.eval_ema}")
        if self.tau > 1:
            problems.append(f"tau must be in (0, 1], got {self.tau}")
        if self.batch_size < 1 or self.buffer_size < self.batch_size:
            problems.append(f"need 1 <= batch_size <= buffer_size, got {self.batch_size}, "
                            f"{self.buffer_size}")
        if (self.utd_ratio < 0 or self.init_random_frames < 0 or self.min_updates_per_episode < 0
                or self.actor_warmup < 0):
            problems.append(f"utd_ratio, init_random_frames, min_updates_per_episode and "
                            f"actor_warmup must be >= 0, got {self.utd_ratio}, "
                            f"{self.init_random_frames}, {self.min_updates_per_episode}, "
                            f"{self.actor_warmup}")
        if self.entropy_units not in ("normalized", "physical"):
            problems.append(f"entropy_units must be 'normalized' or 'physical', got "
                            f"{self.entropy_units!r}")
        if self.implementation not in ("fast", "torchrl"):
            problems.append(f"implementation must be 'fast' or 'torchrl', got "
                            f"{self.implementation!r}")
        elif self.compile and self.implementation != "fast":
            problems.append("compile applies to implementation='fast' only (TorchRL's SACLoss "
                            "runs eager here)")
        if problems:
            raise ValueError("invalid SACConfig: " + "; ".join(problems))
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden_sizes"] = list(self.hidden_sizes)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SACConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown SACConfig fields {unknown}; known: {sorted(known)}")
        d = dict(d)
        if "hidden_sizes" in d:
            d["hidden_sizes"] = tuple(d["hidden_sizes"])
        return cls(**d)
