"""Outside methods: a controller or a learner of one's own, loaded by name and run under the
suite's protocol by ``dacph score`` (experiments/score.py; docs/your-method.md).

A method is a **factory**, named ``package.module:factory`` or ``path/to/file.py:factory``.
``factory(task)`` gets a :class:`TaskInfo` (the task's name, version, spaces and timing) and
returns either

- a **controller**: a Policy (``act(obs, info) -> action``, ``agents.policy``; with a true
  ``batched`` attribute it is called once per step on the 50 evaluation states at once), used
  as it is: no training; or
- a **learner**: an object with ``learn(make_env, budget, seed)`` (and, if it checkpoints,
  a ``checkpoints`` keyword: :class:`Checkpoints`). ``make_env()`` builds the
  task's *training* environment (its training-only keywords, its training reset stream for
  ``seed``), any number of times, all of them counting against one ``budget``
  (:class:`Budget`: episodes and env steps); a step past either raises
  :class:`BudgetExceeded`. ``learn`` returns a Policy, or a :class:`Learned` with the final
  policy and, if it can, intermediate ones (``(episode, policy)`` pairs), from which the suite
  selects on the validation states as it does for its own learners.

Every environment and policy call goes through the public contract (``envs.public``): the
observation is the ``dac`` method's, the action the physical input u; ``info`` is a
``PublicInfo``. Actions are checked at every step (:class:`CheckedPolicy`): a wrong shape or a
non-finite value is refused with the method, the task and what was expected; a value outside
the action space is clipped to it, which is where the actuators saturate for every method, and
counted (summary.json's ``actions_clipped``).
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import pickle
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from agents.policy import takes_batch
from envs.public import PublicEnv, PublicInfo


class MethodError(ValueError):
    """An outside method that cannot be run as given: one line naming the method, the task
    and what was expected."""


class BudgetExceeded(MethodError):
    """A learner stepped its training environments past the task's budget."""


@dataclass(frozen=True)
class TaskInfo:
    """What a factory is told about the task it is made for.

    name: the registry name (``pendulum``); id: the versioned id (``pendulum-v1``);
    observation_space, action_space: the ``dac`` semantics' (obs (q, p[, q_d, p_d], Pi_c),
    action u in N.m, N on the cart); control_period: s per step; episode_steps: steps of a full
    episode; n_dof, n_inputs: joints and actuated inputs; tracking: whether the target moves;
    description: the registry's line.
    """

    name: str
    id: str
    observation_space: gym.spaces.Box
    action_space: gym.spaces.Box
    control_period: float
    episode_steps: int
    n_dof: int
    n_inputs: int
    tracking: bool
    description: str
    model_path: str


def task_info(task: str) -> TaskInfo:
    """The :class:`TaskInfo` of the registered task ``task``."""
    from experiments import evaluate as ev  # noqa: PLC0415

    spec = ev.task_table()[task]
    env = ev.make_env(task, "dac")
    raw = env.unwrapped
    info = TaskInfo(name=task, id=spec.id, observation_space=env.observation_space,
                    action_space=env.action_space, control_period=float(raw.control_period),
                    episode_steps=int(raw.max_steps), n_dof=int(raw.n),
                    n_inputs=int(env.action_space.shape[0]), tracking=bool(raw.task.tracking),
                    description=spec.description, model_path=str(raw.loop.cfg.model_path))
    env.close()
    return info


@dataclass(frozen=True)
class Budget:
    """A learner's training budget on one task: at most ``episodes`` training episodes and
    ``env_steps`` environment steps (the task's budget of full-length episodes), together over
    every environment ``make_env`` built."""

    episodes: int
    env_steps: int


@dataclass
class Learned:
    """What ``learn`` may return: the final ``policy`` and ``intermediate`` ones as
    ``(episode, policy)`` pairs (the episodes done when each was taken), for the suite's
    selection on the validation states. With none, the final policy is reported."""

    policy: Any
    intermediate: list[tuple[int, Any]] = field(default_factory=list)


# ---------------------------------------------------------------------------- loading
_SPEC = re.compile(r"^(?P<target>.+):(?P<factory>[A-Za-z_][A-Za-z0-9_]*)$")


