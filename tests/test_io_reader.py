"""open_bag on every supported format, built in a temp dir, read back exactly."""

from __future__ import annotations

import shutil
import tracemalloc

import numpy as np
import pytest

from rowbag.errors import InputError
from rowbag.io import messages as M
from rowbag.io.decode import pointcloud2_to_cloud
from rowbag.io.reader import open_bag
from rowbag.io.typestore import ros2_store
from rowbag.types import Pose2D
from tests.bags import FORMATS, T0, realsense_cloud, rover_messages, velodyne_cloud, write_bag, write_mcap
from tests.conftest import SHARED

EXPECTED_FORMAT = {"rosbag2-db3-split": "rosbag2-db3", "rosbag2-mcap-split": "rosbag2-mcap"}


@pytest.fixture(scope="module")
def rover():
    return rover_messages()


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_reads_back_exactly(tmp_path, fmt, rover):
    vel, vel_ref = velodyne_cloud(T0 + 0.01)
    rs, rs_ref = realsense_cloud(T0 + 0.02)
    msgs = sorted(rover + [("/velodyne_points", M.POINTCLOUD2, vel, T0 + 0.011),
                           ("/realsense/points", M.POINTCLOUD2, rs, T0 + 0.021)], key=lambda m: m[3])
    path = write_bag(tmp_path / "bag", fmt, msgs)
    with open_bag(path) as bag:
        assert bag.format == EXPECTED_FORMAT.get(fmt, fmt)
        assert bag.start_time == pytest.approx(T0) and bag.duration == pytest.approx(msgs[-1][3] - T0, abs=1e-6)
        counts = {t: sum(1 for m in msgs if m[0] == t) for t in {m[0] for m in msgs}}
        assert {t: i.count for t, i in bag.topics.items()} == counts
        assert bag.topics["/gps/fix"].msgtype == "sensor_msgs/msg/NavSatFix"
        got = list(bag.messages())
    assert [(m.topic, round(m.log_time, 6)) for m in got] == [(m[0], round(m[3], 6)) for m in msgs]
    by_topic = {m.topic: m.msg for m in got}
    np.testing.assert_array_equal(pointcloud2_to_cloud(by_topic["/velodyne_points"]).xyz, vel_ref["xyz"])
    np.testing.assert_array_equal(pointcloud2_to_cloud(by_topic["/velodyne_points"]).intensity, vel_ref["intensity"])
    rs_cloud = pointcloud2_to_cloud(by_topic["/realsense/points"])
    np.testing.assert_array_equal(rs_cloud.xyz, rs_ref["xyz"])
    np.testing.assert_array_equal(rs_cloud.rgb, rs_ref["rgb"])
    info = by_topic["/camera/color/camera_info"]
    assert info.header.frame_id == "camera_color_optical_frame" and info.width == 8
    fix = [m.msg for m in got if m.topic == "/gps/fix"]
    assert [f.status.status for f in fix] == [-1, 2, 2, 2, 2]


def test_topic_filter_and_time_range(tmp_path, rover):
    path = write_bag(tmp_path / "b", "mcap-ros2", rover)
    with open_bag(path) as bag:
        odom = [m.log_time - T0 for m in bag.messages(["/odom"], start=0.1, end=0.3)]
        assert odom == pytest.approx([0.106, 0.206])
        assert [m.topic for m in bag.messages(["/odom", "/cmd_vel"], end=0.01)] == ["/odom", "/cmd_vel"]
        with pytest.raises(InputError, match="bag has no topic /nope; it has: .*/odom \\(nav_msgs/msg/Odometry\\)"):
            list(bag.messages(["/nope"]))
        with pytest.raises(InputError, match="before --start"):
            list(bag.messages(start=2.0, end=1.0))


def test_format_is_chosen_by_content_not_extension(tmp_path, rover):
    mcap = write_bag(tmp_path / "b", "mcap-ros2", rover)
    disguised = tmp_path / "recording.bag"
    shutil.copy(mcap, disguised)
    ros1 = write_bag(tmp_path / "r", "rosbag1", rover)
    disguised1 = tmp_path / "recording.mcap"
    shutil.copy(ros1, disguised1)
    with open_bag(disguised) as a, open_bag(disguised1) as b:
        assert (a.format, b.format) == ("mcap-ros2", "rosbag1")


