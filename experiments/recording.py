"""Rerun recordings of rollouts and training curves (`.rrd` files), and reading them back.

Conventions (docs/design.md#rerun):

Timelines
    ``sim_time`` (duration, s), ``step`` (sequence, env steps), ``episode`` (sequence).

Entities of a rollout (names are escaped with ``rr.escape_entity_path_part``)
    ``world/{body}``
        One entity per MuJoCo body except the world body, *not* nested: its ``Transform3D`` is the
        body's world pose (``xpos`` in m, ``xquat``) recomputed from ``qpos`` with
        ``mj_kinematics``. It has ``T + 1`` rows, steps ``0..T`` (``qpos[0]`` is the reset state).
    ``world/{body}/{geom}``
        Static: the geom's pose in its body frame (``geom_pos``, ``geom_quat``) and its primitive.
        Geoms without a name are called ``geom_{i}``, bodies without a name ``body_{i}``. Geoms of
        the world body live under ``world/world/{geom}`` (``world/world`` itself has no transform,
        so these stay in the world frame).
    ``world/target/...``
        The target configuration's ghost, from ``q_d = info["x_d"][:nv]`` of each row: static
        translucent copies of the moving bodies' geoms at ``world/target/{body}/{geom}``, the
        bodies' poses at ``q_d`` (``mj_kinematics``) at ``world/target/{body}``, and the end
        effectors (``tip_points``) as points at ``world/target/tip``. Rows as for ``signals``.
    ``signals/...``
        Scalars from the per-step ``info`` dicts, one entity per component (see ``_SIGNALS``);
        ``signals/energy/{H, supplied, dissipated, external, residual}``: H and, with the
        energy ledger (env keyword ``energy=True``), its entries in J.
        ``infos[t]`` is what ``env.step`` returned after step ``t``, so it is logged at
        ``step = t + 1`` and ``sim_time = times[t + 1]``: ``T`` rows, or ``T + 1`` when a
        ``reset_info`` is given (logged at step 0).

Entities of a comparison (``save_comparison``)
    Each method's robot, ghost and signals as above, under ``world/{method}/...`` (a static
    ``Transform3D`` shifts method ``k`` by ``k * spacing`` along x, with the method's name as a
    label above it) and ``signals/{method}/...``.

Blueprints
    The time panel opens on ``sim_time``; the 3D eye looks along +y (the robots move in the x-z
    plane) from far enough to see ``reach_bounds`` of the model (of every robot, in a comparison).

Quaternions: MuJoCo stores (w, x, y, z); Rerun takes (x, y, z, w).
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import uuid
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import Chunk, RrdReader

APPLICATION_ID = "dacph"
PLANE_HALF_SIZE = 2.0
"""Half extent (m) drawn for an infinite MuJoCo plane (size 0)."""
PLANE_HALF_THICKNESS = 1e-3
"""Half thickness (m) of the thin box that draws a plane."""

_esc = rr.escape_entity_path_part

# (info key, entity prefix, slice of the vector): None slices keep the whole vector.
_SIGNALS: tuple[tuple[str, str, str | None], ...] = (
    ("x", "signals/state/q", "first_half"),
    ("x", "signals/state/p", "second_half"),
    ("x_d", "signals/state/q_d", "first_half"),
    ("x_d", "signals/state/p_d", "second_half"),
    ("pi", "signals/port/pi", None),
    ("pi_c", "signals/port/pi_c", None),
    ("e_pi", "signals/port/e_pi", None),
    ("u", "signals/control/u", None),
    ("u_oracle", "signals/control/u_oracle", None),
)

SIGNAL_GROUPS = ("state", "port", "control", "energy", "reward")
"""The ``signals/{group}`` folders; the default blueprint gives each its time series view."""

COMPARISON_SERIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Position q and target q_d", ("state/q", "state/q_d")),
    ("Momentum p", ("state/p",)),
    ("Port error e_pi", ("port/e_pi",)),
    ("Control u", ("control/u",)),
    ("Energy H", ("energy",)),
    ("Reward and its terms", ("reward",)),
)
"""Time series views of a comparison: (title, ``signals/{method}/...`` folders of every method)."""

TARGET = "target"
"""Child of a robot's root (``world`` or ``world/{method}``) that holds the target's ghost."""
TARGET_RGBA = (40, 200, 120, 90)
"""Colour of the target ghost's geoms (translucent: Rerun honours alpha for solid primitives)."""
TIP_RGBA = (40, 200, 120, 255)
"""Colour of the target's end-effector points (Rerun draws points opaque)."""