@dataclass(frozen=True)
class MethodSpec:
    """A parsed ``--method``: ``target`` a module name or a .py file, ``factory`` its
    attribute."""

    text: str
    target: str
    factory: str

    @property
    def is_file(self) -> bool:
        return self.target.endswith(".py")

    @property
    def default_name(self) -> str:
        """The method's name in run directories and tables: the file or module's last part
        (with the factory's unless it is ``make``)."""
        stem = Path(self.target).stem if self.is_file else self.target.rsplit(".", 1)[-1]
        return stem if self.factory == "make" else f"{stem}.{self.factory}"


def parse_spec(text: str) -> MethodSpec:
    """``"pkg.mod:make"`` or ``"path/file.py:make"`` as a MethodSpec; a ValueError otherwise."""
    m = _SPEC.match(text or "")
    if not m:
        raise MethodError(f"--method {text!r} is not MODULE:FACTORY or FILE.py:FACTORY (e.g. "
                          f"mypkg.controllers:make or examples/computed_torque.py:make)")
    return MethodSpec(text, m["target"], m["factory"])


def load_factory(spec: MethodSpec | str) -> Callable[[TaskInfo], Any]:
    """The factory ``spec`` names, imported; a MethodError naming the method and what failed
    (no such file or module, an import that raises, no such attribute, not callable)."""
    spec = parse_spec(spec) if isinstance(spec, str) else spec
    if spec.is_file:
        path = Path(spec.target).expanduser().resolve()
        if not path.is_file():
            raise MethodError(f"method {spec.text}: no file {spec.target}")
        name = f"dacph_method_{path.stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:8]}"
        module = sys.modules.get(name)
        if module is None:
            loader_spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(loader_spec)
            sys.modules[name] = module  # pickling and dataclasses look modules up by name
            try:
                loader_spec.loader.exec_module(module)
            except BaseException as e:
                del sys.modules[name]
                raise MethodError(f"method {spec.text}: importing {spec.target} failed: "
                                  f"{type(e).__name__}: {e}") from None
    else:
        try:
            module = importlib.import_module(spec.target)
        except ModuleNotFoundError as e:
            raise MethodError(f"method {spec.text}: no module {e.name!r} (is it on PYTHONPATH, "
                              f"or give the file: path/to/file.py:{spec.factory})") from None
        except BaseException as e:  # noqa: BLE001 - the module's own error, named
            raise MethodError(f"method {spec.text}: importing {spec.target} failed: "
                              f"{type(e).__name__}: {e}") from None
    factory = getattr(module, spec.factory, None)
    if factory is None:
        public = sorted(k for k, v in vars(module).items()
                        if callable(v) and not k.startswith("_"))
        raise MethodError(f"method {spec.text}: {spec.target} has no {spec.factory!r}; it "
                          f"defines {', '.join(public) or 'no public callable'}")
    if not callable(factory):
        raise MethodError(f"method {spec.text}: {spec.target}:{spec.factory} is a "
                          f"{type(factory).__name__}, not a callable factory(task)")
    return factory


def source_hash(spec: MethodSpec | str) -> str:
    """sha256 (16 hex digits) of the method's source file: a changed method makes its runs
    stale (experiments.provenance)."""
    spec = parse_spec(spec) if isinstance(spec, str) else spec
    if spec.is_file:
        path = Path(spec.target).expanduser().resolve()
    else:
        found = importlib.util.find_spec(spec.target.split(":")[0])
        path = Path(found.origin) if found is not None and found.origin else None
    if path is None or not path.is_file():
        return "unknown"
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def make_method(spec: MethodSpec, task: str) -> tuple[str, Any]:
    """("controller" | "learner", the factory's object) for ``task``; a MethodError when the
    factory raises or returns neither."""
    factory = load_factory(spec)
    info = task_info(task)
    try:
        obj = factory(info)
    except Exception as e:  # noqa: BLE001 - the method's own error, named
        raise MethodError(f"method {spec.text} on task {task}: the factory raised "
                          f"{type(e).__name__}: {e}") from None
    if callable(getattr(obj, "learn", None)):
        return "learner", obj
    if callable(getattr(obj, "act", None)):
        return "controller", obj
    raise MethodError(f"method {spec.text} on task {task}: the factory returned a "
                      f"{type(obj).__name__}; expected a Policy (act(obs, info) -> action) or a "
                      f"learner (learn(make_env, budget, seed))")