def test_db3_file_or_metadata_opens_its_bag_directory(tmp_path, rover):
    d = write_bag(tmp_path / "run", "rosbag2-db3", rover)
    db3 = next(d.glob("*.db3"))
    for p in (db3, d / "metadata.yaml"):
        with open_bag(p) as bag:
            assert bag.path == d and bag.message_count == len(rover)


def test_truncated_mcap_recovers_complete_chunks_and_warns(tmp_path, rover, caplog):
    path = write_mcap(tmp_path / "full.mcap", rover, chunk_size=2000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 3])
    with open_bag(cut) as bag:
        assert bag.truncated
        got = list(bag.messages())
        assert 0 < len(got) < len(rover) and bag.message_count == len(got)
        assert [m.log_time for m in got] == pytest.approx([m[3] for m in rover[: len(got)]], abs=1e-6)
        assert bag.warnings.counts == {"truncated": 1}
    assert "truncated" in caplog.text


def test_unchunked_mcap_is_streamed(tmp_path, rover):
    from mcap.writer import Writer

    path = tmp_path / "flat.mcap"
    store = ros2_store()
    with open(path, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start("ros2", "test")
        schemas, channels = {}, {}
        for topic, msgtype, msg, t in rover:
            if msgtype not in schemas:
                schemas[msgtype] = w.register_schema(msgtype, "ros2msg", store.generate_msgdef(msgtype, ros_version=2)[0].encode())
            if topic not in channels:
                channels[topic] = w.register_channel(topic, "cdr", schemas[msgtype])
            ns = int(round((t - T0) * 1e9)) + int(T0) * 1_000_000_000
            w.add_message(channels[topic], ns, bytes(store.serialize_cdr(msg, msgtype)), ns)
        w.finish()
    with open_bag(path) as bag:
        assert bag._linear and not bag.truncated and bag.message_count == len(rover)
        assert [m.topic for m in bag.messages()] == [m[0] for m in rover]


def test_decode_failure_is_skipped_counted_and_warned_once(tmp_path, caplog):
    from rowbag.io.mcap_writer import McapWriter

    path = tmp_path / "bad.mcap"
    with McapWriter(path) as w:
        for i in range(4):
            w.write("/fix", M.NAV_SAT_FIX, M.nav_sat_fix(i, "gps", 1.0, 2.0, 3.0), float(i))
            w.write_raw("/bad_fix", M.NAV_SAT_FIX, b"\x00\x01\x00\x00\x05", float(i) + 0.5)
    with open_bag(path) as bag:
        got = list(bag.messages())
        assert [m.topic for m in got] == ["/fix"] * 4
        assert bag.warnings.counts == {"decode:/bad_fix": 4}
    assert caplog.text.count("/bad_fix") == 1


def test_unknown_types_are_listed_but_not_decoded(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "unknown.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start("ros2", "test")
        sid = w.register_schema("acme_msgs/msg/Secret", "ros2msg", b"")
        cid = w.register_channel("/secret", "cdr", sid)
        jid = w.register_channel("/json", "json", w.register_schema("Foo", "jsonschema", b"{}"))
        oid = w.register_channel("/odom", "cdr", w.register_schema(M.ODOMETRY, "ros2msg", b""))
        odom = bytes(ros2_store().serialize_cdr(M.odometry(1.0, "odom", "base_link", Pose2D(0, 0, 0), 0.1, 0.0), M.ODOMETRY))
        for i in range(3):
            w.add_message(cid, i, b"\x00\x01\x00\x00", i)
            w.add_message(jid, i, b"{}", i)
            w.add_message(oid, i, odom, i)
        w.finish()
    with open_bag(path) as bag:
        assert not bag.topics["/secret"].known and not bag.topics["/json"].known and bag.topics["/odom"].known
        assert [m.topic for m in bag.messages()] == ["/odom"] * 3  # odom schema text empty → standard definition
        assert list(bag.messages(["/secret"])) == [] and "unknown:/secret" in bag.warnings.counts
        assert len(list(bag.messages(["/secret"], decode=False))) == 3


@pytest.mark.parametrize("case,match", [
    ("missing", "no such file or directory"),
    ("dir", "is a directory but not a ROS 2 bag"),
    ("random", "is not a bag: unrecognised content"),
    ("empty", "is empty \\(0 bytes\\)"),
    ("no_messages", "contains no messages"),
    ("lone_db3", "no metadata.yaml, and its storage does not read"),
    ("bad_mcap", "truncated|not a readable MCAP"),
])
def test_bad_input_raises_input_error(tmp_path, case, match):
    p = tmp_path / "x"
    if case == "dir":
        p.mkdir()
    elif case == "random":
        p.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    elif case == "empty":
        p.write_bytes(b"")
    elif case == "no_messages":
        from rowbag.io.mcap_writer import McapWriter

        p = tmp_path / "x.mcap"
        McapWriter(p).close()
    elif case == "lone_db3":
        p.write_bytes(b"SQLite format 3\x00" + bytes(100))
    elif case == "bad_mcap":
        p.write_bytes(b"\x89MCAP0\r\n" + bytes(50))
    with pytest.raises(InputError, match=match):
        open_bag(p)


def _streaming_peak(path) -> tuple[int, int]:
    with open_bag(path) as bag:
        tracemalloc.start()
        n = sum(1 for _ in bag.messages())
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return n, peak


def test_memory_does_not_grow_with_bag_length(tmp_path):
    """Peak traced memory while streaming 24 clouds of 2.4 MB is that of streaming 6."""
    msg = M.point_cloud2(0.0, "lidar", np.zeros((200_000, 3), np.float32))
    peaks = {}
    for n in (6, 24):
        path = write_mcap(tmp_path / f"{n}.mcap", [("/points", M.POINTCLOUD2, msg, float(i)) for i in range(n)])
        count, peaks[n] = _streaming_peak(path)
        assert count == n
    assert peaks[24] < 1.3 * peaks[6] and peaks[24] < 24 * 2.4e6 / 4


def test_corrupt_chunk_in_indexed_mcap_stops_with_a_warning(tmp_path, rover):
    path = write_mcap(tmp_path / "full.mcap", rover, chunk_size=2000)
    data = bytearray(path.read_bytes())
    middle = len(data) // 3
    data[middle:middle + 200] = bytes(200)  # zero 200 bytes inside the data section
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with open_bag(bad) as bag:
        got = list(bag.messages())
        assert 0 < len(got) < len(rover)
        assert bag.warnings  # either the damage is detected (CRC) or the missing messages are counted
        assert all(k.split(":")[0] in ("corrupt", "missing", "index", "data", "summary") for k in bag.warnings.counts)


def _chunk_times(data: bytes, lay) -> list[set[int]]:
    """The log times (ns) of each chunk's messages, from its message index records."""
    import struct

    out = []
    for off, length in lay.chunks:
        pos, end, times = off, off + length, set()
        while pos < end:
            op, n = struct.unpack_from("<BQ", data, pos)
            if op == 0x07:
                (blen,) = struct.unpack_from("<I", data, pos + 9 + 2)
                times |= {t for t, _ in struct.iter_unpack("<QQ", data[pos + 15:pos + 15 + blen])}
            pos += 9 + n
        out.append(times)
    return out


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("damage", ["hole", "junk", "hole-truncated"])
def test_damage_in_the_middle_costs_only_the_chunks_it_touches(tmp_path, rover, compression, damage):
    """Bytes lost inside a chunk (a bad copy) or junk between two chunks: the walk finds the next
    intact chunk record and every other chunk's messages are read, with a warning that says so."""
    from rowbag.io.mcap_writer import McapWriter
    from tests.mcap_mutants import layout

    path = tmp_path / "full.mcap"
    with McapWriter(path, chunk_size=1500, compression=compression) as w:
        for topic, msgtype, msg, t in rover:
            w.write(topic, msgtype, msg, t)
    data = path.read_bytes()
    lay = layout(data)
    assert len(lay.chunks) >= 6
    times = _chunk_times(data, lay)
    k = len(lay.chunks) // 2
    off, length = lay.chunk_records[k]
    if damage.startswith("hole"):  # 37 bytes gone from the middle of chunk k's data
        mid = off + length // 2
        bad, lost = data[:mid] + data[mid + 37:], times[k]
        if damage == "hole-truncated":
            bad = bad[:lay.summary_start - 200]
            lost = lost | set().union(*times[-1:])  # the last chunk is cut: at most the records before the cut are read
    else:  # 300 bytes of junk between chunk k's message indexes and chunk k + 1
        end_k = lay.chunks[k][0] + lay.chunks[k][1]
        junk = np.random.default_rng(3).integers(0, 256, 300, dtype=np.uint8).tobytes()
        bad, lost = data[:end_k] + junk + data[end_k:], set()
    (tmp_path / "bad.mcap").write_bytes(bad)
    with open_bag(tmp_path / "bad.mcap") as bag:
        got = [m.log_time for m in bag.messages(decode=False)]
        warned = dict(bag.warnings.counts)
    all_times = sorted(t for ts in times for t in ts)
    expected = [t for t in all_times if t not in lost]
    got_ns = [int(round(t * 1e9)) if isinstance(t, float) else t for t in got]
    if damage == "hole-truncated":  # the cut chunk's first messages, as far as its complete records go
        cut = sorted(times[-1])
        assert 0 <= len(got_ns) - len(expected) < len(cut)
        expected = sorted(expected + cut[:len(got_ns) - len(expected)])
    assert len(got_ns) == len(expected)
    assert len(expected) < len(all_times) if lost else len(expected) == len(all_times)
    assert sorted(got_ns) == pytest.approx(expected, abs=2000)
    assert "data:damaged" in warned


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_a_file_cut_inside_its_last_chunk_keeps_the_complete_messages_before_the_cut(tmp_path, compression):
    """A recording cut short (the recorder killed, a copy stopped) inside its last chunk: that
    chunk's messages whose records lie wholly in the compressed blocks before the cut are read,
    and the warning and the integrity note say so; a cut before any whole block costs the chunk."""
    from rowbag.io.mcap_writer import McapWriter
    from tests.mcap_mutants import layout

    rng = np.random.default_rng(0)
    path = tmp_path / "full.mcap"
    sent = []
    with McapWriter(path, chunk_size=4 << 20, compression=compression) as w:  # one chunk of 12 messages
        for i in range(12):
            data = rng.integers(0, 4, 60_000, dtype=np.uint8).tobytes()  # compressible: zstd / lz4 blocks
            w.write_raw("/blob", "std_msgs/msg/String", data, T0 + 0.1 * i)
            sent.append(data)
    raw = path.read_bytes()
    (off, length), = layout(raw).chunk_records
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[:off + int(length * 0.75)])
    with open_bag(cut) as bag:
        got = [bytes(m.msg) for m in bag.messages(decode=False)]
        warned = dict(bag.warnings.counts)
        integrity = bag.integrity
    assert 6 <= len(got) < 12
    assert got == sent[:len(got)]  # the first messages, byte for byte
    assert warned.get("truncated") == 1
    assert integrity["checked"] == 0 and "cut" in integrity["note"]
    cut.write_bytes(raw[:off + int(length * 0.02)])  # not one whole message (or compressed block) in it
    with pytest.raises(InputError, match="truncated .* holds no recoverable message"):
        open_bag(cut)


LFUJI_BAG = SHARED / "field" / "lfuji" / "lfuji_vlp16.mcap"


@pytest.mark.skipif(not LFUJI_BAG.is_file(), reason="needs ../shared")
def test_the_real_lfuji_bag_cut_before_its_end_keeps_all_but_its_last_frame(tmp_path):
    """The real VLP-16 bag (20 frames in 4 zstd chunks) cut 0.1 % before its end: the first 4 of
    the last chunk's 5 frames are read, byte for byte as from the whole file."""
    raw = LFUJI_BAG.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[:int(len(raw) * 0.999)])
    with open_bag(LFUJI_BAG) as bag:
        whole = [bytes(m.msg) for m in bag.messages(["/points"], decode=False)]
    with open_bag(cut) as bag:
        got = [bytes(m.msg) for m in bag.messages(["/points"], decode=False)]
        assert "4 of them from the complete records of the chunk it ends in" in bag.warnings.first["truncated"]
    assert len(whole) == 20 and got == whole[:19]