FOV_Y = math.radians(55.0)
"""Vertical field of view of Rerun's 3D eye (``Eye::DEFAULT_FOV_Y`` in the viewer)."""
VIEW_ASPECT = 1.0
"""Width / height assumed for the 3D view of the default blueprint when framing the robot."""
COMPARISON_VIEW_ASPECT = 3.5
"""Width / height assumed for the full-width 3D view of a comparison: the top half of the
window, about 3.9 in the web viewer at 1600 x 900 (with 2, five pendulums filled the middle
half of the view's width and a quarter of its height)."""
FRAME_MARGIN = 1.15
"""Slack around the framed box (1 = the box's edge touches the view's edge)."""
COMPARISON_SPACING = 1.2
"""Distance between the robots of a comparison, in widths (x) of one robot's reachable box."""


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def default_blueprint(model: mujoco.MjModel | None = None) -> rrb.Blueprint:
    """3D view of ``world/**`` on the left; state, port, control, energy, reward on the right.

    With ``model`` the 3D eye looks along +y (the robots move in the x-z plane) at the centre of
    :func:`reach_bounds`, from far enough that the whole box is in view. The time panel opens
    on ``sim_time``.
    """
    series = [
        rrb.TimeSeriesView(name=name.capitalize(), origin=f"signals/{name}")
        for name in SIGNAL_GROUPS
    ]
    eye = None if model is None else frame_eye(*reach_bounds(model), aspect=VIEW_ASPECT)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="MuJoCo", origin="world", contents="world/**", eye_controls=eye),
            rrb.Vertical(*series),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )


def comparison_blueprint(
    model: mujoco.MjModel, methods: Sequence[str], spacing: float | None = None
) -> rrb.Blueprint:
    """3D view of every method's robot on top; below, one time series view per
    :data:`COMPARISON_SERIES` entry holding that signal of every method. Opens on ``sim_time``.

    Args:
        model: The model all methods ran on (frames the 3D eye).
        methods: Method names as given to :func:`save_comparison` (unescaped), in order.
        spacing: Offset along x between neighbouring robots (m); default
            :func:`comparison_spacing`.
    """
    names = [_esc(m) for m in methods]
    series = [
        rrb.TimeSeriesView(
            name=title,
            origin="signals",
            contents=[f"signals/{m}/{folder}/**" for folder in folders for m in names],
        )
        for title, folders in COMPARISON_SERIES
    ]
    lo, hi = reach_bounds(model)
    spacing = comparison_spacing(model) if spacing is None else spacing
    hi = hi + np.array([spacing * (len(names) - 1), 0.0, 0.0])
    eye = frame_eye(lo, hi, aspect=COMPARISON_VIEW_ASPECT)
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Spatial3DView(name="MuJoCo", origin="world", contents="world/**", eye_controls=eye),
            rrb.Grid(*series, grid_columns=3),
            row_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )


def save_rollout(
    path: str | os.PathLike[str],
    mj_model: mujoco.MjModel,
    *,
    qpos: np.ndarray,
    times: np.ndarray,
    infos: Sequence[Mapping[str, Any]],
    episode: int = 0,
    recording_name: str | None = None,
    reset_info: Mapping[str, Any] | None = None,
) -> Path:
    """Write one rollout (robot and target in 3D + signals + default blueprint) to an ``.rrd``.

    The file is written under a temporary name in the same directory and renamed into place, so
    an interrupted run never leaves a half file. Parent directories are created.

    Args:
        path: Destination ``.rrd`` file.
        mj_model: The model the rollout ran on; body poses are recomputed from ``qpos``.
        qpos: Generalised positions, shape ``[T + 1, nq]`` (``qpos[0]`` after reset).
        times: Simulation time of each ``qpos`` row, shape ``[T + 1]``, seconds.
        infos: ``T`` per-step info dicts (keys ``x``, ``x_d``, ``pi``, ``pi_c``, ``e_pi``, ``u``,
            ``u_oracle``, ``H`` (J), ``reward``, ``reward_terms``); missing keys are skipped and
            ``e_pi`` is computed as ``pi - pi_c`` when absent. The first ``nv`` entries of
            ``x_d`` (the target ``q_d``) pose the target's ghost under ``world/target``.
        episode: Value on the ``episode`` timeline.
        recording_name: Name shown in the viewer (default: the file stem).
        reset_info: Optional info dict of the reset state, logged at step 0.

    Returns:
        The path of the written file.
    """
    path = Path(path)
    qpos, times = _checked_rollout(mj_model, qpos, times, infos)

    def write(rec: rr.RecordingStream) -> None:
        rec.send_recording_name(recording_name or path.stem)
        _log_robot(rec, mj_model, "world", "signals", qpos, times, infos, reset_info, episode)

    return _write_atomically(path, write, blueprint=default_blueprint(mj_model))


