"""Demonstration datasets: MCAP round trip (Foxglove-readable JSON channels), curation, batches."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dgform.demos.dataset import (
    T_GRAPH,
    T_HANDLES,
    T_THUMBS,
    DemoRecord,
    list_demos,
    load_demo,
    save_curation,
    transitions,
    trimmed_rollouts,
    usable_demos,
    write_demo,
)
from dgform.core.errors import InputError
from dgform.learn.imitation import DemoSampler, load_demos
from dgform.task.actions import ActionConfig


def _record(n=30, rollouts=((0, 12), (15, 30)), seed=0) -> DemoRecord:
    rng = np.random.default_rng(seed)
    obj = rng.normal(size=(n, 9, 4)).round(5)
    handles = np.zeros((n, 2, 7))
    handles[:, :, :3] = (0.01 * rng.normal(size=(n, 2, 3))).round(5)
    handles[:, :, 3] = 1.0
    handles[:, :, 0] += np.arange(n)[:, None]  # frame index in x: lets tests check pairing
    ok = np.ones(n, bool)
    ok[5] = False
    return DemoRecord(times=np.arange(n) / 15.0, obj=obj, nodes=obj[..., :3], ok=ok,
                      reasons=["" if o else "no dough" for o in ok], area_m2=np.full(n, 0.09),
                      handles=handles, rollouts=list(rollouts), thumbnails={0: b"\xff\xd8a", 3: b"\xff\xd8b"},
                      info={"duration_s": (n - 1) / 15.0, "sync": {"offset_ms": 12.0}})


def test_round_trip_and_foxglove_channels(tmp_path):
    from mcap.reader import make_reader

    rec = _record()
    path = write_demo(tmp_path / "d", rec)
    assert path.name == "d.mcap"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
    assert schemas[T_HANDLES].name == "foxglove.PosesInFrame" and schemas[T_THUMBS].name == "foxglove.CompressedImage"
    assert all(s.encoding == "jsonschema" for s in schemas.values())
    assert all(ch.message_encoding == "json" for ch in summary.channels.values())
    demo = load_demo(tmp_path / "d")
    np.testing.assert_allclose(demo.graph.times, rec.times)
    np.testing.assert_allclose(demo.graph.obj, rec.obj, atol=1e-5)
    np.testing.assert_allclose(demo.graph.manip, rec.handles, atol=1e-5)
    np.testing.assert_array_equal(demo.graph.ok, rec.ok)
    assert demo.rollouts == [(0, 12), (15, 30)]
    assert demo.thumbnails == {0: b"\xff\xd8a", 3: b"\xff\xd8b"}
    assert demo.curation.status == "pending" and demo.info["sync"]["offset_ms"] == 12.0
    assert write_demo(tmp_path / "again", rec).read_bytes() == path.read_bytes()  # deterministic


def test_curation_and_listing(tmp_path):
    write_demo(tmp_path / "b", _record(seed=1))
    write_demo(tmp_path / "a", _record(seed=2))
    save_curation(tmp_path / "a", status="accepted", trim=(2, 20), note="clean")
    save_curation(tmp_path / "a", note="second note")
    infos = list_demos(tmp_path)
    assert [d.name for d in infos] == ["a", "b"]
    a = infos[0]
    assert (a.status, a.trim, a.notes, a.frames, a.rollouts) == ("accepted", (2, 20), ["clean", "second note"], 30, 2)
    on_disk = json.loads((tmp_path / "a.curation.json").read_text())
    assert on_disk["trim"] == [2, 20] and on_disk["updated_utc"]
    with pytest.raises(InputError, match="status"):
        save_curation(tmp_path / "a", status="maybe")
    save_curation(tmp_path / "a", clear_trim=True)
    assert load_demo(tmp_path / "a").curation.trim is None


def test_transitions_stay_inside_rollouts_trim_and_ok_frames(tmp_path):
    write_demo(tmp_path / "d", _record())
    save_curation(tmp_path / "d", trim=(2, 25))
    demo = load_demo(tmp_path / "d")
    idx = transitions(demo)
    # rollout (0,12): 0..10, rollout (15,30): 15..28; trim [2,25): t in 2..23; frame 5 failed: no 4->5, 5->6
    expected = [t for t in list(range(2, 11)) + list(range(15, 24)) if t not in (4, 5)]
    assert idx.tolist() == expected


def test_demonstrations_pair_each_state_with_the_next_handles_and_their_final_shape(tmp_path):
    write_demo(tmp_path / "d1", _record(seed=3))
    write_demo(tmp_path / "d2", _record(seed=4))
    write_demo(tmp_path / "d3", _record(seed=5))
    save_curation(tmp_path / "d3", status="rejected")
    demos = load_demos(tmp_path)
    assert sorted(d.name for d in demos) == ["d1", "d2"]  # rejected demonstrations guide nothing
    sampler = DemoSampler.from_demos(demos, 8, seed=0, action=ActionConfig(step_xy_m=1.0, demo_clip=10.0))
    assert sampler.n_pairs == 2 * len(transitions(demos[0]))
    obs, actions = sampler.obs, sampler.actions
    assert obs.obj.shape[1:] == (9, 4) and obs.manip.shape[1:] == (2, 7) and actions.shape[1:] == (6,)
    # x of each handle encodes the frame index: the demonstrated action moves it exactly one frame on
    np.testing.assert_allclose(actions[:, 0].numpy(), 1.0, atol=0.05)
    # each state is conditioned on its demonstration's last good graph (frame 29 of _record)
    first = sampler.obs.goal[: len(transitions(demos[0]))]
    np.testing.assert_allclose(first.numpy(), np.broadcast_to(demos[0].graph.obj[29], first.shape), rtol=1e-6)
    batch_obs, batch_actions = sampler.sample()
    assert len(batch_obs) == len(batch_actions) == 8


def test_imitation_and_bi_rp_take_the_same_demonstrations(tmp_path):
    from dgform.demos.robot_plans import demonstrated_handles, relative_model_from_demos

    for name, seed in (("a", 1), ("b", 2), ("c", 3), ("d", 4)):
        write_demo(tmp_path / name, _record(seed=seed))
    save_curation(tmp_path / "a", status="accepted", trim=(2, 14))
    save_curation(tmp_path / "c", status="rejected")
    (tmp_path / "d.curation.json").write_text("{not json")  # listed with status "error"
    usable = usable_demos(tmp_path)
    assert [d.name for d in usable] == [d.name for d in load_demos(tmp_path)] == ["a", "b"]
    assert trimmed_rollouts(usable[0]) == [(2, 12)]  # the trim cuts rollout (15, 30) away entirely
    assert trimmed_rollouts(usable[1]) == [(0, 12), (15, 30)]
    handles = demonstrated_handles(usable)
    assert len(handles) == 3
    np.testing.assert_allclose(handles[0], usable[0].graph.manip[2:12])
    fitted = relative_model_from_demos(tmp_path)
    assert fitted.rollouts == 3 and fitted.name == f"Bi-RP from 3 demonstrated rollouts in {tmp_path}"
    for name in "ab":
        save_curation(tmp_path / name, status="rejected")
    with pytest.raises(InputError, match="no demonstrated rollouts"):
        relative_model_from_demos(tmp_path)
    with pytest.raises(InputError, match="not found"):
        relative_model_from_demos(tmp_path / "missing")


def test_corrupt_files_are_input_errors(tmp_path):
    path = write_demo(tmp_path / "d", _record())
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(InputError, match="d.mcap"):
        load_demo(tmp_path / "d")
    write_demo(tmp_path / "e", _record())
    write_demo(tmp_path / "f", _record())
    (tmp_path / "e.curation.json").write_text("{not json")
    listed = {d.name: d for d in list_demos(tmp_path)}  # one bad file does not hide the others
    assert listed["d"].status == "error" and "d.mcap" in listed["d"].error
    assert listed["e"].status == "error" and "curation" in listed["e"].error
    assert listed["f"].status == "pending" and listed["f"].error is None
    from dgform.cli.demos import DemosList
    text = {line.split(":")[0].strip(): line for line in DemosList(root=tmp_path).run().summary.splitlines()[1:]}
    assert listed["d"].error in text["d"] and listed["e"].error in text["e"]  # the listing says why
    assert text["f"].endswith("pending")
    with pytest.raises(InputError, match="curation"):
        save_curation(tmp_path / "e", status="accepted")
    with pytest.raises(InputError, match="not found"):
        load_demo(tmp_path / "missing")


def test_graph_channel_is_plain_json_per_frame(tmp_path):
    from mcap.reader import make_reader

    path = write_demo(tmp_path / "d", _record())
    with open(path, "rb") as f:
        msgs = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[T_GRAPH])]
    assert len(msgs) == 30 and msgs[5]["ok"] is False and msgs[5]["reason"] == "no dough"
    assert len(msgs[0]["nodes"]) == 9 and len(msgs[0]["features"][0]) == 4