# ---------------------------------------------------------------------------- checked calls
class CheckedPolicy:
    """``policy`` under the public contract: it gets a PublicInfo, and its actions are checked
    (refused: a wrong shape, a non-finite value; clipped to the action space and counted: a
    value outside it). Any error it raises becomes a MethodError naming the method and the
    task."""

    def __init__(self, policy: Any, *, method: str, task: str, action_space: gym.spaces.Box
                 ) -> None:
        self.policy, self.method, self.task = policy, method, task
        self.name = method  # the name in the tables (--name), whatever the policy calls itself
        self.batched = takes_batch(policy)
        self.low = np.asarray(action_space.low, np.float32)
        self.high = np.asarray(action_space.high, np.float32)
        self.n = int(np.prod(action_space.shape))
        self.steps = 0      # rows acted on
        self.clipped = 0    # rows with a value outside the action space

    def act(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        rows = obs.shape[0] if self.batched and np.ndim(obs) == 2 else None
        try:
            a = self.policy.act(obs, PublicInfo(info))
        except Exception as e:  # noqa: BLE001 - the method's own error, named
            raise MethodError(f"method {self.method} on task {self.task}: act raised "
                              f"{type(e).__name__}: {_one(e)}") from None
        try:
            a = np.asarray(a, dtype=np.float64)
        except (TypeError, ValueError):
            raise MethodError(f"method {self.method} on task {self.task}: act returned "
                              f"{type(a).__name__} {a!r:.80}; expected an array of {self.n} "
                              f"number(s)") from None
        want = (rows, self.n) if rows is not None else (self.n,)
        if a.size != int(np.prod(want)):
            raise MethodError(f"method {self.method} on task {self.task}: act returned an "
                              f"action of shape {a.shape}; expected shape {want} (refused)")
        a = a.reshape(want)
        if not np.isfinite(a).all():
            raise MethodError(f"method {self.method} on task {self.task}: act returned a "
                              f"non-finite action {a.tolist()!s:.120} (refused); expected "
                              f"finite values in [{self.low.tolist()}, {self.high.tolist()}]")
        out = np.clip(a, self.low, self.high).astype(np.float32)
        outside = (out != a.astype(np.float32)).reshape(-1, self.n).any(axis=1)
        self.steps += outside.size
        self.clipped += int(outside.sum())
        return out


def _one(e: BaseException) -> str:
    return " ".join(str(e).split())


class _Budgeted(gym.Wrapper):
    """Counts a learner's training episodes and env steps against its budget (shared by every
    env of one ``learn``); a step past either raises BudgetExceeded."""

    def __init__(self, env: gym.Env, counter: dict[str, int], budget: Budget, *, method: str,
                 task: str) -> None:
        super().__init__(env)
        self.counter, self.budget, self.method, self.task = counter, budget, method, task
        self._fresh = False
        self._ep: dict[str, Any] | None = None

    def reset(self, **kwargs):
        self._close_episode()
        self._fresh = True
        return self.env.reset(**kwargs)

    def _close_episode(self) -> None:
        """A row of metrics.csv for the episode that just ended (or was cut off by a reset)."""
        if getattr(self, "_ep", None) is not None:
            self.counter["rows"].append(self._ep)
            self._ep = None

    def step(self, action):
        c, b = self.counter, self.budget
        episodes = c["episodes"] + self._fresh
        if episodes > b.episodes or c["env_steps"] + 1 > b.env_steps:
            c["overrun"] = (
                f"method {self.method} on task {self.task}: the learner stepped past its "
                f"budget of {b.episodes} episodes and {b.env_steps} env steps (it had used "
                f"{c['episodes']} episodes and {c['env_steps']} steps); expected learn to stop "
                f"within it (Budget)")
            raise BudgetExceeded(c["overrun"])
        if self._fresh:
            self._ep = {"episode": episodes, "env_steps": c["env_steps"], "return": 0.0,
                        "cost": 0.0, "length": 0}
        c["episodes"], self._fresh = episodes, False
        c["env_steps"] += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        ep = self._ep
        ep["return"] += float(reward)
        ep["cost"] += float(info["cost"])
        ep["length"] += 1
        ep["env_steps"] = c["env_steps"]
        if terminated or truncated:
            self._close_episode()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._close_episode()
        self.env.close()


class TrainingEnvs:
    """``make_env`` for a learner: each call a new public training env of ``task`` (the ``dac``
    semantics with the task's training keywords), its resets without a seed drawn from the
    suite's training stream for ``seed`` (the first env's from the stream itself, the k-th's
    from its k-th child), counted against ``budget`` in ``counter``."""

    def __init__(self, task: str, seed: int, budget: Budget, *, method: str,
                 counter: dict[str, Any]) -> None:
        self.task, self.seed, self.budget, self.method = task, seed, budget, method
        self.counter = counter
        self.made: list[tuple[Any, _Budgeted]] = []  # (the reset stream, the counting wrapper)
        self._restored: list[dict[str, Any]] = []  # streams to put back, one per env made

    def __call__(self) -> gym.Env:
        from experiments import evaluate as ev  # noqa: PLC0415
        from experiments.protocols.train import TRAIN_RESET_STREAM, SeededResets  # noqa: PLC0415

        k = len(self.made)
        raw = ev.make_env(self.task, "dac", training=True)
        seeded = SeededResets(raw, np.random.default_rng(
            [self.seed, TRAIN_RESET_STREAM] + ([k] if k else [])))
        if k < len(self._restored):
            seeded.restore(self._restored[k])
        counted = _Budgeted(seeded, self.counter, self.budget, method=self.method, task=self.task)
        self.made.append((seeded, counted))
        return PublicEnv(counted)

    def state(self) -> list[dict[str, Any]]:
        """Every env's reset stream, to go on from after a restart; raises MethodError while an
        episode is in progress (a checkpoint is taken between episodes)."""
        out = []
        for seeded, counted in self.made:
            if counted._ep is not None:
                raise MethodError(
                    f"method {self.method} on task {self.task}: checkpoints.save was called "
                    f"during an episode (after {counted._ep['length']} steps); expected it "
                    f"between episodes (after one ends, before or just after the next reset)")
            # just after a reset the next reset repeats its seed (the episode it began)
            out.append({"rng": seeded.rng.bit_generator.state,
                        "last_seed": seeded.last_seed if counted._fresh else None})
        return out

    def restore(self, streams: list[dict[str, Any]]) -> None:
        """The envs made from now on continue the saved streams, in the order they were made."""
        self.made, self._restored = [], list(streams)


def training_env_factory(task: str, seed: int, budget: Budget, *, method: str,
                         counter: dict[str, Any]) -> TrainingEnvs:
    """``make_env`` for a learner (:class:`TrainingEnvs`)."""
    return TrainingEnvs(task, seed, budget, method=method, counter=counter)


class Checkpoints:
    """A learner's checkpoints, given to ``learn`` as ``checkpoints=`` when its signature takes
    that keyword.

    ``save(state)`` (between episodes) keeps ``state`` (anything that pickles: the learner's
    networks, optimizer and replay buffer, its own counters) with what the suite counts: the
    budget used so far and the position of every training env's reset stream. In a run started
    again after an interruption (the same command), ``load()`` gives the last saved state back
    and puts the budget and the streams back where they were, so the run goes on as the
    uninterrupted one would; it returns None when there is no checkpoint, or when the one there
    was made by another version of the method's file or of the suite. The suite removes the
    checkpoint when the run has finished."""

    def __init__(self, path: Path, envs: TrainingEnvs, provenance: dict[str, Any]) -> None:
        self.path, self.envs, self.provenance = Path(path), envs, provenance
        self.saves = 0
        self.resumed_from: dict[str, int] | None = None

    def save(self, state: Any) -> None:
        c = self.envs.counter
        payload = {"state": state, "streams": self.envs.state(), "provenance": self.provenance,
                   "counter": {"episodes": c["episodes"], "env_steps": c["env_steps"],
                               "rows": [dict(r) for r in c["rows"]]}}
        try:
            blob = pickle.dumps(payload)
        except Exception as e:  # noqa: BLE001 - the method's state, named
            raise MethodError(f"method {self.envs.method} on task {self.envs.task}: "
                              f"checkpoints.save got a state that does not pickle "
                              f"({type(e).__name__}: {_one(e)})") from None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_bytes(blob)
        tmp.replace(self.path)  # whole or not at all
        self.saves += 1

    def load(self) -> Any:
        if self.envs.made:
            raise MethodError(f"method {self.envs.method} on task {self.envs.task}: "
                              f"checkpoints.load was called after make_env; expected it before "
                              f"the first env is made (the envs continue the saved streams)")
        if not self.path.is_file():
            return None
        payload = pickle.loads(self.path.read_bytes())
        if payload.get("provenance") != self.provenance:
            return None
        c = self.envs.counter
        c.update(episodes=payload["counter"]["episodes"], env_steps=payload["counter"]["env_steps"])
        c["rows"][:] = payload["counter"]["rows"]
        self.envs.restore(payload["streams"])
        self.resumed_from = {"episodes": c["episodes"], "env_steps": c["env_steps"]}
        return payload["state"]
