"""N benchmark environments stepped as one batch: ``gymnasium.make_vec("dacph/Arm2-v0", 64)``.

Each sub-environment is a full :class:`~envs.env.DACEnv` (same keywords, spaces, rewards and
info keys); its episodes match the single env's step for step (a test checks it to rounding).
What differs is the step's cost: the physics runs plant by plant (:class:`~envs.plant.PlantBatch`),
but Pi_c, the port, the momentum, the oracle, the reward and the info are computed once for the
whole batch (one batched Pinocchio RNEA per quantity, numpy on (N, n) arrays), so the Python the
env adds per sub-environment shrinks as N grows. The evaluation disturbances (obs_noise,
torque_noise, delay, impulse) run here too, each row drawing from its sub-environment's own
generator in the single env's order; the controller-side features (the shield, the observer,
excitation, R^PE, the mass error and adaptation, the gain schedule) are the single env's only.

Autoreset is gymnasium's default (``AutoresetMode.NEXT_STEP``): the step after an episode
ends resets that sub-environment and returns its first observation, with reward 0, no
termination, and the action ignored. ``autoreset_mode=AutoresetMode.DISABLED`` leaves resets to
the caller, ``reset(options={"reset_mask": mask})``: the mode TorchRL's ``GymWrapper`` wants. In
it a sub-environment whose episode ended stays as it ended until it is reset: later steps leave
it unsimulated (its action ignored) and give its last observation, reward 0, cost 0 and no
termination or truncation (its other info entries are not meaningful); batched evaluation
(experiments/evaluate.py) runs episodes that end at different steps this way.

``info`` is a dict of arrays with a leading num_envs axis (``reward_terms`` a dict of
(num_envs,) arrays that sum to the reward, with ``fall`` and ``diverged`` always present, zero
where they did not happen); every key is set for every sub-environment at every step, so there
are no ``_key`` masks.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dacph import OracleBatch, Reference, lhs_input

from .env import DACEnv
from .plant import PlantBatch

#: info keys whose rows are arrays (everything but reward_terms)
_ARRAY_KEYS = ("x", "x_d", "e_q", "pi", "u", "H", "constraint_violation", "soft_violation",
               "diverged", "qpos", "qvel", "time", "next_pi_c", "next_u_lhs", "next_u_oracle",
               "unattainable_e_pi", "pi_c", "e_pi", "u_oracle", "stale_state", "cost")


class DACVectorEnv(VectorEnv):
    """``num_envs`` DACEnv sub-environments with one batched step (module docstring).

    num_envs: how many (>= 1); every other keyword goes to each DACEnv unchanged.
    ``reset(seed=s)`` seeds sub-environment i with s + i (a list gives one seed each).
    ``envs[i]`` is sub-environment i: its plant, task, friction draws and resets are used, but
    the batched step keeps the per-step state (``plants.Q``, ``steps``, ``Z``) here, not in it.
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED)

    def __init__(self, system: str = "pendulum", num_envs: int = 8, *,
                 autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            autoreset_mode = None
        if autoreset_mode not in self.AUTORESET_MODES:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in self.AUTORESET_MODES]} "
                             "(DISABLED: reset(options={'reset_mask': mask}) resets the masked rows)")
        self.autoreset_mode = autoreset_mode
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.num_envs = N = int(num_envs)
        self.envs = [DACEnv(system, **kwargs) for _ in range(N)]
        e0 = self.envs[0]
        single = e0.single_env_features
        if single:
            raise ValueError(f"{', '.join(single)} run{'s' if len(single) == 1 else ''} in the "
                             f"single env only (gymnasium.make), not in the vector env")
        self.single_observation_space = e0.observation_space
        self.single_action_space = e0.action_space
        self.observation_space = batch_space(e0.observation_space, N)
        self.action_space = batch_space(e0.action_space, N)
        self.ph, self.lhs, self.task, self.method = e0.ph, e0.lhs, e0.task, e0.method
        self.n, self.Ts, self.max_steps = e0.n, e0.control_period, e0.max_steps
        self.plants = PlantBatch([e.plant for e in self.envs])
        self._oracle = OracleBatch(e0.ph.actuation, [e.base_friction for e in self.envs])
        n = self.n
        self._a_low, self._a_high = e0._a_low, e0._a_high
        self._K_I = getattr(self.lhs, "K_Ip", None)
        self._track = self.task.tracking
        self._unactuated = e0.unactuated
        # batch state: targets, integrator, step counters, per-episode task data
        self.Z = np.zeros((N, 2 * n))
        self.steps = np.zeros(N, dtype=np.int64)
        self.q_target = np.zeros((N, n))
        self._zeros = np.zeros((N, n))
        self._zeros.setflags(write=False)
        self._hold = Reference(self.q_target, self._zeros, self._zeros)
        self.phase = np.zeros((N, n))
        self.boundary = np.zeros(N)  # per-step evaluation cost after a fall
        self.charge = np.zeros(N)    # per-step reward charge after a fall
        self._needs_reset = np.zeros(N, bool)
        self._ended = np.zeros(N, bool)  # DISABLED mode: ended, not reset yet (left unstepped)
        self._obs = np.zeros((N,) + e0.observation_space.shape, np.float32)
        self._x = {}
        # evaluation disturbances (DACEnv._make_disturbances), row by row from each
        # sub-environment's own generator, drawn in the single env's order: torque noise, then
        # the push's signs, in the step; the measurement noise on q, then qdot, at each new state
        self._noise, self._torque_noise, self._impulse = e0.obs_noise, e0.torque_noise, e0.impulse
        self._line = np.zeros((e0.delay, N, e0.plant.nu))  # the delay line, oldest first
        self._disturbed = e0.disturbed
        self._Qm, self._QDm = np.zeros((N, n)), np.zeros((N, n))  # the measured state

    # --- reset ----------------------------------------------------------------------------
    def reset(self, *, seed=None, options: dict | None = None):
        """Reset every sub-environment, or only those in ``options["reset_mask"]`` (a bool
        array; the others keep their state and observation, and their info rows are zeros).
        Other options (``qpos``, ``qvel``) are per row when they have a leading num_envs axis."""
        super().reset(seed=seed if isinstance(seed, (int, np.integer)) else None)
        N = self.num_envs
        options = dict(options or {})
        mask = np.asarray(options.pop("reset_mask", np.ones(N, bool)), bool).reshape(-1)
        if mask.shape != (N,):
            raise ValueError(f"reset_mask must have {N} entries (one per sub-environment), got {mask.size}")
        if seed is None:
            seeds = [None] * N
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"reset needs {N} seeds (one per sub-environment), got {len(seeds)}")
        rows = np.flatnonzero(mask)
        results = {i: self.envs[i].reset(seed=seeds[i], options=self._row_options(options, i))
                   for i in rows}
        for i in rows:
            self._load_row(i)
        self._update_targets(reset=rows)
        self._needs_reset[rows] = False
        self._ended[rows] = False
        obs = self._observation()
        if not mask.all():
            obs[~mask] = self._obs[~mask]
        self._obs = obs
        info = self._stack_reset_infos([results[i][1] for i in rows], rows)
        return obs.copy(), info

    def _row_options(self, options, i):
        if not options:
            return None
        out = {}
        for key, value in options.items():
            arr = np.asarray(value, float)
            out[key] = arr[i] if arr.ndim == 2 and len(arr) == self.num_envs else arr
        return out

    def _load_row(self, i: int) -> None:
        """Take sub-environment i's freshly reset state, friction and episode targets."""
        env = self.envs[i]
        self.plants.sync_row(i)
        self._oracle.set_row(i, env.friction)
        self.Z[i] = 0.0
        self.steps[i] = 0
        self._line[:, i] = 0.0
        self.q_target[i] = env.task.q_d
        self.phase[i] = getattr(env.task, "phase", 0.0)
        self.boundary[i] = env.task.boundary_cost()
        self.charge[i] = env.task.fall_charge()

    def _stack_reset_infos(self, infos: list[dict], rows) -> dict:
        """The reset infos of ``rows`` as (num_envs, ...) arrays (zeros in the other rows)."""
        out = {}
        for k in infos[0] if infos else ():
            if k == "reward_terms":
                continue
            first = np.asarray(infos[0][k])
            out[k] = np.zeros((self.num_envs,) + first.shape, first.dtype)
            out[k][rows] = [inf[k] for inf in infos]
        out["e_pi"] = np.zeros((self.num_envs, self.n))
        out["reward_terms"] = {}
        out["reset_mask"] = np.isin(np.arange(self.num_envs), rows)
        return out

    # --- the batched step -------------------------------------------------------------------
    def _update_targets(self, *, reset=(), drawn=()) -> None:
        """State, reference, Pi_c and the baseline inputs of every row (DACEnv._update_targets),
        from the measured state under ``obs_noise``: the rows in ``reset`` take their
        sub-environment's (its reset drew it), the rows in ``drawn`` draw theirs, the others
        keep theirs."""
        ph = self.ph
        Q, QD = self.plants.Q, self.plants.QD  # fresh arrays each period, never written in place
        P = ph.momentum_batch(Q, QD)
        if self._noise is None:
            Qm, QDm, Pm = Q, QD, P
        else:
            Qm, QDm = self._Qm.copy(), self._QDm.copy()
            for i in reset:
                Qm[i], QDm[i] = self.envs[i]._qm, self.envs[i]._qdotm
            (s_q, s_v), n = self._noise, self.n
            for i in drawn:
                rng = self.envs[i].np_random
                Qm[i] = Q[i] + rng.normal(0.0, s_q, n)
                QDm[i] = QD[i] + rng.normal(0.0, s_v, n)
            self._Qm, self._QDm = Qm, QDm
            Pm = ph.momentum_batch(Qm, QDm)
        if self._track:
            ref = Reference(*self.task.sinusoid(self.q_target, self.phase, (self.steps * self.Ts)[:, None]))
            P_d = ph.momentum_batch(ref.q, ref.qdot)
        else:  # set points: one Reference over q_target (its rows change at resets)
            ref, P_d = self._hold, self._zeros
        pi_c = self.lhs.pi_c_batch(Qm, Pm, ref, QDm, self.Z)
        self._x = x = {}  # a new dict: the step still reads the previous one
        x["q"], x["qdot"], x["p"], x["ref"], x["p_d"] = Q, QD, P, ref, P_d
        x["e_q"], x["e_p"] = Q - ref.q, (P - P_d if self._track else P)
        x["qm"], x["qdotm"], x["pm"] = Qm, QDm, Pm  # what the controller sees (the true state without noise)
        if self._noise is None:
            x["e_qm"], x["e_pm"] = x["e_q"], x["e_p"]
        else:
            x["e_qm"], x["e_pm"] = Qm - ref.q, (Pm - P_d if self._track else Pm)
        x["pi_c"] = pi_c
        x["u_lhs"] = lhs_input(pi_c, ph.actuation)
        x["u_star"] = self._oracle(pi_c, QDm)

    def _observation(self) -> np.ndarray:
        x = self._x
        if self.method == "e2e":
            parts = (x["qm"], x["pm"], x["ref"].q, x["p_d"])
            if self._track:
                parts += (x["ref"].qdot, x["ref"].qddot)
        else:
            pi_c = x["pi_c"] if self._unactuated.size == 0 else x["pi_c"][:, self.envs[0].actuated]
            parts = ((x["qm"], x["pm"], x["ref"].q, x["p_d"], pi_c) if self.envs[0]._obs_target
                     else (x["qm"], x["pm"], pi_c))
        return np.concatenate(parts, axis=1, dtype=np.float32)

    def _as_action(self, u: np.ndarray) -> np.ndarray:
        if self.method == "residual":
            u = u - self._x["u_lhs"]
        elif self.envs[0]._action_is_ctrlrange:
            return u.astype(np.float32)
        return np.minimum(np.maximum(u, self._a_low), self._a_high).astype(np.float32)

    def step(self, actions):
        if not self._x:
            raise gym.error.ResetNeeded("call reset() before step() on a DACVectorEnv")
        N = self.num_envs
        a = np.asarray(actions, dtype=float)
        if a.shape != self.action_space.shape:
            try:
                a = a.reshape(self.action_space.shape)
            except ValueError:
                raise ValueError(f"actions must have shape {self.action_space.shape}, got {a.shape}") from None
        if not math.isfinite(a.sum()) and not np.isfinite(a).all():  # the sum is the cheap test
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise ValueError(f"actions must be finite; sub-environments {bad.tolist()} got "
                             f"{a[bad].tolist()}; accepted: floats in [{self.single_action_space.low}, "
                             f"{self.single_action_space.high}]")
        resetting = np.flatnonzero(self._needs_reset) if self._needs_reset.any() else ()
        reset_results = {}
        for i in resetting:
            reset_results[i] = self.envs[i].reset()
            self._load_row(i)
        idle = np.flatnonzero(self._ended) if self._ended.any() else ()
        skipped = self._needs_reset | self._ended
        rows = None if len(resetting) == 0 and len(idle) == 0 else np.flatnonzero(~skipped)

        x0 = self._x
        u_cmd = (x0["u_lhs"] + np.minimum(np.maximum(a, self._a_low), self._a_high)
                 if self.method == "residual" else a)
        pushed = ()
        if self._disturbed:
            u_cmd, pushed = self._disturb_input(u_cmd, np.arange(N) if rows is None else rows)
        u, qacc, ok = self.plants.step(u_cmd, rows)
        for i in pushed:  # a push lasts one period
            self.plants.plants[i].push(None)
        pi = self.ph.rnea_batch(x0["q"], x0["qdot"], qacc)
        e_pi = pi - x0["pi_c"]
        if self._K_I is not None:  # the integrator runs on the measured errors
            dz = np.concatenate((x0["e_qm"], x0["e_pm"]), axis=1)
            if rows is not None:
                dz[skipped] = 0.0
            self.Z = self.Z + self.Ts * dz
        if rows is None:
            self.steps += 1
        else:
            self.steps[rows] += 1
        remaining = self.max_steps - self.steps
        diverged = ~ok
        if self._noise is None:
            self._update_targets()
        else:  # rows stepped into a finite state measure it; rows reset here took their own
            stepped = ok.copy() if rows is None else np.isin(np.arange(N), rows) & ok
            self._update_targets(reset=resetting, drawn=np.flatnonzero(stepped))
        x = self._x
        if not ok.all():  # keep the last finite state of a diverged row (DACEnv does too)
            if self._noise is not None:
                self._Qm[diverged], self._QDm[diverged] = x0["qm"][diverged], x0["qdotm"][diverged]
            for key in ("q", "qdot", "p", "p_d", "e_q", "e_p", "qm", "qdotm", "pm", "e_qm", "e_pm",
                        "pi_c", "u_lhs", "u_star"):
                x[key] = np.where(diverged[:, None], x0[key], x[key])
            x["ref"] = Reference(*(np.where(diverged[:, None], r0, r) for r, r0 in
                                   zip((x["ref"].q, x["ref"].qdot, x["ref"].qddot),
                                       (x0["ref"].q, x0["ref"].qdot, x0["ref"].qddot))))

        violation, fallen = self.task.assess_batch(x["q"])
        fallen &= ok
        terms = self.task.reward_terms_batch(e_q=x["e_q"], e_p=x["e_p"], u=u, e_pi=e_pi,
                                             constraint=violation)
        any_diverged = diverged.any()
        if any_diverged:  # a diverged row pays only its "diverged" term (DACEnv does too)
            for term in terms.values():
                term[diverged] = 0.0
        cost = self.task.step_cost_batch(e_q=x["e_q"], e_p=x["e_p"], u=u, constraint=violation)
        if fallen.any():
            terms["fall"] = np.where(fallen, -self.charge * remaining, 0.0)
            cost = np.where(fallen, cost + self.boundary * remaining, cost)
        else:
            terms["fall"] = np.zeros(N)
        if any_diverged:
            terms["diverged"] = np.where(diverged, -self.charge * (remaining + 1), 0.0)
            cost = np.where(diverged, self.boundary * (remaining + 1), cost)
        else:
            terms["diverged"] = np.zeros(N)
        reward = sum(terms.values())
        terminated = fallen | diverged
        truncated = (self.steps >= self.max_steps) & ~terminated

        obs = self._observation()
        if any_diverged:
            obs[diverged] = self._obs[diverged]
        info = {
            "x": np.concatenate((x["q"], x["p"]), axis=1), "x_d": np.concatenate((x["ref"].q, x["p_d"]), axis=1),
            "e_q": x["e_q"], "pi": pi, "u": u, "reward_terms": terms,
            "H": 0.5 * np.einsum("ij,ij->i", x["qdot"], x["p"]) + self.ph.potential_batch(x["q"]),
            "constraint_violation": violation, "soft_violation": violation > 0, "diverged": diverged,
            "qpos": x["q"], "qvel": x["qdot"], "time": self.steps * self.Ts,
            "next_pi_c": x["pi_c"].copy(), "next_u_lhs": self._as_action(x["u_lhs"]),
            "next_u_oracle": self._as_action(x["u_star"]),
            "unattainable_e_pi": (np.linalg.norm(e_pi[:, self._unactuated], axis=1)
                                  if self._unactuated.size else np.zeros(N)),
            "pi_c": x0["pi_c"], "e_pi": e_pi, "u_oracle": x0["u_star"], "stale_state": diverged,
            "cost": cost,
        }
        for i, (obs_i, info_i) in reset_results.items():  # rows reset at this step
            obs[i] = obs_i
            reward[i], terminated[i], truncated[i] = 0.0, False, False
            for key in _ARRAY_KEYS:
                info[key][i] = info_i.get(key, 0.0)
            for term in terms.values():
                term[i] = 0.0
        if len(idle):  # ended rows left as they ended (DISABLED mode)
            obs[idle] = self._obs[idle]
            reward[idle], cost[idle], terminated[idle], truncated[idle] = 0.0, 0.0, False, False
            for term in terms.values():
                term[idle] = 0.0
        self._obs = obs
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._needs_reset = terminated | truncated
        else:
            self._ended |= terminated | truncated
        return obs.copy(), reward, terminated, truncated, info

    def _disturb_input(self, u_cmd: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, list[int]]:
        """DACEnv._disturb_input on the stepped ``rows``: the commands after the delay line and
        torque noise, and the rows whose plant an impulse pushes during this period."""
        u_cmd = np.array(u_cmd, float)
        if len(self._line):
            line, now = self._line, u_cmd.copy()
            u_cmd[rows] = line[0, rows]
            line[:-1, rows] = line[1:, rows]
            line[-1, rows] = now[rows]
        pushed = []
        if self._torque_noise or self._impulse is not None:
            sigma, n = self._torque_noise, self.n
            mag, every = self._impulse if self._impulse is not None else (0.0, 0)
            for i in rows:
                rng = self.envs[i].np_random
                if sigma:
                    u_cmd[i] = u_cmd[i] + rng.normal(0.0, sigma, u_cmd[i].shape)
                if every and self.steps[i] % every == every - 1:
                    self.plants.plants[i].push(mag * rng.choice((-1.0, 1.0), size=n))
                    pushed.append(i)
        return u_cmd, pushed

    def close_extras(self, **kwargs):
        for env in self.envs:
            env.close()

