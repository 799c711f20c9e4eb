"""The Rerun recording layer: what a saved rollout holds, read back with rerun.chunk.RrdReader."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

import envs  # noqa: F401  (registers the dacph/ ids)
from experiments import recording

ASSETS = Path(__file__).resolve().parents[2] / "assets"
N_STEPS = 50
FRAME_SKIP = 10


def simulate(xml: str, n_steps: int = N_STEPS) -> tuple[mujoco.MjModel, dict]:
    """A short open-loop rollout with info dicts shaped like the environments' (x = (q, p); like
    the env's, they carry reward_terms and no total reward)."""
    model = mujoco.MjModel.from_xml_path(str(ASSETS / xml))
    data = mujoco.MjData(model)
    data.qpos[:] = 0.3
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    qpos, times, infos = [data.qpos.copy()], [data.time], []
    for t in range(n_steps):
        data.ctrl[:] = np.sin(0.1 * t)
        for _ in range(FRAME_SKIP):
            mujoco.mj_step(model, data)
        mujoco.mj_fullM(model, data, mass)
        p = mass @ data.qvel
        track, effort = -float(data.qpos @ data.qpos), -1e-3 * float(data.ctrl @ data.ctrl)
        infos.append(
            {
                "x": np.concatenate([data.qpos, p]),
                "x_d": np.zeros(2 * model.nv),
                "pi": p,
                "pi_c": 0.5 * p,
                "u": data.ctrl.copy(),
                "u_oracle": 0.9 * data.ctrl,
                "H": float(data.energy.sum()),
                "reward_terms": {"track": track, "effort": effort},
            }
        )
        qpos.append(data.qpos.copy())
        times.append(data.time)
    return model, {"qpos": np.array(qpos), "times": np.array(times), "infos": infos}


@pytest.fixture(scope="module", params=["arm2.xml", "pendulum.xml"])
def saved(request, tmp_path_factory):
    model, rollout = simulate(request.param)
    path = recording.save_rollout(
        tmp_path_factory.mktemp("rollouts") / "ep0.rrd", model, episode=3, **rollout
    )
    return model, rollout, path, recording.read_recording(path)


def body_names(model: mujoco.MjModel) -> list[str]:
    return [model.body(b).name for b in range(1, model.nbody)]


def test_every_geom_is_logged_once_as_static_geometry(saved):
    model, _, path, counts = saved
    geoms = {recording.geom_entity(model, g) for g in range(model.ngeom)}
    assert "world/world/base" in geoms  # world-body geoms sit under world/world/
    robot = {e for e in counts if e.startswith("world/") and not e.startswith("world/target/")}
    assert geoms == {e for e in robot if e.count("/") == 2}
    assert geoms <= recording.static_entities(path)
    assert all(counts[g] == 1 for g in geoms)


def test_every_body_pose_has_one_row_per_qpos_row(saved):
    model, rollout, path, counts = saved
    for name in body_names(model):
        assert counts[f"world/{name}"] == len(rollout["qpos"]) == N_STEPS + 1
        assert f"world/{name}" not in recording.static_entities(path)
    assert "world/world" not in counts  # the world body is the fixed root frame


def test_last_body_pose_is_mujocos_world_pose(saved):
    model, rollout, path, _ = saved
    data = mujoco.MjData(model)
    data.qpos[:] = rollout["qpos"][-1]
    mujoco.mj_kinematics(model, data)
    b = model.nbody - 1
    entity = "/" + recording.body_entity(model, b)
    (chunk,) = [c for c in RrdReader(path).stream().to_chunks() if c.entity_path == entity]
    batch = chunk.to_record_batch()
    translation = np.array(batch.column("Transform3D:translation")[-1].as_py()[0])
    xyzw = np.array(batch.column("Transform3D:quaternion")[-1].as_py()[0])
    np.testing.assert_allclose(translation, data.xpos[b], atol=1e-6)
    np.testing.assert_allclose(xyzw, data.xquat[b][[1, 2, 3, 0]], atol=1e-6)
    assert batch.column("step").to_pylist()[-1] == N_STEPS
    assert set(batch.column("episode").to_pylist()) == {3}


