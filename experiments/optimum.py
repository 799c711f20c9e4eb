"""The known-plant optimum: trajectory optimization on the true plant from each evaluation state.

``dacph references --optimum`` writes ``leaderboard/optimum/<task>-<version>.csv`` (the
registry's version of the task): for each of the task's 50 evaluation states, the lowest
evaluation cost (``info["cost"]``, the episode's sum) found by iLQR on the plant MuJoCo simulates, with the friction the learner never sees.

- **Problem**: the episode from the evaluation state, its full length (the plant is
  deterministic and the horizon finite, so the receding horizon is the whole episode), one
  input per control period held over its physics substeps (zero-order hold, as the env applies
  it), inside the input range the env and the motors allow; the cost is the task's evaluation
  cost of every period (w_q |e_q|^2 + w_p |e_p|^2 + w_u |u|^2 + w_c f(q) at the period's end).
- **Solver**: iLQR (Gauss-Newton on the cost's residuals, Levenberg-Marquardt regularization,
  a box QP for the input limits, a backtracking line search) on the period map's derivatives by
  forward finite differences of batched ``mujoco.rollout`` calls (every period's perturbations
  of one iteration in one call), started from the cheapest of the lhs, oracle, pd and lqr
  input sequences on that state. On a swing-up task (a pole angle wrapped to [-pi, pi)) where
  that start is pd or lqr, iLQR also starts from the cheaper of pd and lqr aimed at the far
  copy of the upright (the pole swung up the other way round, ``FAR_STARTS``), and the cheaper
  result is kept: iLQR refines a swing and keeps its direction, so one start finds one side's
  optimum only. (Where the energy-shaping lhs or oracle is the cheapest start, pd and lqr do
  not swing up the far way either; docs/references.md.)
- **Score**: the optimized input sequence replayed open loop through the task's own
  environment (``dac`` method); its cost is the committed number. The rollout that gave the
  warm start is replayed too, so the committed cost is never above the best baseline's.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from experiments import evaluate as ev

__all__ = ["FAR_STARTS", "OPTIMUM_DIR", "STARTS", "SolverSettings", "every_start", "load_optimum",
           "optimize_state", "optimum_path", "regenerate", "replay_cost"]

ROOT = Path(__file__).resolve().parents[1]
OPTIMUM_DIR = ROOT / "leaderboard" / "optimum"
#: the references iLQR may start from (the committed optimum starts from the cheapest)
STARTS = ("lhs", "oracle", "pd", "lqr")
#: on a task with a wrapped pole angle: pd and lqr aimed at the far copy of the upright
FAR_STARTS = ("pd-far", "lqr-far")


@dataclass(frozen=True)
class SolverSettings:
    """iLQR's settings (one set for every task)."""

    max_iterations: int = 60
    #: stop after ``patience`` iterations in a row that improve the cost by less than this
    #: fraction
    tolerance: float = 1e-5
    patience: int = 3
    #: forward-difference step on qpos, qvel and u
    fd_eps: float = 1e-6
    #: on a plant with Coulomb friction (MuJoCo's ``frictionloss``), the step and the iteration
    #: cap instead: a step of 1e-6 sees only the stuck (or sliding) regime at the nominal, and
    #: iLQR accepts no step there; 1e-2 differences across the stick-slip (docs/references.md).
    #: The cap keeps a task's 50 states near the 15 min target on 2 cores (about 2 s of CPU an
    #: iteration there).
    coulomb_fd_eps: float = 1e-2
    coulomb_max_iterations: int = 15
    #: initial Levenberg-Marquardt regularization of Q_uu, and its bounds
    mu0: float = 1e-6
    mu_max: float = 1e6
    line_search: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1, 0.03, 0.01)
    #: on a task with a wrapped pole angle whose cheapest start is pd or lqr, also run iLQR from
    #: the cheaper of ``FAR_STARTS`` and keep the cheaper result
    far_side: bool = True


def optimum_path(task: str, version: str | None = None) -> Path:
    """The optimum file of ``task`` at ``version`` (None: the registry's current version)."""
    if version is None:
        from experiments.references import task_version  # noqa: PLC0415

        version = task_version(task)
    return OPTIMUM_DIR / f"{task}-{version}.csv"