def save_comparison(
    path: str | os.PathLike[str],
    model: mujoco.MjModel,
    rollouts: Mapping[str, Mapping[str, Any]],
    *,
    episode: int = 0,
    recording_name: str | None = None,
    spacing: float | None = None,
) -> Path:
    """Write several methods' rollouts (e.g. from one initial state) side by side to one ``.rrd``.

    Method ``k`` (in ``rollouts`` order) has its robot and target ghost under ``world/{method}``,
    whose static ``Transform3D`` shifts it by ``k * spacing`` along x, and its signals under
    ``signals/{method}/...`` (same layout as :func:`save_rollout` below the method), each named
    ``"{method} {signal}"`` in the plots' legends. Written atomically like :func:`save_rollout`.

    Args:
        path: Destination ``.rrd`` file.
        model: The model every rollout ran on.
        rollouts: Method name -> dict with ``qpos`` ``[T + 1, nq]``, ``times`` ``[T + 1]``,
            ``infos`` (``T`` step info dicts) and optionally ``reset_info``; ``T`` may differ
            between methods (an episode that ends early).
        episode: Value on the ``episode`` timeline.
        recording_name: Name shown in the viewer (default: the file stem).
        spacing: Offset along x between neighbouring robots (m); default
            :func:`comparison_spacing`.

    Returns:
        The path of the written file.
    """
    path = Path(path)
    if not rollouts:
        raise ValueError("save_comparison needs at least one rollout")
    methods = [str(m) for m in rollouts]
    if len({_esc(m) for m in methods}) != len(methods):
        raise ValueError(f"method names collide once escaped as entity paths: {methods}")
    spacing = comparison_spacing(model) if spacing is None else float(spacing)
    checked = {}
    for method, rollout in rollouts.items():
        missing = {"qpos", "times", "infos"} - set(rollout)
        if missing:
            raise ValueError(f"rollout {method!r} lacks {sorted(missing)}")
        try:
            checked[str(method)] = _checked_rollout(
                model, rollout["qpos"], rollout["times"], rollout["infos"]
            )
        except ValueError as e:
            raise ValueError(f"rollout {method!r}: {e}") from None
    lo, hi = reach_bounds(model)
    label_at = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + 0.05 * (hi[2] - lo[2])]

    def write(rec: rr.RecordingStream) -> None:
        rec.send_recording_name(recording_name or path.stem)
        for k, method in enumerate(methods):
            root, name = f"world/{_esc(method)}", _esc(method)
            rec.log(
                root,
                rr.Transform3D(translation=[k * spacing, 0.0, 0.0]),
                rr.Points3D([label_at], radii=[1e-3], labels=[method], show_labels=True),
                static=True,
            )
            qpos, times = checked[method]
            rollout = rollouts[method]
            entities = _log_robot(
                rec, model, root, f"signals/{name}", qpos, times, rollout["infos"],
                rollout.get("reset_info"), episode,
            )
            for entity in entities:
                suffix = entity.removeprefix(f"signals/{name}/")
                rec.log(entity, rr.SeriesLines(names=[f"{method} {suffix}"]), static=True)

    blueprint = comparison_blueprint(model, methods, spacing)
    return _write_atomically(path, write, blueprint=blueprint)


def log_training_curve(
    path: str | os.PathLike[str],
    rows: Sequence[Mapping[str, Any]],
    *,
    x_key: str = "episode",
) -> Path:
    """Write a learning curve to an ``.rrd`` file as ``training/{column}`` scalars.

    Args:
        path: Destination ``.rrd`` file (written atomically).
        rows: One dict per logged point (e.g. the rows of ``metrics.csv``).
        x_key: Column giving each row's position on the ``episode`` timeline (integer).

    Numeric columns only: strings that do not parse as numbers, bools, None and non-finite
    values are skipped cell by cell.
    """
    path = Path(path)
    missing = [i for i, row in enumerate(rows) if x_key not in row]
    if missing:
        raise ValueError(f"rows {missing[:5]} have no {x_key!r} column; keys: {sorted(rows[0])}")
    columns: dict[str, tuple[list[int], list[float]]] = defaultdict(lambda: ([], []))
    for row in rows:
        x = int(row[x_key])
        for key, value in row.items():
            number = _as_number(value)
            if key != x_key and number is not None:
                columns[key][0].append(x)
                columns[key][1].append(number)

    def write(rec: rr.RecordingStream) -> None:
        rec.send_recording_name(path.stem)
        for key, (xs, values) in columns.items():
            rec.send_columns(
                f"training/{_esc(str(key))}",
                indexes=[rr.TimeColumn("episode", sequence=xs)],
                columns=rr.Scalars.columns(scalars=values),
            )

    blueprint = rrb.Blueprint(rrb.TimeSeriesView(name="Training", origin="training"))
    return _write_atomically(path, write, blueprint=blueprint)