def test_signals_have_one_row_per_step(saved):
    model, _, _, counts = saved
    expected = ["signals/energy/H", "signals/reward/total", "signals/reward/track"]
    expected += ["signals/reward/effort"]
    for i in range(model.nv):
        expected += [f"signals/state/{s}/{i}" for s in ("q", "p", "q_d", "p_d")]
        expected += [f"signals/port/{s}/{i}" for s in ("pi", "pi_c", "e_pi")]
    for i in range(model.nu):
        expected += [f"signals/control/u/{i}", f"signals/control/u_oracle/{i}"]
    assert {e: counts.get(e) for e in expected} == {e: N_STEPS for e in expected}
    assert not any(e.startswith(f"signals/state/q/{model.nv}") for e in counts)


def test_file_is_a_complete_rrd_with_blueprint_and_no_temp_file(saved):
    _, _, path, _ = saved
    reader = RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["dacph"]
    assert recording.has_blueprint(path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["ep0.rrd"]


def test_reset_info_adds_step_zero_and_missing_keys_are_skipped(tmp_path):
    model, rollout = simulate("pendulum.xml", n_steps=5)
    dropped = ("u_oracle", "H")
    infos = [{k: v for k, v in i.items() if k not in dropped} for i in rollout["infos"]]
    del infos[2]["reward_terms"]
    reset_info = {"x": infos[0]["x"], "pi": infos[0]["pi"], "pi_c": infos[0]["pi_c"]}
    path = recording.save_rollout(
        tmp_path / "r.rrd", model, qpos=rollout["qpos"], times=rollout["times"], infos=infos,
        reset_info=reset_info,
    )
    counts = recording.read_recording(path)
    assert counts["signals/state/q/0"] == counts["signals/port/e_pi/0"] == 6  # reset + 5 steps
    assert counts["signals/control/u/0"] == 5
    assert counts["signals/reward/total"] == counts["signals/reward/track"] == 4
    assert "signals/control/u_oracle/0" not in counts and "signals/energy/H" not in counts


def test_e_pi_is_pi_minus_pi_c_when_absent(tmp_path):
    model, rollout = simulate("pendulum.xml", n_steps=3)
    path = recording.save_rollout(tmp_path / "r.rrd", model, **rollout)
    (chunk,) = [
        c for c in RrdReader(path).stream().to_chunks() if c.entity_path == "/signals/port/e_pi/0"
    ]
    logged = [row[0] for row in chunk.to_record_batch().column("Scalars:scalars").to_pylist()]
    expected = [0.5 * info["pi"][0] for info in rollout["infos"]]
    np.testing.assert_allclose(logged, expected)


def test_bad_input_raises_and_leaves_no_file(tmp_path):
    model, rollout = simulate("pendulum.xml", n_steps=3)
    with pytest.raises(ValueError, match="qpos needs 4 rows"):
        recording.save_rollout(
            tmp_path / "r.rrd", model, qpos=rollout["qpos"][:-1], times=rollout["times"],
            infos=rollout["infos"],
        )
    rollout["infos"][1]["reward_terms"] = {"track": "not a number"}
    with pytest.raises(ValueError):
        recording.save_rollout(tmp_path / "r.rrd", model, **rollout)
    assert list(tmp_path.iterdir()) == []


def test_training_curve_logs_numeric_columns_on_episode_timeline(tmp_path):
    rows = [{"episode": i, "return": -10.0 + i, "alpha": 0.1, "tag": "sac", "done": True}
            for i in range(0, 40, 10)]
    path = recording.log_training_curve(tmp_path / "train.rrd", rows)
    assert recording.read_recording(path) == {"training/return": 4, "training/alpha": 4}
    chunks = RrdReader(path).stream().to_chunks()
    (chunk,) = [c for c in chunks if c.entity_path == "/training/return"]
    assert chunk.to_record_batch().column("episode").to_pylist() == [0, 10, 20, 30]


def test_view_rejects_missing_paths_and_empty_run_dirs(tmp_path):
    with pytest.raises(FileNotFoundError, match="no recording or run directory"):
        recording.view(tmp_path / "nope.rrd")
    (tmp_path / "rollouts").mkdir()
    with pytest.raises(ValueError, match="no .rrd recordings"):
        recording.view(tmp_path)
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ValueError, match="not a Rerun recording"):
        recording.view(tmp_path / "config.json")