@pytest.mark.parametrize("kind", ["one file", "split", "message zstd"])
def test_a_db3_bag_without_metadata_yaml_reads_as_with_it(tmp_path, rover, kind):
    """``ros2 bag record`` writes metadata.yaml when it closes the bag: a killed recording has
    none. Its storage files are read directly, with a warning, to the same messages."""
    from tests.bags import write_rosbag2

    if kind == "message zstd":
        d = write_rosbag2(tmp_path / "run", rover, message_zstd=True)
    else:
        d = write_bag(tmp_path / "run", "rosbag2-db3-split" if kind == "split" else "rosbag2-db3", rover)
    with open_bag(d) as bag:
        ref = [(m.topic, m.log_time, bytes(m.msg)) for m in bag.messages(decode=False)]
        ref_topics = {t.name: (t.msgtype, t.count, t.known) for t in bag.topics.values()}
        ref_window = [(m.topic, m.log_time) for m in bag.messages(start=0.5, end=1.5)]
        ref_times = (bag.start_time, bag.end_time)
    (d / "metadata.yaml").unlink()
    for target in (d, sorted(d.glob("*.db3"))[-1]):
        with open_bag(target) as bag:
            assert bag.format == "rosbag2-db3" and bag.path == d
            assert [(m.topic, m.log_time, bytes(m.msg)) for m in bag.messages(decode=False)] == ref
            assert {t.name: (t.msgtype, t.count, t.known) for t in bag.topics.values()} == ref_topics
            assert [(m.topic, m.log_time) for m in bag.messages(start=0.5, end=1.5)] == ref_window
            assert (bag.start_time, bag.end_time) == ref_times
            assert set(bag.warnings.counts) == {"metadata"}