def _write_atomically(
    path: Path, write: Callable[[rr.RecordingStream], None], *, blueprint: rrb.Blueprint
) -> Path:
    """Run ``write`` on a fresh file-backed stream at a temporary name, then rename to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()))
    try:
        rec.save(tmp, default_blueprint=blueprint)
        write(rec)
        rec.flush()
        rec.disconnect()
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _checked_rollout(
    model: mujoco.MjModel, qpos: Any, times: Any, infos: Sequence[Mapping[str, Any]]
) -> tuple[np.ndarray, np.ndarray]:
    """``qpos`` and ``times`` as float arrays, or ValueError when their shapes do not fit."""
    qpos = np.asarray(qpos, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    n_steps = len(infos)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must have shape [T+1, nq={model.nq}], got {qpos.shape}")
    if qpos.shape[0] != n_steps + 1 or times.shape != (n_steps + 1,):
        raise ValueError(
            f"with {n_steps} infos, qpos needs {n_steps + 1} rows and times shape "
            f"({n_steps + 1},); got qpos {qpos.shape}, times {times.shape}"
        )
    return qpos, times


def _log_robot(
    rec: rr.RecordingStream,
    model: mujoco.MjModel,
    root: str,
    signals_root: str,
    qpos: np.ndarray,
    times: np.ndarray,
    infos: Sequence[Mapping[str, Any]],
    reset_info: Mapping[str, Any] | None,
    episode: int,
) -> list[str]:
    """Geometry, body poses and target ghost under ``root``, signals under ``signals_root``.

    Returns the signal entities logged.
    """
    _log_geometry(rec, model, root)
    _log_body_poses(rec, model, qpos, times, episode, root)
    rows = ([reset_info] if reset_info is not None else []) + list(infos)
    first_step = 0 if reset_info is not None else 1
    _log_target(rec, model, rows, times[first_step:], first_step, episode, root)
    return _log_signals(rec, rows, times[first_step:], first_step, episode, signals_root)


def _body_name(model: mujoco.MjModel, b: int) -> str:
    return _esc(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}")


def _geom_name(model: mujoco.MjModel, g: int) -> str:
    return _esc(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}")


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) quaternion(s) to Rerun's (x, y, z, w)."""
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def geom_entity(model: mujoco.MjModel, g: int, root: str = "world") -> str:
    """Entity path of geom ``g``: ``{root}/{body}/{geom}``."""
    return f"{root}/{_body_name(model, int(model.geom_bodyid[g]))}/{_geom_name(model, g)}"


def body_entity(model: mujoco.MjModel, b: int, root: str = "world") -> str:
    """Entity path of body ``b``'s world pose: ``{root}/{body}``."""
    return f"{root}/{_body_name(model, b)}"


def target_root(model: mujoco.MjModel, root: str = "world") -> str:
    """Entity holding the target ghost: ``{root}/target`` (``{root}/target_ghost`` when a body
    is itself called ``target``, so that the ghost never hangs below that body's transform)."""
    bodies = {_body_name(model, b) for b in range(model.nbody)}
    return f"{root}/{TARGET if TARGET not in bodies else TARGET + '_ghost'}"


def _geom_primitive(
    model: mujoco.MjModel, g: int, rgba: Sequence[int] | None = None
) -> Any | None:
    """Rerun archetype drawing geom ``g`` in its own frame, or None for unsupported types.

    ``rgba`` (0..255) replaces the model's colour and draws every primitive solid (Rerun only
    honours alpha for solid fills).
    """
    size = model.geom_size[g]
    if rgba is None:
        matid = model.geom_matid[g]
        rgba_f = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
        color = np.round(np.clip(rgba_f, 0.0, 1.0) * 255).astype(np.uint8)
        fill: dict[str, Any] = {}
    else:
        color = np.asarray(rgba, dtype=np.uint8)
        fill = {"fill_mode": "solid"}
    kind = model.geom_type[g]
    gt = mujoco.mjtGeom
    if kind == gt.mjGEOM_CAPSULE:  # size = (radius, half-length); Rerun starts at the origin
        return rr.Capsules3D(
            lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[color],
            **fill,
        )
    if kind == gt.mjGEOM_CYLINDER:  # size = (radius, half-length), centred like Rerun's
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], **fill)
    if kind == gt.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid")
    if kind == gt.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if kind == gt.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if kind == gt.mjGEOM_PLANE:  # size 0 means infinite; drawn as a thin box below z = 0
        hx, hy = (s if s > 0 else PLANE_HALF_SIZE for s in size[:2])
        return rr.Boxes3D(
            half_sizes=[[hx, hy, PLANE_HALF_THICKNESS]],
            centers=[[0, 0, -PLANE_HALF_THICKNESS]],
            colors=[color],
            fill_mode="solid",
        )
    if kind == gt.mjGEOM_MESH:
        m = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        return rr.Mesh3D(
            vertex_positions=model.mesh_vert[v0 : v0 + nv],
            triangle_indices=model.mesh_face[f0 : f0 + nf],
            albedo_factor=color,
        )
    return None  # hfield, sdf: not drawn (the static transform is still logged)