def test_viewer_command_opens_a_run_dirs_rollouts(tmp_path):
    rollouts = tmp_path / "rollouts"
    rollouts.mkdir()
    for name in ("ep1.rrd", "ep0.rrd"):
        (rollouts / name).touch()
    (rollouts / ".ep2.rrd.1234.tmp").touch()
    native = recording.viewer_command(tmp_path)
    assert Path(native[0]).name == "rerun" and Path(native[0]).exists()
    assert native[1:] == [str(rollouts / "ep0.rrd"), str(rollouts / "ep1.rrd")]
    web = recording.viewer_command(rollouts / "ep0.rrd", web=True, port=9123)
    assert web[1:] == ["--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", "9123",
                       str(rollouts / "ep0.rrd")]
    assert recording.web_viewer_url(9123).startswith("http://127.0.0.1:9123")
    with pytest.raises(ValueError, match="port"):
        recording.viewer_command(tmp_path, web=True, port=70000)


PRIMITIVES_XML = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1"/>
    <body name="thing" pos="0 0 1">
      <freejoint/>
      <geom name="box" type="box" size="0.1 0.2 0.3" rgba="1 0 0 1"/>
      <geom name="egg" type="ellipsoid" size="0.1 0.2 0.3"/>
      <geom name="can" type="cylinder" size="0.1 0.2"/>
      <geom name="tet" type="mesh" mesh="tet"/>
      <geom type="sphere" size="0.1"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_each_geom_type_gets_its_rerun_primitive(tmp_path):
    model = mujoco.MjModel.from_xml_string(PRIMITIVES_XML)
    qpos = np.tile(model.qpos0, (3, 1))
    path = recording.save_rollout(tmp_path / "p.rrd", model, qpos=qpos, times=[0.0, 0.1, 0.2],
                                  infos=[{}, {}])
    archetypes = {}
    for chunk in RrdReader(path).stream().to_chunks():
        names = chunk.to_record_batch().schema.names
        kinds = {n.split(":")[0] for n in names if ":" in n}
        archetypes[chunk.entity_path] = kinds - {"Transform3D"}
    assert archetypes["/world/world/floor"] == {"Boxes3D"}
    assert archetypes["/world/thing/box"] == {"Boxes3D"}
    assert archetypes["/world/thing/egg"] == {"Ellipsoids3D"}
    assert archetypes["/world/thing/can"] == {"Cylinders3D"}
    assert archetypes["/world/thing/tet"] == {"Mesh3D"}
    assert archetypes["/world/thing/geom_5"] == {"Ellipsoids3D"}  # unnamed sphere
    assert recording.read_recording(path)["world/thing"] == 3
    assert not any(e.startswith("signals/") for e in recording.read_recording(path))


# --------------------------------------------------------------------------------------------
# Target ghost, framing, default timeline, comparison
# --------------------------------------------------------------------------------------------

ENV_STEPS = 20
HALF_FOV = np.radians(55.0) / 2  # Rerun's vertical field of view of the 3D eye, halved


def env_rollout(env_id: str, n_steps: int = ENV_STEPS, policy: str = "oracle", **kwargs):
    """A real rollout of ``env_id`` from ``reset(seed=0)``, shaped as save_rollout takes it."""
    env = gym.make(env_id, **kwargs)
    _, info = env.reset(seed=0)
    reset_info = {k: np.array(v, copy=True) if isinstance(v, np.ndarray) else v
                  for k, v in info.items()}
    qpos, times, infos = [np.array(info["qpos"])], [info["time"]], []
    for _ in range(n_steps):
        action = info["next_u_oracle"] if policy == "oracle" else np.zeros(env.action_space.shape)
        _, _, terminated, truncated, info = env.step(action)
        infos.append({k: np.array(v, copy=True) if isinstance(v, np.ndarray) else v
                      for k, v in info.items()})
        qpos.append(np.array(info["qpos"]))
        times.append(info["time"])
        assert not (terminated or truncated)
    rollout = {"qpos": np.array(qpos), "times": np.array(times), "infos": infos,
               "reset_info": reset_info}
    return env.unwrapped.mj_model, rollout


