"""Looking at gaits: playback data (mirrored steps join), the meshcat page (robot geometry, animation, server
stopped) and the figures (what is drawn is the gait's own arrays)."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from hybridopt.bezier import bezier_eval
from hybridopt.cli import main
from hybridopt.viz.context import open_context
from hybridopt.viz.figures import domain_starts, gait_figure, library_figure, library_rows
from hybridopt.viz.meshcat_view import GaitViewer, visual_model
from hybridopt.viz.playback import base_x_index, build_playback, step_nodes
from tests import ROOT

RUN = ROOT / "library" / "rabbit_run.h5"


@pytest.fixture(scope="module")
def run_ctx():
    return open_context(RUN)


def _commands(html: str) -> list[dict]:
    """The meshcat commands a static page replays: base64 msgpack blobs inside fetch() calls."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_playback_appends_the_mirrored_step(run_ctx):
    robot, gait = run_ctx.robot, run_ctx.select(1.6)
    t, q, f, _ = step_nodes(robot, gait, steps=2)
    n = len(gait.t)
    assert np.all(np.diff(t) >= 0) and np.allclose(t[n:], gait.t + gait.step_duration)
    # step 2 starts where step 1 ends (x0 = Mirror(x_N) - L e_x, i.e. Mirror(q_0) + L e_x = q_N)
    assert np.abs(pin.difference(robot.model, q[n - 1], q[n])).max() < 1e-6
    assert q[2 * n - 1, base_x_index(robot)] == pytest.approx(gait.q[-1, base_x_index(robot)] + gait.step_length)
    # in step 2 the right foot carries what the left foot carried in step 1
    left, right = gait.contact_names.index("left_foot"), gait.contact_names.index("right_foot")
    assert np.array_equal(f[n:, right], gait.contact_wrench[:, left, :3])
    pb = build_playback(robot, gait, steps=2, fps=50)
    assert pb.t[-1] == pytest.approx(2 * gait.step_duration) and np.allclose(np.diff(pb.t), pb.t[1])
    com0 = pin.centerOfMass(robot.model, robot.model.createData(), gait.q[0])
    assert np.allclose(pb.com[0], com0) and np.allclose(pb.q[0], gait.q[0])


def test_view_html_has_the_robot_geometry_and_an_animation(tmp_path: Path, run_ctx, capsys):
    out = tmp_path / "run.html"
    assert main(["view", str(RUN), "--speed", "1.6", "--html", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    html = out.read_text()
    assert "MeshCat.Viewer" in html and "<script>" in html  # the viewer is inlined: no server needed
    commands = _commands(html)
    objects = {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}
    geometry = visual_model(run_ctx.robot)
    for obj in geometry.geometryObjects:  # RABBIT's URDF visuals are cylinders
        shapes = objects[f"/meshcat/gait/robot/visuals/{obj.name}"]["geometries"]
        assert shapes[0]["type"] == "CylinderGeometry"
        assert shapes[0]["height"] == pytest.approx(2 * obj.geometry.halfLength)
    assert "/meshcat/gait/com_path" in objects and "/meshcat/gait/forces/left_foot/shaft" in objects
    animations = [c for c in commands if c["type"] == "set_animation"]
    assert len(animations) == 1
    clips = {a["path"]: a["clip"] for a in animations[0]["animations"]}
    torso = clips["/meshcat/gait/robot/visuals/torso_0"]
    keys = next(tr["keys"] for tr in torso["tracks"] if tr["name"] == ".position")
    assert len(keys) == len(build_playback(run_ctx.robot, run_ctx.select(1.6), 2, 30.0).t)  # two steps at 30 fps


def test_live_playback_runs_in_real_time_and_stops_its_server(run_ctx):
    """One loop sends the playback's frames in time order, from the first, and stops before a second loop would
    begin again at frame 0."""
    gait = run_ctx.select(1.2)
    pb = build_playback(run_ctx.robot, gait, steps=2, fps=30)
    with GaitViewer(run_ctx.robot) as viewer:
        proc = viewer.server_proc
        assert proc is not None and proc.poll() is None
        frames: list[int] = []
        show_frame = viewer.show_frame

        def record(playback, i):
            assert playback is pb
            frames.append(i)
            show_frame(playback, i)

        viewer.show_frame = record
        sent = viewer.play(pb, loops=1)
    assert proc.poll() is not None  # the meshcat server is gone with the viewer
    loaded, looped = frames[0], frames[1:]  # loading the playback places its first frame
    assert loaded == 0 and sent == len(looped) and sent >= 0.5 * len(pb.t)
    assert looped[0] == 0 and all(0 <= i < len(pb.t) for i in looped)
    assert looped == sorted(looped)  # in time order: no frame sent after a later one, no second loop


def test_gait_figure_draws_the_gait_arrays(run_ctx):
    gait = run_ctx.select(1.6)
    fig = gait_figure(run_ctx, gait)
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
    g, names = gait.data, run_ctx.library.header.output_names
    starts = domain_starts(gait)
    for i, name in enumerate(names):
        nodes = lines[f"nodes:{name}"]
        assert np.array_equal(nodes.get_ydata(), g.outputs[:, i])
        assert np.allclose(nodes.get_xdata(), g.t / g.step_duration)
        for d in range(len(g.domains)):
            curve = lines[f"bezier:{name}:{d}"]
            s = (np.asarray(curve.get_xdata()) - starts[d]) / (starts[d + 1] - starts[d])
            assert np.allclose(curve.get_ydata(), bezier_eval(g.bezier[d], s)[:, i])
    for k, joint in enumerate(run_ctx.library.header.joint_names):
        assert np.allclose(lines[f"tau:{joint}"].get_ydata(), g.tau[:, k] / run_ctx.robot.effort_limit[k])
    normal = np.asarray(lines["normal:left_foot"].get_ydata())
    stance = g.domain_index == 0
    assert np.allclose(normal[stance], g.contact_wrench[stance, 0, 2]) and np.all(np.isnan(normal[~stance]))
    margin = np.asarray(lines["margin:left_foot"].get_ydata())[stance]
    f = g.contact_wrench[stance, 0]
    assert np.allclose(margin, run_ctx.robot.spec.friction * f[:, 2] - np.abs(f[:, 0]))


def test_library_figure_and_plot_command(tmp_path: Path, run_ctx, capsys):
    fig = library_figure(run_ctx)
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid()}
    rows = library_rows(run_ctx)
    gaits = [run_ctx.library.gait(n) for n in run_ctx.library.names]
    assert np.allclose(lines["step_length"].get_ydata(), [g.step_length for g in gaits])
    assert np.allclose(lines["T_flight"].get_ydata(), [g.domain_durations[1] for g in gaits])
    assert np.allclose(lines["flight_time"].get_ydata(), rows["T_flight"])
    assert np.all(rows["peak_torque_ratio"] > 0) and np.all(rows["peak_torque_ratio"] <= 1 + 1e-6)
    out = tmp_path / "lib.png"
    assert main(["plot", str(RUN), "--library", "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    pdf = tmp_path / "walk.pdf"
    assert main(["plot", str(ROOT / "library/rabbit_walk.h5"), "--gait", "v0_550", "-o", str(pdf)]) == 0
    assert pdf.read_bytes()[:5] == b"%PDF-"
    capsys.readouterr()
    assert main(["plot", str(RUN), "--gait", "nope", "-o", str(out)]) == 2
    assert "no gait 'nope'" in capsys.readouterr().err
