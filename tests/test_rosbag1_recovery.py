"""ROS 1 bags whose index does not read (a recording that was not closed, a copy cut short or
damaged in the middle): read from their intact chunks (rowbag.io.rosbag1_records), warned."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rowbag.cli import app
from rowbag.errors import InputError
from rowbag.io import rosbag1_records as R1
from rowbag.io.reader import RosbagsBag, open_bag
from rowbag.io.unclosed import Rosbag1ScanBag
from tests.bags import write_rosbag1
from tests.test_fuzz_bags import read_mutants
from tests.test_untrusted_bags import tied_messages

COMPRESSIONS = ("none", "bz2", "lz4")


def stream(bag) -> list[tuple[str, int, bytes]]:
    return [(m.topic, round(m.log_time * 1e9), bytes(m.msg)) for m in bag.messages(decode=False)]


def topics(bag) -> dict:
    return {t.name: (t.msgtype, t.count, t.known) for t in bag.topics.values()}


@pytest.fixture(scope="module", params=COMPRESSIONS)
def intact(request, tmp_path_factory) -> tuple[Path, list, dict]:
    path = write_rosbag1(tmp_path_factory.mktemp("r1") / f"run_{request.param}.bag", tied_messages(30),
                         chunk_size=6000, compression=request.param)
    with RosbagsBag(path, "rosbag1") as bag:
        ref = stream(bag), topics(bag), (bag.start_time, bag.end_time)
    return path, *ref


def chunk_spans(path: Path) -> list[tuple[int, int, R1.Chunk]]:
    with open(path, "rb") as f:
        scan = R1.scan(f, path.stat().st_size)
    return [(c.offset, c.data_offset + c.data_length, c) for c in scan.chunks]


def messages_of(path: Path, chunks: list[R1.Chunk]) -> Counter:
    with open(path, "rb") as f:
        conns = {cid: c.topic for cid, c in R1.scan(f, path.stat().st_size).connections.items()}
        # log times through BagMessage's float seconds, as ``stream`` sees them
        return Counter((conns[cid], round(t / 1e9 * 1e9), bytes(d)) for c in chunks
                       for cid, t, d in R1.chunk_messages(f, c, set(conns), None, None))


def test_the_scan_reads_an_intact_bag_as_its_index_does(intact):
    path, ref_stream, ref_topics, ref_times = intact
    assert len(chunk_spans(path)) >= 5
    with RosbagsBag(path, "rosbag1") as ref:
        window = [(m.topic, m.log_time) for m in ref.messages(start=0.55, end=1.85, decode=False)]
        expected = {t: ref.expected_count(t, *ref._time_range(0.55, 1.85)) for t in ref.topics}
    with Rosbag1ScanBag(path, "test") as bag:
        assert bag.truncated is False and stream(bag) == ref_stream and topics(bag) == ref_topics
        assert (bag.start_time, bag.end_time) == pytest.approx(ref_times, abs=1e-9)
        assert [(m.topic, m.log_time) for m in bag.messages(start=0.55, end=1.85, decode=False)] == window
        assert {t: bag.expected_count(t, *bag._time_range(0.55, 1.85)) for t in bag.topics} == expected
        assert dict(bag.warnings.counts) == {"index": 1}  # read by a scan: said so


def test_a_bag_cut_short_is_read_from_its_complete_chunks(intact, tmp_path):
    path, ref_stream, _topics, _times = intact
    data = path.read_bytes()
    spans = chunk_spans(path)
    cut = (spans[2][0] + spans[2][1]) // 2  # inside the third chunk: two complete chunks before it
    bad = tmp_path / "cut.bag"
    bad.write_bytes(data[:cut])
    with open_bag(bad) as bag:
        assert isinstance(bag, Rosbag1ScanBag) and bag.truncated
        got = stream(bag)
        warned = dict(bag.warnings.first)
    # the complete chunks, and of the cut one its first messages as far as its complete records go
    extra = Counter(got) - messages_of(path, [c for _s, e, c in spans if e <= cut])
    with open(path, "rb") as f:
        conns = {cid: c.topic for cid, c in R1.scan(f, path.stat().st_size).connections.items()}
        third = [(conns[cid], round(t / 1e9 * 1e9), bytes(d)) for cid, t, d in R1.chunk_messages(f, spans[2][2], set(conns), None, None)]
    assert extra == Counter(third[:extra.total()])
    if path.stem.endswith("none"):  # a stored chunk: every whole record (bz2 / lz4: whole blocks only)
        assert 0 < extra.total() < len(third)
        assert f"its {extra.total()} complete messages before the cut are read" in warned["data:damaged"]
    assert got == sorted(got, key=lambda m: m[1]) and 0 < len(got) < len(ref_stream)
    it = iter(ref_stream)
    assert all(m in it for m in got)  # the recording's messages, in its order
    assert {"truncated", "data:damaged"} <= set(warned)


@pytest.mark.parametrize("where", ["chunk", "between"])
def test_damage_in_the_middle_costs_only_the_chunks_it_touches(intact, tmp_path, where):
    path, ref_stream, _topics, _times = intact
    data = path.read_bytes()
    spans = chunk_spans(path)
    s, e, _c = spans[len(spans) // 2]
    if where == "chunk":  # 50 bytes lost inside a chunk: that chunk is lost, the index no longer reads
        bad_bytes, lost = data[:(s + e) // 2] + data[(s + e) // 2 + 50:], {s}
    else:  # junk between two chunks (the index positions are then off by its length)
        junk = np.random.default_rng(1).integers(0, 256, 200, dtype=np.uint8).tobytes()
        nxt = next(s2 for s2, _e2, _c2 in spans if s2 >= e)
        bad_bytes, lost = data[:nxt] + junk + data[nxt:], set()
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bad_bytes)
    with open_bag(bad) as bag:
        assert isinstance(bag, Rosbag1ScanBag)
        got = Counter(stream(bag))
        warned = set(bag.warnings.counts)
    assert got == messages_of(path, [c for s2, _e2, c in spans if s2 not in lost])
    assert "data:damaged" in warned and ("corrupt" in warned) == (where == "chunk" and len(lost) > 0)


def test_a_damaged_chunk_of_an_indexed_bag_is_skipped_and_reading_goes_on(intact, tmp_path):
    """The index reads (rosbags), one chunk does not decompress or parse: that chunk's messages
    are lost with a warning, every later chunk's are read."""
    path, ref_stream, _topics, _times = intact
    data = bytearray(path.read_bytes())
    spans = chunk_spans(path)
    s, e, chunk = spans[len(spans) // 3]
    header_end = chunk.data_offset  # damage the chunk's records, not its record header
    data[header_end:header_end + 8] = b"\xff" * 8  # bz2 / lz4: does not decompress; none: a record length
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    with open_bag(bad) as bag:
        assert isinstance(bag, RosbagsBag)
        got = Counter(stream(bag))
        warned = dict(bag.warnings.counts)
    assert got == messages_of(path, [c for s2, _e2, c in spans if s2 != s])
    assert warned.get("corrupt") == 1 and any(k.startswith("missing:") for k in warned)


def test_a_truncated_ros1_recording_replays_like_its_intact_part(intact, tmp_path):
    path, _stream, _topics, _times = intact
    spans = chunk_spans(path)
    cut = (spans[-2][0] + spans[-2][1]) // 2
    bad = tmp_path / "cut.bag"
    bad.write_bytes(path.read_bytes()[:cut])
    runner = CliRunner()
    outs = {}
    for name, p in (("full", path), ("cut", bad)):
        res = runner.invoke(app, ["replay", str(p), "-o", str(tmp_path / name), "--no-mcap", "--no-timings"])
        assert res.exit_code == 0, res.output
        outs[name] = (tmp_path / name / "frames.csv").read_text().splitlines()
    full, cut_rows = outs["full"], outs["cut"]
    assert 5 < len(cut_rows) < len(full)
    # a frame's outputs depend on the messages before it only: the cut bag's frames are the
    # intact bag's, except the last, whose following messages (same-stamp odometry) may be lost
    assert cut_rows[:-1] == full[:len(cut_rows) - 1]
    assert "has no index" in res.output


def test_a_bag_with_no_complete_chunk_is_a_one_line_input_error(intact, tmp_path):
    path, *_ = intact
    spans = chunk_spans(path)
    bad = tmp_path / "cut.bag"
    bad.write_bytes(path.read_bytes()[:spans[0][2].data_offset + 8])  # not one whole record of the first chunk
    with pytest.raises(InputError, match="no intact chunk holds a message"):
        open_bag(bad)
    res = CliRunner().invoke(app, ["info", str(bad)])
    assert res.exit_code == 2 and res.output.count("\n") == 1 and "Traceback" not in res.output


def test_no_cut_hole_or_flip_gives_a_traceback_and_structural_damage_is_always_warned(intact, tmp_path):
    """ROS 1 bags carry no checksums, so a flipped byte inside a message cannot be seen; but a
    cut, lost bytes or added junk always come with a warning when they change what is read."""
    path, ref_stream, _topics, _times = intact
    data = path.read_bytes()
    rng = np.random.default_rng(7)
    mutants = [(f"cut@{c}", data[:c]) for c in rng.integers(14, len(data), 15)]
    for at, n in zip(rng.integers(14, len(data), 15), rng.integers(1, 200, 15)):
        mutants += [(f"hole@{at}+{n}", data[:at] + data[at + n:]),
                    (f"junk@{at}+{n}", data[:at] + rng.integers(0, 256, n, dtype=np.uint8).tobytes() + data[at:])]
    for at in rng.integers(14, len(data), 15):
        b = bytearray(data)
        b[at] ^= 1 << int(rng.integers(8))
        mutants.append((f"flip@{at}", bytes(b)))
    def read(p: Path) -> tuple[list, bool]:
        with open_bag(p) as bag:
            return stream(bag), bool(bag.warnings.counts)

    silent, crashed = [], []
    for name, outcome, value in read_mutants(mutants, tmp_path / "m.bag", read):
        if outcome == "crash":
            crashed.append((name, value))
        elif outcome == "ok" and value[0] != ref_stream and not value[1] and not name.startswith("flip"):
            silent.append(name)
    assert not crashed, crashed[:5]
    assert not silent, silent[:10]