def test_a_real_recording_logs_the_total_reward_the_env_returned(tmp_path):
    env = gym.make("dacph/Pendulum-v1")
    _, info = env.reset(seed=0)
    qpos, times, infos, rewards = [np.array(info["qpos"])], [info["time"]], [], []
    for _ in range(6):
        _, r, _, _, info = env.step(info["next_u_oracle"])
        rewards.append(r)
        infos.append(dict(info))
        qpos.append(np.array(info["qpos"]))
        times.append(info["time"])
    assert "reward" not in infos[0]  # the env's info has the terms only
    path = recording.save_rollout(tmp_path / "r.rrd", env.unwrapped.mj_model, qpos=np.array(qpos),
                                  times=np.array(times), infos=infos)
    logged = [row[0] for row in entity_column(path, "signals/reward/total", "Scalars:scalars")]
    np.testing.assert_allclose(logged, rewards, rtol=1e-6)


def entity_column(path: Path, entity: str, column: str) -> list:
    """Values of ``column`` at ``entity``, ordered by step (over all its chunks)."""
    rows = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path == "/" + entity:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                steps = batch.column("step").to_pylist() if "step" in batch.schema.names else [0]
                rows += list(zip(steps, batch.column(column).to_pylist()))
    return [value for _, value in sorted(rows, key=lambda r: r[0])]


def views(path: Path) -> dict[str, dict]:
    """Blueprint views by display name: class, contents queries and eye controls."""
    bp = recording.read_blueprint(path)
    out = {}
    for entity, components in bp.items():
        if "ViewBlueprint:display_name" in components:
            (name,) = components["ViewBlueprint:display_name"]
            out[name] = {
                "class": components["ViewBlueprint:class_identifier"][0],
                "contents": bp.get(f"{entity}/ViewContents", {}).get("ViewContents:query", []),
                "eye": bp.get(f"{entity}/EyeControls3D", {}),
            }
    return out


def sampled_geom_points(model: mujoco.MjModel, n: int = 13) -> np.ndarray:
    """Surface-ish points of every non-plane geom over a grid of joint angles (m, world)."""
    grid = np.linspace(-np.pi, np.pi, n)
    mesh = np.meshgrid(*[grid if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE else [0.0]
                         for j in range(model.njnt)])
    data, points = mujoco.MjData(model), []
    for q in np.stack([m.ravel() for m in mesh], axis=1):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for g in range(model.ngeom):
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
                continue
            rot, size = data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
            if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T:
                    points.append(data.geom_xpos[g] + rot @ (corner * size))
                continue
            axial = {int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)}
            half = size[1] if int(model.geom_type[g]) in axial else 0.0
            for end in (-half, half):  # the x-z outline of each end (radius size[0])
                centre = data.geom_xpos[g] + rot[:, 2] * end
                points += [centre + size[0] * np.array(d, dtype=float)
                           for d in ([1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, -1])]
    return np.array(points)


