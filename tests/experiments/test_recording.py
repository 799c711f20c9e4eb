"""The Rerun recording layer: what a saved rollout holds, read back with rerun.chunk.RrdReader."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest
from rerun.chunk import RrdReader

from experiments import recording

ASSETS = Path(__file__).resolve().parents[2] / "assets"
N_STEPS = 50
FRAME_SKIP = 10


def simulate(xml: str, n_steps: int = N_STEPS) -> tuple[mujoco.MjModel, dict]:
    """A short open-loop rollout with info dicts shaped like the environments' (x = (q, p))."""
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
                "reward": track + effort,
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
    assert geoms == {e for e in counts if e.startswith("world/") and e.count("/") == 2}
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
    assert counts["signals/control/u/0"] == counts["signals/reward/total"] == 5
    assert counts["signals/reward/track"] == 4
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
    rollout["infos"][1]["reward"] = "not a number"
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
