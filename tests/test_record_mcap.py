"""MCAP recordings: exact round trip, atomic writes, clear errors, and Rerun's importer."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _synthetic import make_result
from mcap.reader import make_reader
from mcap.writer import Writer as McapWriter
from mcap_protobuf.decoder import DecoderFactory

from paci_mujoco.errors import UserError
from paci_mujoco.record import mcap_log
from paci_mujoco.record.mcap_log import read_attachments, read_mcap, read_metadata, write_mcap

ATTACHMENTS = {"dual_linear_stage.xml": b"<mujoco model='rig'/>", "situation_c.toml": b"a = 1\n"}
OUR_TOPICS = {
    "/rig/joints": "foxglove.JointStates",
    "/rig/transforms": "foxglove.FrameTransforms",
    "/measurement/contact_force": "paci_mujoco.ContactForce",
    "/sensor/proximity": "paci_mujoco.Proximity",
    "/control/state": "paci_mujoco.ControlState",
    "/sensor/rays": "paci_mujoco.RayReturns",
    "/sensor/rays/geometry": "paci_mujoco.RayGeometry",
}


def _rerun_bin() -> str | None:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


def _assert_same(a, b) -> None:
    assert list(a.meas) == list(b.meas) and list(a.ctrl) == list(b.ctrl)
    for table_a, table_b in ((a.meas, b.meas), (a.ctrl, b.ctrl)):
        for k, v in table_a.items():
            assert table_b[k].dtype == v.dtype, k
            assert np.array_equal(table_b[k], v), k
    if a.rays is None:
        assert b.rays is None
    else:
        for k, v in a.rays.items():
            assert b.rays[k].dtype == v.dtype and b.rays[k].shape == v.shape, k
            assert np.array_equal(b.rays[k], v, equal_nan=True), k


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    result = make_result(0.3, extra_channels=True)
    path = write_mcap(
        tmp_path_factory.mktemp("mcap") / "trial.mcap", result, attachments=ATTACHMENTS
    )
    return result, path


def test_round_trip_is_exact(recorded):
    result, path = recorded
    back = read_mcap(path)
    _assert_same(result, back)
    assert np.signbit(back.meas["plant_v_m_s"][0])  # -0.0 stays -0.0
    assert np.isnan(back.rays["dist_m"]).any()
    assert back.meta == result.meta
    assert read_metadata(path) == result.meta
    assert read_attachments(path) == ATTACHMENTS


def test_metadata_record_is_plain_strings(recorded):
    result, path = recorded
    with open(path, "rb") as f:
        rec = next(m for m in make_reader(f).iter_metadata() if m.name == "paci_mujoco")
    md = rec.metadata
    assert json.loads(md["scenario"]) == result.meta["scenario"]
    assert json.loads(md["calibration"]) == result.meta["calibration"]
    assert md["seed"] == "1" and md["facing"] == "1" and md["complete"] == "true"
    assert md["package_version"] == "0.1.0"


def test_topics_schemas_times_and_compression(recorded):
    result, path = recorded
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert {k: v for k, v in topics.items() if k in OUR_TOPICS} == OUR_TOPICS
        assert all(
            summary.schemas[c.schema_id].encoding == "protobuf" for c in summary.channels.values()
        )
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        stats = summary.statistics.channel_message_counts
        counts = {summary.channels[k].topic: v for k, v in stats.items()}
        n = len(result.meas["t_s"])
        assert counts["/rig/joints"] == counts["/measurement/contact_force"] == n
        assert counts["/rig/transforms"] == len(range(0, n, mcap_log.TRANSFORMS_DIVISOR))
        assert counts["/control/state"] == len(result.ctrl["t_s"])

        log_times, joint_names, frames = [], set(), set()
        for _s, channel, message, msg in reader.iter_decoded_messages(
            topics=["/measurement/contact_force", "/rig/joints", "/rig/transforms"]
        ):
            if channel.topic == "/measurement/contact_force":
                log_times.append(message.log_time)
                assert message.publish_time == message.log_time
            elif channel.topic == "/rig/joints":
                joint_names.update(j.name for j in msg.joints)
            else:
                frames.update((t.parent_frame_id, t.child_frame_id) for t in msg.transforms)
    expected_ns = np.round(result.meas["t_s"] * 1e9).astype(np.int64)
    assert np.array_equal(np.array(log_times), expected_ns)
    assert joint_names == {"plant_x", "obstacle_x", "attachment_x"}
    assert frames == {("world", b) for b in result.meta["scene"]["bodies"]}


def test_control_state_uses_enum_bool_and_repeated_parts(recorded):
    result, path = recorded
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = [m for *_, m in reader.iter_decoded_messages(topics=["/control/state"])]
    last = msgs[-1]
    assert len(last.parts) == 2
    assert last.parts[1].x_m == result.ctrl["part1_x_m"][-1]
    assert type(last).DESCRIPTOR.fields_by_name["plant_mode"].enum_type.name == "DriverMode"
    assert last.contact is True


def test_interrupted_run_is_readable_and_marked(tmp_path):
    full = make_result(0.3)
    part = full.truncated(1234, 123)
    part.meta["complete"] = False
    back = read_mcap(write_mcap(tmp_path / "cut.mcap", part))
    assert back.meta["complete"] is False
    _assert_same(part, back)
    assert read_metadata(tmp_path / "cut.mcap")["complete"] is False


def test_run_interrupted_before_the_first_sample(tmp_path):
    empty = make_result(0.3, rays=False).truncated(0, 0)
    empty.meta["complete"] = False
    back = read_mcap(write_mcap(tmp_path / "empty.mcap", empty))
    assert back.meta["complete"] is False
    assert all(v.size == 0 for v in back.meas.values())


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_failed_write_leaves_the_existing_file_alone(tmp_path, monkeypatch):
    target = tmp_path / "trial.mcap"
    write_mcap(target, make_result(0.1))
    good = target.read_bytes()

    from paci_mujoco.record import mcap_bulk

    calls = {"n": 0}
    original = mcap_bulk._Out.write  # every write of the (bulk-encoded) file goes through it

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 3:
            raise OSError(28, "No space left on device")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(mcap_bulk._Out, "write", failing)
    with pytest.raises(OSError, match="No space"):
        write_mcap(target, make_result(0.3))
    assert calls["n"] > 3  # it failed midway, with part of the file written
    assert target.read_bytes() == good
    assert _leftovers(tmp_path) == []


def test_invalid_result_is_refused_and_nothing_is_written(tmp_path):
    bad = make_result(0.1)
    bad.ctrl["plant_mode"] = bad.ctrl["plant_mode"].copy()
    bad.ctrl["plant_mode"][-1] = 7.0
    with pytest.raises(ValueError, match="DriverMode"):
        write_mcap(tmp_path / "bad.mcap", bad)
    assert list(tmp_path.iterdir()) == []


def test_read_errors_are_one_line_user_errors(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a recording\n")
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        w = McapWriter(f)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, log_time=0, data=b"{}", publish_time=0)
        w.finish()
    cases = {
        tmp_path / "missing.mcap": "no such file",
        text: "not an MCAP file",
        foreign: "not a paci-mujoco recording",
        tmp_path: "folder",
    }
    for path, words in cases.items():
        with pytest.raises(UserError, match=words) as info:
            read_mcap(path)
        assert "\n" not in str(info.value)


def test_damaged_file_is_a_user_error(recorded, tmp_path):
    _, path = recorded
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(UserError):
        read_mcap(cut)


# ------------------------------------------------------------------- Rerun's MCAP importer

rerun_bin = pytest.mark.skipif(
    _rerun_bin() is None, reason="the rerun binary (rerun-sdk) is missing"
)


@pytest.mark.rerun
@rerun_bin
def test_rerun_mcap_check_passes(recorded):
    _, path = recorded
    out = subprocess.run(
        [_rerun_bin(), "mcap", "check", "--full", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    rows = [line.split() for line in out.stdout.splitlines() if "/" in line and line[:1].isalpha()]
    checked = {r[3]: r[0] for r in rows if len(r) >= 4 and r[3].startswith("/")}
    assert set(OUR_TOPICS) <= set(checked), out.stdout
    assert set(checked.values()) == {"ok"}, out.stdout


@pytest.mark.rerun
@rerun_bin
def test_rerun_mcap_convert_decodes_every_topic_semantically(recorded, tmp_path):
    """With the raw fallback on (the default), a topic no semantic decoder understood would show
    up as `McapMessage:data` blobs. Ours must come out as Rerun archetypes (foxglove lenses) or
    as protobuf-reflected structs with our field names."""
    from rerun.chunk import RrdReader

    _, path = recorded
    rrd = tmp_path / "converted.rrd"
    out = subprocess.run(
        [_rerun_bin(), "mcap", "convert", str(path), "-o", str(rrd)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr

    components: dict[str, dict[str, str]] = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        for field in chunk.to_record_batch().schema:
            md = {k.decode(): v.decode() for k, v in (field.metadata or {}).items()}
            if md.get("rerun:kind") == "data":
                components.setdefault(chunk.entity_path, {})[md["rerun:component"]] = str(
                    field.type
                )
    for topic, schema in OUR_TOPICS.items():
        found = components.get(topic, {})
        assert "McapMessage:data" not in found, f"{topic} fell back to raw bytes"
        if topic == "/rig/transforms":
            assert {"Transform3D:translation", "Transform3D:child_frame"} <= set(found), found
        else:
            struct = found.get(f"{schema}:message", "")
            assert struct.startswith("list<item: struct<"), (topic, found)
    control = components["/control/state"]["paci_mujoco.ControlState:message"]
    for field in ("f_p_N", "xi_dot_over_xi_1_s", "x_d_m", "plant_mode", "contact", "parts"):
        assert f"{field}:" in control
    assert (
        "force_N: double"
        in components["/measurement/contact_force"]["paci_mujoco.ContactForce:message"]
    )
