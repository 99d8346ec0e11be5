"""A log as Foxglove reads it: the foxglove.* schemas decodable with foxglove-schemas-protobuf,
the SceneUpdate geometry, a transform tree without loops, header stamps equal to log times,
and the shipped layout's panels pointing at topics and fields that exist in a log."""

import importlib
import json
import re

import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader

import paci_mujoco as pm
from paci_mujoco.record.foxglove_scene import LAYOUT_FILE, WORLD


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    """One short Table III trial with rays (0.3 s, contact at about 0.1 s)."""
    sc = pm.load_scenario("table3_position_mode", {"scenario.duration_s": 0.3,
                                                   "obstacle.start_gap_m": 0.03,
                                                   "controller.gp": 0.0})
    result = pm.Simulation(sc, seed=1, rays_rate_hz=50.0).run()
    path = tmp_path_factory.mktemp("fox") / "run.mcap"
    pm.write_mcap(path, result)
    return path, result


def _messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out = [(schema, channel, message) for schema, channel, message in
               reader.iter_messages(log_time_order=True)]
    return summary, out


def _foxglove_class(schema_name):
    name = schema_name.split(".", 1)[1]
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


def test_foxglove_schemas_are_the_packages_and_every_message_decodes(log):
    path, _ = log
    summary, msgs = _messages(path)
    by_topic = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert by_topic["/rig/joints"] == "foxglove.JointStates"
    assert by_topic["/rig/transforms"] == "foxglove.FrameTransforms"
    assert by_topic["/rig/scene"] == "foxglove.SceneUpdate"
    assert by_topic["/sensor/rays/scene"] == "foxglove.SceneUpdate"
    for schema in summary.schemas.values():
        assert schema.encoding == "protobuf"
        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        if schema.name.startswith("foxglove."):
            # The embedded descriptor is the one foxglove-schemas-protobuf ships.
            cls = _foxglove_class(schema.name)
            embedded = {f.name: f for f in fds.file}[cls.DESCRIPTOR.file.name]
            shipped = descriptor_pb2.FileDescriptorProto()
            cls.DESCRIPTOR.file.CopyToProto(shipped)
            assert embedded == shipped, schema.name
    counts = {}
    for schema, channel, message in msgs:
        if schema.name.startswith("foxglove."):
            msg = _foxglove_class(schema.name).FromString(message.data)
            assert msg.ByteSize() == len(message.data)
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts["/rig/scene"] == 1
    assert counts["/rig/transforms"] == 300  # 1 kHz over 0.3 s
    assert counts["/sensor/rays/scene"] == counts["/sensor/rays"] > 10


def test_the_scene_has_the_rigs_parts_in_frames_that_exist(log):
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    path, result = log
    _, msgs = _messages(path)
    scene = next(SceneUpdate.FromString(m.data) for s, c, m in msgs if c.topic == "/rig/scene")
    tf = next(FrameTransforms.FromString(m.data) for s, c, m in msgs
              if c.topic == "/rig/transforms")
    children = {t.child_frame_id: t.parent_frame_id for t in tf.transforms}
    # A tree: no frame is its own parent, every chain ends at "world".
    assert all(child != parent for child, parent in children.items())
    for child in children:
        seen, f = set(), child
        while f != WORLD:
            assert f not in seen and f in children, f
            seen.add(f)
            f = children[f]
    ents = {e.id: e for e in scene.entities}
    geoms = {e.id: e.metadata[0].value for e in scene.entities}
    for needed in ("rail", "plant_carriage", "obstacle_carriage", "sensor_head",
                   "acrylic_plate", "hemisphere", "force_sensor_body"):
        assert any(needed in g for g in geoms.values()), needed
    for e in ents.values():
        assert e.frame_id == WORLD or (e.frame_id in children and e.frame_locked)
        assert e.lifetime.seconds == 0 and e.lifetime.nanos == 0  # never expires
    # The hemisphere: a 10 mm radius sphere in the attachment's frame.
    hemi = ents["rig/attachment"].spheres[0]
    assert hemi.size.x == pytest.approx(2 * result.meta["scene"]["bodies"]["attachment"]
                                        ["geoms"][0]["size"][0])
    # The bodies move: the plant table's frame follows the plant's x.
    last = [FrameTransforms.FromString(m.data) for s, c, m in msgs
            if c.topic == "/rig/transforms"][-1]
    plant = next(t for t in last.transforms if t.child_frame_id == "plant_table")
    origin = result.meta["scene"]["bodies"]["plant_table"]["origin_m"][0]
    assert plant.translation.x == pytest.approx(origin + result.meas["plant_x_m"][-10], abs=1e-12)