def _log_geometry(rec: rr.RecordingStream, model: mujoco.MjModel, root: str = "world") -> None:
    """Static geom frames (relative to their body, m) and primitives, once."""
    for g in range(model.ngeom):
        frame = rr.Transform3D(
            translation=model.geom_pos[g], quaternion=rr.Quaternion(xyzw=_xyzw(model.geom_quat[g]))
        )
        primitive = _geom_primitive(model, g)
        extra = [primitive] if primitive is not None else []
        rec.log(geom_entity(model, g, root), frame, *extra, static=True)


def _time_columns(times: np.ndarray, steps: np.ndarray, episode: int) -> list[rr.TimeColumn]:
    """``sim_time`` (s), ``step`` and ``episode`` columns for rows at ``times`` / ``steps``."""
    return [
        rr.TimeColumn("sim_time", duration=times),
        rr.TimeColumn("step", sequence=steps),
        rr.TimeColumn("episode", sequence=np.full(len(steps), episode)),
    ]


def _kinematics(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World body positions ``[rows, nbody, 3]`` (m) and quaternions (w, x, y, z) of each row."""
    data = mujoco.MjData(model)
    xpos = np.empty((len(qpos), model.nbody, 3))
    xquat = np.empty((len(qpos), model.nbody, 4))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        xpos[t] = data.xpos
        xquat[t] = data.xquat
    return xpos, xquat


def _log_body_poses(
    rec: rr.RecordingStream,
    model: mujoco.MjModel,
    qpos: np.ndarray,
    times: np.ndarray,
    episode: int,
    root: str = "world",
) -> None:
    """World pose of every non-world body at each ``qpos`` row (steps ``0..T``)."""
    xpos, xquat = _kinematics(model, qpos)
    indexes = _time_columns(times, np.arange(len(times)), episode)
    for b in range(1, model.nbody):
        rec.send_columns(
            body_entity(model, b, root),
            indexes=indexes,
            columns=rr.Transform3D.columns(translation=xpos[:, b], quaternion=_xyzw(xquat[:, b])),
        )


def _moving_bodies(model: mujoco.MjModel) -> np.ndarray:
    """Whether each body can move: it or one of its ancestors has a joint."""
    moving = np.zeros(model.nbody, dtype=bool)
    for b in range(1, model.nbody):  # MuJoCo numbers parents before their children
        moving[b] = moving[model.body_parentid[b]] or model.body_jntnum[b] > 0
    return moving


def _quat_mat(wxyz: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(wxyz, dtype=np.float64))
    return mat.reshape(3, 3)


_AXIAL = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER))
"""Geom types with a half-length along their z axis (``size[1]``)."""


def tip_points(model: mujoco.MjModel) -> list[tuple[int, np.ndarray]]:
    """End effectors as (body, point in that body's frame, m), one or more per leaf body.

    A moving body without children contributes its sites (e.g. the arms' ``tip``), or, without
    sites, the end of its geoms farthest from the body origin (a capsule's or cylinder's far
    end, else a geom centre): the pendulum's bob, the cart-pole's pole end.
    """
    moving = _moving_bodies(model)
    parents = set(int(p) for p in model.body_parentid[1:])
    tips: list[tuple[int, np.ndarray]] = []
    for b in range(1, model.nbody):
        if b in parents or not moving[b]:
            continue
        sites = [s for s in range(model.nsite) if model.site_bodyid[s] == b]
        if sites:
            tips += [(b, model.site_pos[s].copy()) for s in sites]
            continue
        ends = [np.zeros(3)]
        for g in np.flatnonzero(model.geom_bodyid == b):
            centre = model.geom_pos[g]
            ends.append(centre.copy())
            if int(model.geom_type[g]) in _AXIAL:
                axis = _quat_mat(model.geom_quat[g])[:, 2] * model.geom_size[g][1]
                ends += [centre + axis, centre - axis]
        tips.append((b, max(ends, key=lambda e: float(np.linalg.norm(e))).copy()))
    return tips


def _log_target(
    rec: rr.RecordingStream,
    model: mujoco.MjModel,
    rows: Sequence[Mapping[str, Any]],
    times: np.ndarray,
    first_step: int,
    episode: int,
    root: str = "world",
) -> None:
    """Ghost of the target configuration ``q_d = x_d[:nv]`` of each row that has ``x_d``.

    Under :func:`target_root`: translucent static copies of the moving bodies' geoms at
    ``{target}/{body}/{geom}``, each moving body's pose ``{target}/{body}`` recomputed with
    ``mj_kinematics`` at ``qpos = q_d``, and the end effectors (:func:`tip_points`) as
    ``{target}/tip`` points, all at the rows' ``step`` / ``sim_time`` like the signals. Skipped
    for models whose ``nq != nv`` (ball or free joints: ``q_d`` is not a ``qpos``).
    """
    if model.nq != model.nv:
        return
    found = [(k, r["x_d"]) for k, r in enumerate(rows) if r.get("x_d") is not None]
    if not found:
        return
    idx = np.array([k for k, _ in found], dtype=np.int64)
    x_d = [np.ravel(np.asarray(v, dtype=np.float64)) for _, v in found]
    short = [len(v) for v in x_d if len(v) < model.nv]
    if short:
        raise ValueError(
            f"x_d must hold at least nv={model.nv} entries (q_d first), got {short[0]}"
        )
    q_d = np.array([v[: model.nv] for v in x_d])
    xpos, xquat = _kinematics(model, q_d)
    steps = np.arange(first_step, first_step + len(rows))
    indexes = _time_columns(times[idx], steps[idx], episode)
    ghost = target_root(model, root)
    moving = _moving_bodies(model)
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        primitive = _geom_primitive(model, g, rgba=TARGET_RGBA)
        if moving[b] and primitive is not None:
            frame = rr.Transform3D(
                translation=model.geom_pos[g],
                quaternion=rr.Quaternion(xyzw=_xyzw(model.geom_quat[g])),
            )
            rec.log(geom_entity(model, g, ghost), frame, primitive, static=True)
    for b in np.flatnonzero(moving):
        rec.send_columns(
            body_entity(model, int(b), ghost),
            indexes=indexes,
            columns=rr.Transform3D.columns(translation=xpos[:, b], quaternion=_xyzw(xquat[:, b])),
        )
    tips = tip_points(model)
    if not tips:
        return
    points = np.empty((len(q_d), len(tips), 3))
    for t in range(len(q_d)):
        for i, (b, local) in enumerate(tips):
            points[t, i] = xpos[t, b] + _quat_mat(xquat[t, b]) @ local
    n_points = points.shape[0] * points.shape[1]
    radius = 0.03 * max(float(model.stat.extent), 1e-3)
    columns = rr.Points3D.columns(
        positions=points.reshape(-1, 3),
        radii=np.full(n_points, radius),
        colors=np.tile(np.asarray(TIP_RGBA, dtype=np.uint8), (n_points, 1)),
    )
    rec.send_columns(
        f"{ghost}/tip", indexes=indexes, columns=columns.partition([len(tips)] * len(q_d))
    )


def reach_bounds(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box ``(lo, hi)`` (world frame, m) that holds the drawn geoms in every pose.

    Bodies without a joint in their chain keep their exact box at ``qpos0``. A moving body's
    origin lies in a ball around its first moving ancestor's origin, of radius the sum of the
    link offsets (``body_pos``), joint anchor offsets and limited slide ranges on the way; its
    geoms add their offset and bounding radius (``geom_rbound``). When every hinge turns about
    the world y axis and every slide moves in the x-z plane (the planar robots here), the y
    extent is the geoms' own. Planes are left out (they are floors); unlimited slides and free
    joints count at ``qpos0``. Without any geom, the box is ``stat.center +- stat.extent``.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    moving = _moving_bodies(model)
    jt = mujoco.mjtJoint
    centre = data.xpos.copy()
    radius = np.zeros(model.nbody)
    planar = True
    for b in range(1, model.nbody):
        p = model.body_parentid[b]
        if moving[p]:
            centre[b], radius[b] = centre[p], radius[p] + np.linalg.norm(model.body_pos[b])
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            kind, axis_y = model.jnt_type[j], abs(float(data.xaxis[j][1]))
            if kind == jt.mjJNT_HINGE or kind == jt.mjJNT_BALL:
                radius[b] += 2 * np.linalg.norm(model.jnt_pos[j])
                planar &= kind == jt.mjJNT_HINGE and axis_y > 1 - 1e-9
            elif kind == jt.mjJNT_SLIDE:
                if model.jnt_limited[j]:
                    q0 = model.qpos0[model.jnt_qposadr[j]]
                    radius[b] += float(np.max(np.abs(model.jnt_range[j] - q0)))
                planar &= axis_y < 1e-9
            else:
                planar = False
    lo, hi = [], []
    for g in range(model.ngeom):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        b = int(model.geom_bodyid[g])
        if not moving[b]:
            rot = data.geom_xmat[g].reshape(3, 3)
            mid = data.geom_xpos[g] + rot @ model.geom_aabb[g][:3]
            half = np.abs(rot) @ model.geom_aabb[g][3:]
            lo.append(mid - half)
            hi.append(mid + half)
            continue
        reach = radius[b] + np.linalg.norm(model.geom_pos[g]) + model.geom_rbound[g]
        g_lo, g_hi = centre[b] - reach, centre[b] + reach
        if planar:
            g_lo[1] = data.geom_xpos[g][1] - model.geom_rbound[g]
            g_hi[1] = data.geom_xpos[g][1] + model.geom_rbound[g]
        lo.append(g_lo)
        hi.append(g_hi)
    if not lo:
        extent = np.full(3, float(model.stat.extent))
        return model.stat.center - extent, model.stat.center + extent
    return np.min(lo, axis=0), np.max(hi, axis=0)


def comparison_spacing(model: mujoco.MjModel) -> float:
    """Offset along x (m) between neighbouring robots of a comparison: 1.2 reach-box widths."""
    lo, hi = reach_bounds(model)
    return COMPARISON_SPACING * max(float(hi[0] - lo[0]), 1e-3)


def frame_eye(lo: np.ndarray, hi: np.ndarray, *, aspect: float = VIEW_ASPECT) -> rrb.EyeControls3D:
    """Eye on the -y side looking along +y at the box centre, +z up, with the box in view.

    The distance fits the box's x-z face into Rerun's 55 degree vertical field of view of a
    view ``aspect`` times as wide as high (plus :data:`FRAME_MARGIN`), from in front of the
    box's near face.
    """
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-3)
    fit = FRAME_MARGIN * max(half[2], half[0] / aspect) / math.tan(FOV_Y / 2)
    position = centre - np.array([0.0, half[1] + fit, 0.0])
    return rrb.EyeControls3D(position=position, look_target=centre, eye_up=[0.0, 0.0, 1.0])


def _info_value(row: Mapping[str, Any], key: str) -> Any | None:
    """``row[key]``, with ``e_pi = pi - pi_c`` and the ``reward`` (the sum of the env's
    ``reward_terms``, as the env computes it) derived when absent, and ``reward_terms/NAME``."""
    if key.startswith("reward_terms/"):
        return (row.get("reward_terms") or {}).get(key.removeprefix("reward_terms/"))
    if key.startswith("energy/"):  # the energy ledger's entries (env keyword energy=True)
        return (row.get("energy") or {}).get(key.removeprefix("energy/"))
    if key == "reward" and key not in row and row.get("reward_terms"):
        try:
            return sum(float(v) for v in row["reward_terms"].values())
        except (TypeError, ValueError):
            raise ValueError(f"reward_terms must be numbers, got {row['reward_terms']!r}") from None
    if key == "e_pi" and key not in row and "pi" in row and "pi_c" in row:
        return np.subtract(np.ravel(row["pi"]), np.ravel(row["pi_c"]))
    return row.get(key)


def _signal_columns(
    rows: Sequence[Mapping[str, Any]],
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Entity path -> (indices of the rows that carry it, values): rows missing a key skip it."""

    def gather(key: str) -> tuple[np.ndarray, np.ndarray]:
        found = [(t, v) for t, r in enumerate(rows) if (v := _info_value(r, key)) is not None]
        if not found:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 0))
        idx = np.array([t for t, _ in found], dtype=np.int64)
        return idx, np.array([np.ravel(v) for _, v in found], dtype=float)

    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for key, prefix, part in _SIGNALS:
        idx, values = gather(key)
        half = values.shape[1] // 2
        if part == "first_half":
            values = values[:, :half]
        elif part == "second_half":
            values = values[:, half:]
        for i in range(values.shape[1]):
            out[f"{prefix}/{i}"] = (idx, values[:, i])
    terms = sorted({str(name) for r in rows for name in (r.get("reward_terms") or {})})
    scalars = [("H", "signals/energy/H"), ("reward", "signals/reward/total")]
    scalars += [(f"energy/{k}", f"signals/energy/{k}")
                for k in ("supplied", "dissipated", "external", "residual")]
    scalars += [(f"reward_terms/{n}", f"signals/reward/{_esc(n)}") for n in terms]
    for key, entity in scalars:
        idx, values = gather(key)
        if len(idx):
            out[entity] = (idx, values[:, 0])
    return out


def _log_signals(
    rec: rr.RecordingStream,
    rows: Sequence[Mapping[str, Any]],
    times: np.ndarray,
    first_step: int,
    episode: int,
    root: str = "signals",
) -> list[str]:
    """Scalars of ``rows[k]`` at ``step = first_step + k``, ``sim_time = times[k]`` (s).

    ``root`` replaces the leading ``signals`` of every entity; returns the entities logged.
    """
    steps = np.arange(first_step, first_step + len(rows))
    logged = []
    for entity, (idx, values) in _signal_columns(rows).items():
        entity = root + entity.removeprefix("signals")
        indexes = _time_columns(times[idx], steps[idx], episode)
        rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
        logged.append(entity)
    return logged


def _as_number(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            return None
    if isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value):
        return float(value)
    return None


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _chunks(path: str | os.PathLike[str]) -> Iterator[Chunk]:
    """User-data chunks of the first recording in ``path`` (no ``__properties``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no recording at {path}")
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.entity_path.lstrip("/").startswith("__"):
            yield chunk


def read_recording(path: str | os.PathLike[str]) -> dict[str, int]:
    """Entity path (as logged, without a leading ``/``) -> number of rows logged to it.

    A static entity logged once counts 1; a temporal entity counts one row per time point.
    """
    counts: dict[str, int] = defaultdict(int)
    for chunk in _chunks(path):
        counts[chunk.entity_path.lstrip("/")] += chunk.num_rows
    return dict(counts)


def static_entities(path: str | os.PathLike[str]) -> set[str]:
    """Entities of ``path`` that hold only static data (logged once, outside every timeline)."""
    static: set[str] = set()
    temporal: set[str] = set()
    for chunk in _chunks(path):
        (static if chunk.is_static else temporal).add(chunk.entity_path.lstrip("/"))
    return static - temporal


def has_blueprint(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` carries a default blueprint besides its recording."""
    return bool(RrdReader(Path(path)).blueprints())


def read_blueprint(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Default blueprint of ``path``: blueprint entity (no leading ``/``) -> component -> value.

    Components are named as stored (e.g. ``TimePanelBlueprint:timeline``), each with its last
    logged value as a Python object (Arrow ``to_pylist``). Empty when there is no blueprint.
    """
    reader = RrdReader(Path(path))
    out: dict[str, dict[str, Any]] = defaultdict(dict)
    for store in reader.blueprints()[:1]:
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if ":" in name and batch.num_rows:
                    out[chunk.entity_path.lstrip("/")][name] = batch.column(name)[-1].as_py()
    return dict(out)


# --------------------------------------------------------------------------------------------
# Viewing
# --------------------------------------------------------------------------------------------


def recordings_in(path: str | os.PathLike[str]) -> list[Path]:
    """The ``.rrd`` files ``path`` names: itself, or a run directory's ``rollouts/*.rrd``."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no recording or run directory at {path}")
    if path.is_file():
        if path.suffix != ".rrd":
            raise ValueError(f"{path} is not a Rerun recording; expected a .rrd file or run dir")
        return [path]
    folder = path / "rollouts" if (path / "rollouts").is_dir() else path
    files = sorted(folder.glob("*.rrd"))
    if not files:
        raise ValueError(f"no .rrd recordings in {folder} (looked for rollouts/*.rrd and *.rrd)")
    return files


def _rerun_executable() -> str:
    """The ``rerun`` CLI next to this interpreter (the venv's), else the one on PATH."""
    local = Path(sys.executable).parent / "rerun"
    found = str(local) if local.exists() else shutil.which("rerun")
    if found is None:
        raise FileNotFoundError(f"no 'rerun' executable beside {sys.executable} or on PATH")
    return found


GRPC_PORT = 9876
"""Rerun's default gRPC port, through which the web viewer receives the recordings."""


def web_viewer_url(port: int = 9090) -> str:
    """URL of the web viewer served by ``viewer_command(..., web=True, port=port)``."""
    return f"http://127.0.0.1:{port}?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A{GRPC_PORT}%2Fproxy"


def viewer_command(path: str | os.PathLike[str], web: bool = False, port: int = 9090) -> list[str]:
    """Command line that opens ``path``'s recordings in the native or (``web``) web viewer.

    With ``web=True`` the web viewer is served over HTTP on 127.0.0.1:``port`` (no browser is
    opened; reach it from another machine with an SSH tunnel); the recordings reach it through
    Rerun's gRPC proxy on 127.0.0.1:9876.
    """
    files = [str(f) for f in recordings_in(path)]
    if not web:
        return [_rerun_executable(), *files]
    if not 1 <= port <= 65535:
        raise ValueError(f"port must be in 1..65535, got {port}")
    return [
        _rerun_executable(),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--web-viewer-port",
        str(port),
        *files,
    ]


def view(path: str | os.PathLike[str], *, web: bool = False, port: int = 9090) -> int:
    """Open a recording (or a run directory's ``rollouts/*.rrd``) in Rerun; blocks until closed.

    Returns the viewer's exit status (0 after Ctrl-C).
    """
    command = viewer_command(path, web, port)
    if web:
        print(f"Rerun web viewer: {web_viewer_url(port)}  (Ctrl-C to stop)", flush=True)
    try:
        return subprocess.run(command, check=False).returncode
    except KeyboardInterrupt:
        return 0