def view_angles(eye: dict, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal and vertical angles (rad) of ``points`` off the eye's axis, for an eye that
    looks along +y with +z up (asserted)."""
    (position,), (target,) = eye["EyeControls3D:position"], eye["EyeControls3D:look_target"]
    position, target = np.array(position), np.array(target)
    assert eye["EyeControls3D:eye_up"] == [[0.0, 0.0, 1.0]]
    np.testing.assert_allclose(position[[0, 2]], target[[0, 2]], atol=1e-6)  # along y
    assert target[1] > position[1]  # from the -y side: +x to the right, +z up
    rel = points - position
    assert np.all(rel[:, 1] > 0), "geometry behind the eye"
    return np.arctan2(np.abs(rel[:, 0]), rel[:, 1]), np.arctan2(np.abs(rel[:, 2]), rel[:, 1])


@pytest.fixture(scope="module")
def tracking(tmp_path_factory):
    model, rollout = env_rollout("dacph/Arm2-v1", task="track")
    path = recording.save_rollout(tmp_path_factory.mktemp("track") / "track.rrd", model, **rollout)
    return model, rollout, path


def test_target_ghost_has_a_pose_per_step_at_q_d(tracking):
    model, rollout, path = tracking
    counts, static = recording.read_recording(path), recording.static_entities(path)
    assert recording.target_root(model) == "world/target"
    for body in ("link1", "link2"):  # reset row + one per step, like the signals
        assert counts[f"world/target/{body}"] == ENV_STEPS + 1
        assert f"world/target/{body}" not in static
        assert f"world/target/{body}/{body}" in static  # the ghost's translucent capsule
    assert counts["world/target/tip"] == ENV_STEPS + 1
    assert "world/target/world" not in counts  # the fixed base has no ghost
    # the logged tip is the arm's "tip" site at qpos = q_d, from an independent FK of each row
    logged = np.array([row[0] for row in entity_column(path, "world/target/tip",
                                                       "Points3D:positions")])
    data, expected = mujoco.MjData(model), []
    for info in [rollout["reset_info"], *rollout["infos"]]:
        data.qpos[:] = info["x_d"][: model.nv]
        mujoco.mj_kinematics(model, data)
        expected.append(data.site_xpos[model.site("tip").id].copy())
    np.testing.assert_allclose(logged, expected, atol=1e-5)
    assert np.linalg.norm(logged[-1] - logged[0]) > 1e-3  # the tracking target moves
    # and the ghost is the target, not the robot: the arm's own tip lags behind it
    data.qpos[:] = rollout["qpos"][-1]
    mujoco.mj_kinematics(model, data)
    assert np.linalg.norm(data.site_xpos[model.site("tip").id] - logged[-1]) > 1e-3


def test_ghost_geometry_is_translucent_and_solid(tracking):
    _, _, path = tracking
    ((color,),) = entity_column(path, "world/target/link2/link2", "Capsules3D:colors")
    assert 0 < (color & 0xFF) < 255  # packed RGBA: alpha in the low byte
    ((fill,),) = entity_column(path, "world/target/link2/link2", "Capsules3D:fill_mode")
    assert fill == int(rr.components.FillMode.Solid.value)  # Rerun blends solid fills only
    ((robot,),) = entity_column(path, "world/link2/link2", "Capsules3D:colors")
    assert robot & 0xFF == 255 and robot != color  # the robot itself stays opaque, own colour


@pytest.mark.parametrize("env_id", ["dacph/Pendulum-v1", "dacph/CartPole-v1"])
def test_upright_tasks_show_the_target_upright_at_the_origin(env_id, tmp_path):
    model, rollout = env_rollout(env_id, n_steps=3)
    path = recording.save_rollout(tmp_path / "r.rrd", model, **rollout)
    tips = entity_column(path, "world/target/tip", "Points3D:positions")
    assert len(tips) == 4
    np.testing.assert_allclose(np.array(tips).reshape(-1, 3), [[0.0, 0.0, 1.0]] * 4, atol=1e-6)
    assert not np.allclose(rollout["qpos"][0], 0.0)  # the robot itself starts elsewhere


def test_blueprint_opens_on_sim_time(saved):
    _, _, path, _ = saved
    bp = recording.read_blueprint(path)
    assert bp["time_panel"]["TimePanelBlueprint:timeline"] == ["sim_time"]
    assert {"3D", "TimeSeries"} <= {v["class"] for v in views(path).values()}


@pytest.mark.parametrize("xml", ["pendulum.xml", "arm2.xml", "cartpole.xml"])
def test_3d_eye_frames_every_reachable_pose(xml, tmp_path):
    model, rollout = simulate(xml, n_steps=2)
    path = recording.save_rollout(tmp_path / "r.rrd", model, **rollout)
    horizontal, vertical = view_angles(views(path)["MuJoCo"]["eye"], sampled_geom_points(model))
    assert vertical.max() < HALF_FOV and horizontal.max() < HALF_FOV  # square view assumed
    assert max(vertical.max(), horizontal.max()) > 0.5 * HALF_FOV  # and not a speck


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    model, oracle = env_rollout("dacph/Arm2-v1")
    _, idle = env_rollout("dacph/Arm2-v1", n_steps=12, policy="zero")
    rollouts = {"oracle": oracle, "zero torque": idle}
    folder = tmp_path_factory.mktemp("compare")
    path = recording.save_comparison(folder / "cmp.rrd", model, rollouts)
    return model, rollouts, path


def test_comparison_holds_every_method_under_its_own_root(comparison):
    model, rollouts, path = comparison
    counts, static = recording.read_recording(path), recording.static_entities(path)
    for method, rollout in rollouts.items():
        m, rows = recording._esc(method), len(rollout["qpos"])
        assert rows in (ENV_STEPS + 1, 13)
        assert counts[f"world/{m}/link2"] == counts[f"world/{m}/target/link2"] == rows
        assert counts[f"world/{m}/target/tip"] == rows
        # one row per step (the reset included) and the static legend name (SeriesLines)
        assert counts[f"signals/{m}/state/q/1"] == counts[f"signals/{m}/energy/H"] == rows + 1
        assert f"signals/{m}/state/q/1" not in static
        assert {f"world/{m}/world/base", f"world/{m}/link1/link1", f"world/{m}"} <= static
        assert entity_column(path, f"world/{m}", "Points3D:labels") == [[method]]
        (name,) = entity_column(path, f"signals/{m}/control/u/0", "SeriesLines:names")
        assert name == [f"{method} control/u/0"]
    assert not any(e.startswith(("world/link", "world/target", "signals/state")) for e in counts)
    assert sorted(p.name for p in path.parent.iterdir()) == ["cmp.rrd"]


def test_comparison_places_robots_side_by_side_with_their_own_poses(comparison):
    model, rollouts, path = comparison
    offsets = [entity_column(path, f"world/{recording._esc(m)}", "Transform3D:translation")[0][0]
               for m in rollouts]
    assert offsets[0] == [0.0, 0.0, 0.0] and offsets[1][1:] == [0.0, 0.0]
    assert offsets[1][0] > 2 * 1.0 + 0.05  # two 0.5 m links either way: the arms never overlap
    data, b = mujoco.MjData(model), model.body("link2").id
    last = []
    for method, rollout in rollouts.items():
        data.qpos[:] = rollout["qpos"][-1]
        mujoco.mj_kinematics(model, data)
        logged = entity_column(path, f"world/{recording._esc(method)}/link2",
                               "Transform3D:translation")[-1][0]
        np.testing.assert_allclose(logged, data.xpos[b], atol=1e-6)
        last.append(data.xpos[b].copy())
    assert np.linalg.norm(last[0] - last[1]) > 1e-3  # the methods really differ


def test_comparison_blueprint_compares_methods_and_frames_all_robots(comparison):
    model, rollouts, path = comparison
    bp, vs = recording.read_blueprint(path), views(path)
    assert bp["time_panel"]["TimePanelBlueprint:timeline"] == ["sim_time"]
    series = {name: v["contents"] for name, v in vs.items() if v["class"] == "TimeSeries"}
    assert len(series) == len(recording.COMPARISON_SERIES)
    for contents in series.values():
        for method in rollouts:
            assert any(f"signals/{recording._esc(method)}/" in c for c in contents)
    offsets = [entity_column(path, f"world/{recording._esc(m)}", "Transform3D:translation")[0][0]
               for m in rollouts]
    points = np.concatenate([sampled_geom_points(model) + o for o in offsets])
    horizontal, vertical = view_angles(vs["MuJoCo"]["eye"], points)
    assert vertical.max() < HALF_FOV
    assert horizontal.max() < np.arctan(recording.COMPARISON_VIEW_ASPECT * np.tan(HALF_FOV))


def test_comparison_rejects_bad_input_and_leaves_no_file(tmp_path):
    model, rollout = simulate("arm2.xml", n_steps=3)
    with pytest.raises(ValueError, match="at least one"):
        recording.save_comparison(tmp_path / "c.rrd", model, {})
    bad = dict(rollout, qpos=rollout["qpos"][:-1])
    with pytest.raises(ValueError, match="'b'.*qpos needs 4 rows"):
        recording.save_comparison(tmp_path / "c.rrd", model, {"a": rollout, "b": bad})
    with pytest.raises(ValueError, match="lacks"):
        recording.save_comparison(tmp_path / "c.rrd", model, {"a": {"qpos": rollout["qpos"]}})
    assert list(tmp_path.iterdir()) == []


def test_a_short_x_d_raises_and_rows_without_x_d_get_no_ghost(tmp_path):
    model, rollout = simulate("arm2.xml", n_steps=4)
    rollout["infos"][1]["x_d"] = np.zeros(1)
    with pytest.raises(ValueError, match="x_d must hold at least nv=2"):
        recording.save_rollout(tmp_path / "r.rrd", model, **rollout)
    assert list(tmp_path.iterdir()) == []
    del rollout["infos"][1]["x_d"]
    counts = recording.read_recording(recording.save_rollout(tmp_path / "r.rrd", model, **rollout))
    assert counts["world/target/link2"] == counts["world/target/tip"] == 3
    assert counts["world/link2"] == 5