def test_header_stamps_are_the_log_times_and_start_at_zero(log):
    """Log time is simulated time from 0: Foxglove shows times under 20 years as durations
    (seconds from the start), not as 1970 dates; its 3D panel looks transforms up by header
    stamp, which must therefore agree with the log time."""
    path, result = log
    _, msgs = _messages(path)
    assert msgs[0][2].log_time == 0
    assert msgs[-1][2].log_time <= round(result.meas["t_s"][-1] * 1e9)
    checked = 0
    for schema, _channel, message in msgs:
        if schema.name in ("foxglove.FrameTransforms", "foxglove.SceneUpdate"):
            msg = _foxglove_class(schema.name).FromString(message.data)
            items = msg.transforms if schema.name.endswith("Transforms") else msg.entities
            for it in items:
                assert it.timestamp.seconds * 10**9 + it.timestamp.nanos == message.log_time
                checked += 1
        elif schema.name == "foxglove.JointStates":
            msg = _foxglove_class(schema.name).FromString(message.data)
            assert msg.timestamp.seconds * 10**9 + msg.timestamp.nanos == message.log_time
    assert checked > 300


# -- the shipped layout ----------------------------------------------------------------------

_SEGMENT = re.compile(r'\.(\w+)|\[:\]|\{(\w+)=="([^"]*)"\}')


def _resolve(msg, path):
    """Foxglove message-path fields (`.a.b`, `[:]`, `{name=="x"}`) on a decoded message."""
    values = [msg]
    pos = 0
    while pos < len(path):
        m = _SEGMENT.match(path, pos)
        assert m, f"cannot parse {path[pos:]!r}"
        if m.group(1):
            for v in values:
                assert m.group(1) in [f.name for f in v.DESCRIPTOR.fields], (m.group(1), path)
            values = [getattr(v, m.group(1)) for v in values]
        elif m.group(0) == "[:]":
            values = [x for v in values for x in v]
        else:
            values = [v for v in values if str(getattr(v, m.group(2))) == m.group(3)]
        pos = m.end()
    return values


def _leaves(tree):
    if isinstance(tree, str):
        return [tree]
    return _leaves(tree["first"]) + _leaves(tree["second"])


def test_the_layout_opens_a_log_with_3d_view_and_the_plots(log):
    from mcap_protobuf.decoder import DecoderFactory

    layout = json.loads(LAYOUT_FILE.read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    kinds = {k.split("!")[0] for k in panels}
    assert kinds == {"3D", "Plot"}
    path, _ = log
    first = {}
    with open(path, "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages():
            first.setdefault(channel.topic, msg)
    three_d = panels["3D!rig"]
    assert three_d["followTf"] == WORLD
    assert set(three_d["topics"]) <= set(first)
    plotted = []
    for name, cfg in panels.items():
        if not name.startswith("Plot!"):
            continue
        for p in cfg["paths"]:
            topic = max((t for t in first if p["value"].startswith(t + ".")), key=len)
            values = _resolve(first[topic], p["value"][len(topic):])
            assert len(values) == 1 and isinstance(values[0], float), p["value"]
            plotted.append(p["value"])
    for needed in ("/measurement/contact_force.force_N", "/sensor/proximity.filtered_V",
                   "/control/state.f_p_N"):
        assert needed in plotted
    assert np.isfinite(_resolve(first["/control/state"], ".f_p_N")[0])