class _Problem:
    """One evaluation state of one task: the true plant, the reference, the cost."""

    def __init__(self, task: str, seed: int):
        self.env = ev.make_env(task, "oracle")
        obs, info = self.env.reset(seed=seed)
        self.info0 = info
        u = self.env.unwrapped
        loop = u.loop
        self.loop, self.task, self.ph = loop, loop.task, loop.ph
        plant = u.plant
        self.model = plant.model  # the true plant: friction and gear written into it
        self.data = mujoco.MjData(self.model)
        self.substeps = plant.substeps
        self.T = int(u.max_steps)
        self.Ts = float(u.control_period)
        self.nq, self.nv, self.nu = self.model.nq, self.model.nv, self.model.nu
        self.lo = np.maximum(np.asarray(loop.cfg.a_low, float), plant.u_low)
        self.hi = np.minimum(np.asarray(loop.cfg.a_high, float), plant.u_high)
        self.q0, self.v0 = np.array(plant.q, float), np.array(plant.qdot, float)
        self.boundary = float(loop.boundary[0])
        W = self.task.W
        self.W = W
        # the reference at the end of every period k (time (k + 1) Ts)
        t = (np.arange(1, self.T + 1) * self.Ts)[:, None]
        if self.task.tracking:
            q_t, qd_t, _ = self.task.sinusoid(loop.q_target[0][None], loop.phase[0][None], t)
            self.q_ref = np.asarray(q_t, float)
            self.p_ref = self.ph.momentum_batch(self.q_ref, np.asarray(qd_t, float))
        else:
            self.q_ref = np.repeat(loop.q_target[:1], self.T, axis=0)
            self.p_ref = np.zeros_like(self.q_ref)
        self.fall_limit = self.task.fall_limit
        self.state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(self.model, self.state_spec)
        self._reset()
        self.s0 = self._state()

    def _reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = self.q0, self.v0
        d.qfrc_applied[:] = self.env.unwrapped.plant._bias
        mujoco.mj_forward(m, d)

    def _state(self) -> np.ndarray:
        s = np.empty(self.nstate)
        mujoco.mj_getState(self.model, self.data, s, self.state_spec)
        return s

    # --- cost ---------------------------------------------------------------------------
    def measured(self, Q: np.ndarray) -> np.ndarray:
        """Q as the environment measures it: the swing-up tasks' pole angle wrapped to
        [-pi, pi) (``Task.wrapped``), so that the cost is on the upright from either side."""
        w = self.task.wrapped
        if w is None:
            return Q
        Q = np.array(Q, float)
        Q[:, w] = np.mod(Q[:, w] + np.pi, 2.0 * np.pi) - np.pi
        return Q

    def stage_costs(self, Q: np.ndarray, V: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The evaluation cost of every period: Q, V the states at the periods' ends (T, n),
        U the applied inputs (T, nu); a fall ends the episode with the boundary charge."""
        Q = self.measured(Q)
        P = self.ph.momentum_batch(Q, V)
        e_q, e_p = Q - self.q_ref[:len(Q)], P - self.p_ref[:len(Q)]
        _, _, c, _, fallen = self.task.score_batch(Q, e_q=e_q, e_p=e_p, u=U,
                                                   e_pi=np.zeros_like(e_q))  # the env's own cost
        if fallen.any():
            k = int(np.argmax(fallen))
            c = c.copy()
            c[k] += self.boundary * (self.T - (k + 1))
            c[k + 1:] = 0.0
        return c

    def residuals(self, Q: np.ndarray, V: np.ndarray) -> np.ndarray:
        """sqrt-weighted residuals of the state cost at each period's end: (T, 2n + n), of Q
        as measured (:meth:`measured`)."""
        W = self.W
        Q = self.measured(Q)
        P = self.ph.momentum_batch(Q, V)
        e_q, e_p = Q - self.q_ref[:len(Q)], P - self.p_ref[:len(Q)]
        a = np.abs(Q if self.task._all_dofs else Q[:, self.task.dofs])
        excess = np.maximum(a - self.task.soft_limit, 0.0)
        return np.hstack([math.sqrt(W.q) * e_q, math.sqrt(W.p) * e_p,
                          math.sqrt(W.constraint) * excess])

    # --- simulation -----------------------------------------------------------------------
    def simulate(self, U: np.ndarray, *, X_nom=None, U_nom=None, K=None, alpha: float = 1.0):
        """Closed loop around a nominal (or open loop): u_k = clip(U_nom + alpha dU +
        K (x_k - x_nom)); returns (Q, V, U applied) of the T periods' ends."""
        m, d, n = self.model, self.data, self.nq
        self._reset()
        Q, V, Ua = np.empty((self.T, n)), np.empty((self.T, self.nv)), np.empty((self.T, self.nu))
        x = np.concatenate([self.q0, self.v0])
        for k in range(self.T):
            u = U[k] if K is None else U_nom[k] + alpha * U[k] + K[k] @ (x - X_nom[k])
            u = np.minimum(np.maximum(u, self.lo), self.hi)
            d.ctrl[:] = u
            mujoco.mj_step(m, d, nstep=self.substeps)
            Ua[k] = u
            Q[k], V[k] = d.qpos, d.qvel
            x = np.concatenate([Q[k], V[k]])
            if not np.isfinite(x).all():
                Q[k:], V[k:], Ua[k:] = Q[k], V[k], u
                break
        return Q, V, Ua

    def derivatives(self, X: np.ndarray, U: np.ndarray, eps: float):
        """(A, B) (T, 2n, 2n), (T, 2n, nu) of the period map at (x_k, u_k) by forward differences,
        every perturbation of every period in one batched rollout."""
        T, n, nv, nu = self.T, self.nq, self.nv, self.nu
        nx = n + nv
        k_rows = nx + nu + 1
        base = np.tile(self.s0, (T, 1))
        base[:, 1:1 + n] = X[:, :n]
        base[:, 1 + n:1 + n + nv] = X[:, n:]
        S = np.repeat(base, k_rows, axis=0).reshape(T, k_rows, -1)
        C = np.repeat(U[:, None, :], k_rows, axis=1).copy()
        for j in range(nx):
            S[:, 1 + j, 1 + j] += eps
        for j in range(nu):
            C[:, 1 + nx + j, j] += eps
        S, C = S.reshape(T * k_rows, -1), C.reshape(T * k_rows, 1, nu)
        C = np.repeat(C, self.substeps, axis=1)
        out, _ = mj_rollout.rollout(self.model, self.data, S, C, nstep=self.substeps)
        Xn = out[:, -1, 1:1 + nx].reshape(T, k_rows, nx)
        D = (Xn[:, 1:] - Xn[:, :1]) / eps  # (T, nx + nu, nx)
        return np.transpose(D[:, :nx], (0, 2, 1)), np.transpose(D[:, nx:], (0, 2, 1))

    def residual_jacobian(self, Q: np.ndarray, V: np.ndarray, eps: float):
        """(r (T, m), J (T, m, 2n)) of the residuals at the periods' ends (forward differences)."""
        T, n = Q.shape
        Q = self.measured(Q)
        r0 = self.residuals(Q, V)
        J = np.empty((T, r0.shape[1], 2 * n))
        for j in range(2 * n):
            Qp, Vp = Q.copy(), V.copy()
            h = np.full(T, eps)
            if j < n and self.task.wrapped is not None and j in self.task.wrapped:
                h[Q[:, j] + eps >= np.pi] = -eps  # a backward step where a forward one wraps
            (Qp if j < n else Vp)[:, j % n] += h
            J[:, :, j] = (self.residuals(Qp, Vp) - r0) / h[:, None]
        return r0, J


def _box_qp(H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, x0: np.ndarray,
            iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """min 1/2 x'Hx + g'x on lo <= x <= hi by projected Newton; returns (x, free mask)."""
    x = np.clip(x0, lo, hi)
    free = np.ones(len(g), bool)
    for _ in range(iterations):
        grad = g + H @ x
        clamped = ((x <= lo) & (grad > 0)) | ((x >= hi) & (grad < 0))
        free = ~clamped
        if not free.any():
            break
        step = np.zeros_like(x)
        step[free] = -np.linalg.solve(H[np.ix_(free, free)], grad[free])
        if np.max(np.abs(step)) < 1e-12:
            break
        f0 = 0.5 * x @ H @ x + g @ x
        a = 1.0
        while a > 1e-6:
            xn = np.clip(x + a * step, lo, hi)
            if 0.5 * xn @ H @ xn + g @ xn <= f0 + 1e-12:
                break
            a *= 0.5
        x = xn
    return x, free


def ilqr(prob: _Problem, U0: np.ndarray, settings: SolverSettings = SolverSettings()):
    """iLQR from the input sequence U0; returns (U, cost, iterations, history). On a plant with
    Coulomb friction it takes ``coulomb_fd_eps`` and ``coulomb_max_iterations``."""
    W, T = prob.W, prob.T
    coulomb = bool((prob.model.dof_frictionloss > 0).any())
    eps = settings.coulomb_fd_eps if coulomb else settings.fd_eps
    max_iterations = settings.coulomb_max_iterations if coulomb else settings.max_iterations
    Q, V, U = prob.simulate(U0)
    cost = float(prob.stage_costs(Q, V, U).sum())
    mu, history, it, small = settings.mu0, [cost], 0, 0
    nx = prob.nq + prob.nv
    for it in range(1, max_iterations + 1):
        X = np.hstack([np.vstack([prob.q0, Q[:-1]]), np.vstack([prob.v0, V[:-1]])])
        A, B = prob.derivatives(X, U, eps)
        r, J = prob.residual_jacobian(Q, V, eps)
        lx = 2 * np.einsum("tm,tmx->tx", r, J)   # cost of x_{k+1}
        lxx = 2 * np.einsum("tmx,tmy->txy", J, J)
        while True:
            Vx, Vxx = np.zeros(nx), np.zeros((nx, nx))
            dU, K = np.zeros_like(U), np.zeros((T, prob.nu, nx))
            ok = True
            for k in range(T - 1, -1, -1):
                # stage k: u_k's effort and the state cost of x_{k+1}, plus the value after it
                gx, Gxx = lx[k] + Vx, lxx[k] + Vxx
                Qx = A[k].T @ gx
                Qu = 2 * W.u * U[k] + B[k].T @ gx
                Qxx = A[k].T @ Gxx @ A[k]
                Quu = 2 * W.u * np.eye(prob.nu) + B[k].T @ Gxx @ B[k]
                Qux = B[k].T @ Gxx @ A[k]
                Quu_r = Quu + mu * np.eye(prob.nu)
                try:
                    np.linalg.cholesky(Quu_r)
                except np.linalg.LinAlgError:
                    ok = False
                    break
                du, free = _box_qp(Quu_r, Qu, prob.lo - U[k], prob.hi - U[k],
                                   -np.linalg.solve(Quu_r, Qu))
                Kk = np.zeros((prob.nu, nx))
                if free.any():
                    Kk[free] = -np.linalg.solve(Quu_r[np.ix_(free, free)], Qux[free])
                dU[k], K[k] = du, Kk
                Vx = Qx + Kk.T @ Quu @ du + Kk.T @ Qu + Qux.T @ du
                Vxx = Qxx + Kk.T @ Quu @ Kk + Kk.T @ Qux + Qux.T @ Kk
                Vxx = 0.5 * (Vxx + Vxx.T)
            if ok:
                break
            mu = max(mu * 10, 1e-6)
            if mu > settings.mu_max:
                return U, cost, it, history
        X_nom = np.hstack([np.vstack([prob.q0, Q[:-1]]), np.vstack([prob.v0, V[:-1]])])
        accepted = False
        for alpha in settings.line_search:
            Qn, Vn, Un = prob.simulate(dU, X_nom=X_nom, U_nom=U, K=K, alpha=alpha)
            c = float(prob.stage_costs(Qn, Vn, Un).sum())
            if c < cost:
                accepted = True
                break
        if not accepted:
            mu = mu * 10
            if mu > settings.mu_max:
                break
            continue
        mu = max(mu / 3, settings.mu0)
        improvement = (cost - c) / max(cost, 1e-300)
        Q, V, U, cost = Qn, Vn, Un, c
        history.append(cost)
        small = small + 1 if improvement < settings.tolerance else 0
        if small >= settings.patience:
            break
    return U, cost, it, history


class _OpenLoop:
    """A policy that plays a fixed input sequence (one row)."""

    name = "open-loop"

    def __init__(self, U: np.ndarray):
        self.U, self.k = np.asarray(U, float), 0

    def act(self, obs, info):
        u = self.U[min(self.k, len(self.U) - 1)]
        self.k += 1
        return u


def replay_cost(task: str, seed: int, U: np.ndarray) -> float:
    """The evaluation cost of playing ``U`` open loop from evaluation state ``seed`` through the
    task's own environment (``info["cost"]`` summed)."""
    env = ev.make_env(task, "oracle")
    return float(ev.run_episode(env, _OpenLoop(U), seed=seed).metrics["cost"])


class _FarSide:
    """A tuned reference aimed at the far copy of the upright: the wrapped pole angle is
    unwrapped along the episode and shifted by 2 pi against its first error, so the reference
    swings the pole up the other way round (from q = 2.97 to 2 pi, not to 0)."""

    def __init__(self, inner, wrapped: np.ndarray):
        self.inner, self.wrapped = inner, wrapped
        self.name = f"{inner.name}-far"
        self.prev = self.angle = self.shift = None

    def act(self, obs, info):
        x = np.array(info["x"], float)
        q = x[self.wrapped]
        if self.prev is None or float(info["time"]) == 0.0:
            self.angle = q.copy()
            self.shift = -2.0 * np.pi * np.sign(q - np.asarray(info["x_d"], float)[self.wrapped])
        else:
            self.angle = self.angle + np.mod(q - self.prev + np.pi, 2.0 * np.pi) - np.pi
        self.prev = q
        x[self.wrapped] = self.angle + self.shift
        return self.inner.act(obs, {**info, "x": x})


def _baseline_inputs(task: str, seed: int, starts: tuple[str, ...]
                     ) -> dict[str, tuple[float, np.ndarray]]:
    """(cost, applied inputs) of each of ``starts`` (of STARTS and, on a task with a wrapped
    pole angle, FAR_STARTS) from one evaluation state."""
    from agents import make_baseline  # noqa: PLC0415
    from experiments.references import make_tuned  # noqa: PLC0415

    out = {}
    for name in starts:
        env = ev.make_env(task, "oracle")
        if name in ("lhs", "oracle"):
            policy = make_baseline(name)
        elif name in FAR_STARTS:
            policy = _FarSide(make_tuned(task, name[:-len("-far")], env),
                              env.unwrapped.loop.task.wrapped)
        else:
            policy = make_tuned(task, name, env)
        roll = ev.run_episode(env, policy, seed=seed, keep_trace=True)
        U = np.array([np.asarray(i["u"], float) for i in roll.infos])
        out[name] = (float(roll.metrics["cost"]), U)
    return out


def _refine(prob: _Problem, task: str, seed: int, c0: float, U0: np.ndarray,
            settings: SolverSettings) -> tuple[float, int]:
    """iLQR from a start's applied inputs ``U0`` (cost ``c0``): (the replayed cost, never above
    ``c0``, and the iterations)."""
    if len(U0) < prob.T:  # the start fell: hold its last input for the rest
        U0 = np.vstack([U0, np.repeat(U0[-1:], prob.T - len(U0), axis=0)])
    U, _, iterations, _ = ilqr(prob, U0, settings)
    cost = replay_cost(task, seed, U)
    return (cost if cost <= c0 else c0), iterations  # not above the start (or not finite)


def optimize_state(task: str, index: int, settings: SolverSettings = SolverSettings()
                   ) -> dict[str, Any]:
    """The optimum's row of evaluation state ``index`` (0-49) of ``task``."""
    seed = ev.eval_seeds(ev.EVAL_EPISODES)[index]
    t0, c0 = time.perf_counter(), time.process_time()
    base = _baseline_inputs(task, seed, STARTS)
    prob = _Problem(task, seed)

    def refined(side: tuple[str, ...]) -> dict[str, Any]:
        start = min(side, key=lambda k: base[k][0])
        cost, iterations = _refine(prob, task, seed, *base[start], settings)
        return {"cost": cost, "warm_start": start, "warm_start_cost": base[start][0],
                "iterations": iterations}

    best = refined(STARTS)
    if (best["warm_start"] in ("pd", "lqr") and settings.far_side
            and prob.task.wrapped is not None):  # the other way round
        base.update(_baseline_inputs(task, seed, FAR_STARTS))
        far = refined(FAR_STARTS)
        best = far if far["cost"] < best["cost"] else best
    return {"index": index, "seed": seed, **best,
            "wall_s": round(time.perf_counter() - t0, 2),
            "cpu_s": round(time.process_time() - c0, 2)}


def every_start(task: str, index: int, starts: tuple[str, ...] | None = None,
                settings: SolverSettings = SolverSettings()) -> dict[str, dict[str, float]]:
    """iLQR from each of ``starts`` (None: every start of the task, lhs, oracle, pd, lqr and on
    a task with a wrapped pole angle pd-far and lqr-far) on evaluation state ``index`` of
    ``task``: per start its own cost and the replayed cost iLQR reaches from it (a check of how
    far the committed optimum, which starts from the cheapest of each side only, is from the
    local optima iLQR finds from the others)."""
    seed = ev.eval_seeds(ev.EVAL_EPISODES)[index]
    prob = _Problem(task, seed)
    known = STARTS + (FAR_STARTS if prob.task.wrapped is not None else ())
    starts = known if starts is None else starts
    bad = [s for s in starts if s not in known]
    if bad or not starts:
        raise ValueError(f"starts must be some of {known} on {task}, got {starts!r}")
    base = _baseline_inputs(task, seed, tuple(starts))
    out = {}
    for name in starts:
        cost, iterations = _refine(prob, task, seed, *base[name], settings)
        out[name] = {"start_cost": base[name][0], "cost": cost, "iterations": iterations}
    return out


def load_optimum(task: str, version: str | None = None) -> list[dict[str, Any]]:
    """The committed optimum rows of ``task`` (index, seed, cost, ...) at ``version`` (None:
    the registry's current version)."""
    from experiments.files import read_csv  # noqa: PLC0415

    path = optimum_path(task, version)
    if not path.is_file():
        raise FileNotFoundError(f"no optimum for task {task!r} at {path}; run "
                                f"`dacph references --optimum --tasks {task}`")
    rows = [r for r in read_csv(path) if not r["index"].startswith("#")]
    return [{**r, "index": int(r["index"]), "seed": int(r["seed"]), "cost": float(r["cost"])}
            for r in rows]


def _worker(args):
    task, index = args
    return optimize_state(task, index)


def regenerate(tasks: tuple[str, ...], *, states=None, workers: int = 2) -> list[Path]:
    """Compute the optimum on every evaluation state of each task (``states``: only these
    indices, written to ``<task>-<version>.partial.csv``), ``workers`` processes. Each state's row is
    kept as it ends (``<file>.inprogress``), so a call stopped part way resumes from the states
    it had, under the same solver settings."""
    import multiprocessing as mp  # noqa: PLC0415

    from tqdm import tqdm  # noqa: PLC0415

    from experiments.files import write_csv  # noqa: PLC0415
    from experiments.references import provenance  # noqa: PLC0415

    for t in tasks:
        ev.check_task(t)
    idx = list(range(ev.EVAL_EPISODES)) if states is None else [int(i) for i in states]
    bad = [i for i in idx if not 0 <= i < ev.EVAL_EPISODES]
    if bad:
        raise ValueError(f"state indices must be in 0..{ev.EVAL_EPISODES - 1}, got {bad}")
    paths = []
    start = provenance()  # the checkout the solver runs from
    ctx = mp.get_context("forkserver")
    with ctx.Pool(workers) as pool:
        for task in tasks:
            path = optimum_path(task)
            if states is not None:
                path = path.with_suffix(".partial.csv")
            # the states done by an interrupted call of the same settings, kept as they end
            done_path = path.with_name(path.name + ".inprogress")
            done = {}
            if done_path.is_file():
                from experiments.files import read_csv  # noqa: PLC0415
                done = {int(r["index"]): r for r in read_csv(done_path)
                        if r.get("settings") == repr(SolverSettings())}
            todo = [i for i in idx if i not in done]
            t0 = time.perf_counter()
            for r in tqdm(pool.imap(_worker, [(task, i) for i in todo]), total=len(idx),
                          initial=len(idx) - len(todo), desc=f"optimum {task}", unit="state"):
                done[r["index"]] = {**r, "settings": repr(SolverSettings())}
                write_csv(done_path, [done[i] for i in sorted(done)])
            wall = time.perf_counter() - t0
            prov = {**start, **{f"solver.{k}": v for k, v in asdict(SolverSettings()).items()},
                    "workers": workers, "wall_s_of_this_call": round(wall, 1)}
            rows = [{k: v for k, v in done[i].items() if k != "settings"} for i in idx]
            for r in rows:
                r["provenance"] = ""
            rows[0]["provenance"] = "; ".join(f"{k}={v}" for k, v in prov.items())
            write_csv(path, rows)
            done_path.unlink(missing_ok=True)
            paths.append(path)
    return paths
