"""Session logs: what a recorded run holds, read back with the mcap reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from robocrane.apps.log.channels import CHANNELS, CYCLE_TOPICS, SCENE_EVERY, TF_EVERY
from robocrane.apps.log.reader import read_log
from robocrane.control.controller import StepStatus


def test_every_channel_is_there_and_counts_match_the_cycles(session: tuple[Path, object]) -> None:
    path, tr = session
    n = len(tr.t)  # type: ignore[attr-defined]
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        topics = {c.id: c.topic for c in summary.channels.values()}
        counts = {topics[cid]: k for cid, k in summary.statistics.channel_message_counts.items()}
        schemas = {summary.channels[cid].topic: summary.schemas[summary.channels[cid].schema_id]
                   for cid in summary.channels}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        first = {}
        for _schema, channel, message in reader.iter_messages():
            first.setdefault(channel.topic, json.loads(message.data))
    assert set(counts) == {c.topic for c in CHANNELS}
    for topic in CYCLE_TOPICS:
        assert counts[topic] == n, topic
    assert counts["/scene"] == n // SCENE_EVERY
    assert counts["/tf"] >= 2 * (n // TF_EVERY)
    assert counts["/operator/command"] == 2  # servo, frame:platform
    assert counts["/sim/events"] == 1 and counts["/controller/faults"] == 1
    assert schemas["/tf"].name == "foxglove.FrameTransform"
    assert schemas["/scene"].name == "foxglove.SceneUpdate"
    assert all(s.encoding == "jsonschema" for s in schemas.values())
    assert {"session", "model", "hardware_profile", "settings", "geometry"} <= set(meta)
    assert json.loads(meta["settings"]["json"])["period_s"] == 0.001
    assert "[cables]" in meta["model"]["toml"] and meta["model"]["name"] == "nist-large"
    # the status channel is StepStatus.as_dict(), whatever fields it has
    assert set(first["/controller/status"]) == set(StepStatus().as_dict()) | {"cycle"}


def test_log_agrees_with_the_trace(session: tuple[Path, object]) -> None:
    path, tr = session
    log = read_log(path)
    assert log.complete and not log.problem
    assert np.array_equal(log.series("/controller/status", "cycle"), np.arange(len(tr.t)))  # type: ignore[attr-defined]
    true = log.series("/crane/tensions", "true_n")
    assert np.array_equal(true, tr.tensions)  # type: ignore[attr-defined]
    assert np.array_equal(log.series("/crane/lengths", "setpoint_m"), tr.lengths_cmd)  # type: ignore[attr-defined]
    stale = log.series("/operator/input", "stale").astype(bool)
    assert not stale[300] and not stale[600] and stale[700]  # stale after the 0.25 s timeout
    buttons = [m["buttons"] for m in log.messages["/operator/input"]]
    assert buttons[310] == [3] and buttons[0] == []
    cmds = log.messages["/operator/command"]
    assert [c["name"] for c in cmds] == ["servo", "frame:platform"]
    assert cmds[1]["cycle"] == 200 and cmds[0]["source"] == "script"
    fault = log.messages["/controller/faults"][0]
    assert "drive fault" in fault["fault"] and 900 <= fault["cycle"] <= 910
    modes = [m["mode"] for m in log.messages["/controller/mode"]]
    assert modes[0] == "rate" and modes[-1] == "fault"
    stats = log.messages["/log/stats"][-1]
    assert stats["dropped_rows"] == 0 and stats["dropped_events"] == 0


def test_scene_and_transforms_open_in_a_3d_view(session: tuple[Path, object]) -> None:
    path, _tr = session
    log = read_log(path, topics=("/tf", "/scene"))
    frames = {(m["parent_frame_id"], m["child_frame_id"]) for m in log.messages["/tf"]}
    assert frames == {("world", "base"), ("base", "platform"), ("base", "platform_true")}
    first = log.messages["/scene"][0]
    ids = {e["id"] for e in first["entities"]}
    assert {"cables", "platform", "platform_true", "exit_points", "obstacles"} <= ids
    cables = next(e for e in first["entities"] if e["id"] == "cables")["lines"][0]
    assert cables["type"] == 2 and len(cables["points"]) == 12 and len(cables["colors"]) == 12


def test_a_full_ring_drops_rows_and_counts_them(tmp_path: Path) -> None:
    """When the writer falls behind, rows are dropped, never the cycle blocked, and
    every dropped row is counted."""
    from robocrane.apps.log.recorder import SessionRecorder
    from robocrane.apps.simulate import simulate

    ctls = []
    simulate("nist-large", [], duration_s=0.01, on_controller=ctls.append)
    ctl = ctls[0]
    rec = SessionRecorder(tmp_path / "d.mcap", ctl, kind="test", capacity=8, on_full="drop")
    st = ctl.step()
    for _ in range(3000):
        rec.record(st)
    report = rec.close()
    log = read_log(tmp_path / "d.mcap")
    assert report.cycles == 3000 and report.dropped_rows > 0
    assert log.cycles + report.dropped_rows == 3000
    assert log.messages["/log/stats"][-1]["dropped_rows"] == report.dropped_rows


def test_existing_log_is_not_replaced(session: tuple[Path, object]) -> None:
    from robocrane._io import OutputExistsError
    from robocrane.apps.simulate import simulate

    path, _tr = session
    with pytest.raises(OutputExistsError, match="--force"):
        simulate("nist-large", [], duration_s=0.01, record=path)
