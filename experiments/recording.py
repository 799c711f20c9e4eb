"""Rerun recordings of rollouts and training curves (`.rrd` files), and reading them back.

Conventions (DESIGN.md section 6):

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
    ``signals/...``
        Scalars from the per-step ``info`` dicts, one entity per component (see ``_SIGNALS``).
        ``infos[t]`` is what ``env.step`` returned after step ``t``, so it is logged at
        ``step = t + 1`` and ``sim_time = times[t + 1]``: ``T`` rows, or ``T + 1`` when a
        ``reset_info`` is given (logged at step 0).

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


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def default_blueprint() -> rrb.Blueprint:
    """3D view of ``world/**`` on the left; state, port, control, energy, reward on the right."""
    series = [
        rrb.TimeSeriesView(name=name.capitalize(), origin=f"signals/{name}")
        for name in ("state", "port", "control", "energy", "reward")
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="MuJoCo", origin="world", contents="world/**"),
            rrb.Vertical(*series),
            column_shares=[3, 2],
        ),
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
    """Write one rollout (robot in 3D + signals + default blueprint) to an ``.rrd`` file.

    The file is written under a temporary name in the same directory and renamed into place, so
    an interrupted run never leaves a half file. Parent directories are created.

    Args:
        path: Destination ``.rrd`` file.
        mj_model: The model the rollout ran on; body poses are recomputed from ``qpos``.
        qpos: Generalised positions, shape ``[T + 1, nq]`` (``qpos[0]`` after reset).
        times: Simulation time of each ``qpos`` row, shape ``[T + 1]``, seconds.
        infos: ``T`` per-step info dicts (keys ``x``, ``x_d``, ``pi``, ``pi_c``, ``e_pi``, ``u``,
            ``u_oracle``, ``H`` (J), ``reward``, ``reward_terms``); missing keys are skipped and
            ``e_pi`` is computed as ``pi - pi_c`` when absent.
        episode: Value on the ``episode`` timeline.
        recording_name: Name shown in the viewer (default: the file stem).
        reset_info: Optional info dict of the reset state, logged at step 0.

    Returns:
        The path of the written file.
    """
    path = Path(path)
    qpos = np.asarray(qpos, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    n_steps = len(infos)
    if qpos.ndim != 2 or qpos.shape[1] != mj_model.nq:
        raise ValueError(f"qpos must have shape [T+1, nq={mj_model.nq}], got {qpos.shape}")
    if qpos.shape[0] != n_steps + 1 or times.shape != (n_steps + 1,):
        raise ValueError(
            f"with {n_steps} infos, qpos needs {n_steps + 1} rows and times shape "
            f"({n_steps + 1},); got qpos {qpos.shape}, times {times.shape}"
        )

    def write(rec: rr.RecordingStream) -> None:
        rec.send_recording_name(recording_name or path.stem)
        _log_geometry(rec, mj_model)
        _log_body_poses(rec, mj_model, qpos, times, episode)
        rows = ([reset_info] if reset_info is not None else []) + list(infos)
        first_step = 0 if reset_info is not None else 1
        _log_signals(rec, rows, times[first_step:], first_step, episode)

    return _write_atomically(path, write, blueprint=default_blueprint())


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


def _body_name(model: mujoco.MjModel, b: int) -> str:
    return _esc(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}")


def _geom_name(model: mujoco.MjModel, g: int) -> str:
    return _esc(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom_{g}")


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) quaternion(s) to Rerun's (x, y, z, w)."""
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def geom_entity(model: mujoco.MjModel, g: int) -> str:
    """Entity path of geom ``g``: ``world/{body}/{geom}``."""
    return f"world/{_body_name(model, int(model.geom_bodyid[g]))}/{_geom_name(model, g)}"


def body_entity(model: mujoco.MjModel, b: int) -> str:
    """Entity path of body ``b``'s world pose: ``world/{body}``."""
    return f"world/{_body_name(model, b)}"


def _geom_primitive(model: mujoco.MjModel, g: int) -> Any | None:
    """Rerun archetype drawing geom ``g`` in its own frame, or None for unsupported types."""
    size = model.geom_size[g]
    matid = model.geom_matid[g]
    rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
    color = np.round(np.clip(rgba, 0.0, 1.0) * 255).astype(np.uint8)
    kind = model.geom_type[g]
    gt = mujoco.mjtGeom
    if kind == gt.mjGEOM_CAPSULE:  # size = (radius, half-length); Rerun starts at the origin
        return rr.Capsules3D(
            lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[color]
        )
    if kind == gt.mjGEOM_CYLINDER:  # size = (radius, half-length), centred like Rerun's
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color])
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


def _log_geometry(rec: rr.RecordingStream, model: mujoco.MjModel) -> None:
    """Static geom frames (relative to their body, m) and primitives, once."""
    for g in range(model.ngeom):
        frame = rr.Transform3D(
            translation=model.geom_pos[g], quaternion=rr.Quaternion(xyzw=_xyzw(model.geom_quat[g]))
        )
        primitive = _geom_primitive(model, g)
        extra = [primitive] if primitive is not None else []
        rec.log(geom_entity(model, g), frame, *extra, static=True)


def _time_columns(times: np.ndarray, steps: np.ndarray, episode: int) -> list[rr.TimeColumn]:
    """``sim_time`` (s), ``step`` and ``episode`` columns for rows at ``times`` / ``steps``."""
    return [
        rr.TimeColumn("sim_time", duration=times),
        rr.TimeColumn("step", sequence=steps),
        rr.TimeColumn("episode", sequence=np.full(len(steps), episode)),
    ]


def _log_body_poses(
    rec: rr.RecordingStream,
    model: mujoco.MjModel,
    qpos: np.ndarray,
    times: np.ndarray,
    episode: int,
) -> None:
    """World pose of every non-world body at each ``qpos`` row (steps ``0..T``)."""
    data = mujoco.MjData(model)
    xpos = np.empty((len(qpos), model.nbody, 3))
    xquat = np.empty((len(qpos), model.nbody, 4))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        xpos[t] = data.xpos
        xquat[t] = data.xquat
    indexes = _time_columns(times, np.arange(len(times)), episode)
    for b in range(1, model.nbody):
        rec.send_columns(
            body_entity(model, b),
            indexes=indexes,
            columns=rr.Transform3D.columns(translation=xpos[:, b], quaternion=_xyzw(xquat[:, b])),
        )


def _info_value(row: Mapping[str, Any], key: str) -> Any | None:
    """``row[key]``, with ``e_pi = pi - pi_c`` derived when absent, and ``reward_terms/NAME``."""
    if key.startswith("reward_terms/"):
        return (row.get("reward_terms") or {}).get(key.removeprefix("reward_terms/"))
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
) -> None:
    """Scalars of ``rows[k]`` at ``step = first_step + k``, ``sim_time = times[k]`` (s)."""
    steps = np.arange(first_step, first_step + len(rows))
    for entity, (idx, values) in _signal_columns(rows).items():
        indexes = _time_columns(times[idx], steps[idx], episode)
        rec.send_columns(entity, indexes=indexes, columns=rr.Scalars.columns(scalars=values))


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