def test_an_mcap_bag_directory_without_metadata_or_with_a_cut_storage_file(tmp_path, rover):
    """ros2 bag record (MCAP storage) killed: no metadata.yaml and a storage file without its
    summary. The directory is read from its storage files with rowbag's MCAP reader; a folder
    of separately named recordings is not taken for one bag."""
    from tests.bags import velodyne_cloud

    msgs = sorted(rover + [("/velodyne_points", M.POINTCLOUD2, velodyne_cloud(T0 + 0.1 * i)[0], T0 + 0.1 * i + 0.01)
                           for i in range(20)], key=lambda m: m[3])
    d = write_bag(tmp_path / "run", "rosbag2-mcap-split", msgs)
    with open_bag(d) as bag:
        ref = [(m.topic, m.log_time, bytes(m.msg)) for m in bag.messages(decode=False)]
        ref_topics = {t.name: (t.msgtype, t.count, t.known) for t in bag.topics.values()}
        window = [(m.topic, m.log_time) for m in bag.messages(start=0.5, end=1.5)]
    (d / "metadata.yaml").unlink()
    moved = tmp_path / "renamed_after_recording"
    d.rename(moved)
    with open_bag(moved) as bag:
        assert bag.format == "rosbag2-mcap" and set(bag.warnings.counts) == {"metadata"}
        assert [(m.topic, m.log_time, bytes(m.msg)) for m in bag.messages(decode=False)] == ref
        assert {t.name: (t.msgtype, t.count, t.known) for t in bag.topics.values()} == ref_topics
        assert [(m.topic, m.log_time) for m in bag.messages(start=0.5, end=1.5)] == window
    last = sorted(moved.glob("*.mcap"))[-1]
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])  # the file being written when it stopped
    with open_bag(moved) as bag:
        got = [(m.topic, m.log_time, bytes(m.msg)) for m in bag.messages(decode=False)]
        assert "metadata" in bag.warnings.counts and bag.warnings.counts.keys() & {"truncated", "storage:unread"}
    it = iter(ref)
    assert 0 < len(got) < len(ref) and all(m in it for m in got)
    folder = tmp_path / "recordings"
    folder.mkdir()
    for name in ("morning.mcap", "evening.mcap"):
        (folder / name).write_bytes(sorted(moved.glob("*.mcap"))[0].read_bytes())
    with pytest.raises(InputError, match="not a ROS 2 bag"):
        open_bag(folder)


def test_a_cut_mcap_storage_file_with_its_metadata_is_read_as_far_as_it_goes(tmp_path, rover):
    d = write_bag(tmp_path / "run", "rosbag2-mcap", rover)
    with open_bag(d) as bag:
        ref = [(m.topic, m.log_time, bytes(m.msg)) for m in bag.messages(decode=False)]
    (storage,) = d.glob("*.mcap")
    storage.write_bytes(storage.read_bytes()[:-200])  # the summary and footer lost: rosbags refuses it
    with open_bag(d) as bag:
        assert bag.format == "rosbag2-mcap" and {"storage", "truncated"} <= set(bag.warnings.counts)
        assert [(m.topic, m.log_time, bytes(m.msg)) for m in bag.messages(decode=False)] == ref


def test_a_ros2_mcap_bag_whose_storage_files_are_gone_is_a_one_line_input_error(tmp_path, rover):
    d = write_bag(tmp_path / "run", "rosbag2-mcap", rover)
    for f in d.glob("*.mcap"):
        f.unlink()
    with pytest.raises(InputError, match="no .mcap storage file|not a readable"):
        open_bag(d)
