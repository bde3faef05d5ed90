"""logs.mcap_writer read back by the mcap library (indexed and streaming, CRCs checked)."""

from __future__ import annotations

import io
import random

from mcap.reader import make_reader
from mcap.records import Attachment, Chunk, DataEnd, Footer, MessageIndex, Metadata, Statistics
from mcap.stream_reader import StreamReader

from logs.mcap_writer import McapWriter


def _write(messages: list[tuple[int, int, bytes]], *, chunk_size: int) -> bytes:
    out = io.BytesIO()
    writer = McapWriter(out, chunk_size=chunk_size)
    writer.start(profile="", library="test")
    writer.add_metadata("run", {"aircraft": "paper", "ü": "unicode"})
    writer.add_attachment(name="controller.json", media_type="application/json", data=b'{"a": 1}', log_time=5, create_time=4)
    schema = writer.register_schema(name="Point", encoding="jsonschema", data=b'{"type": "object"}')
    ids = [
        writer.register_channel(topic="/a", message_encoding="json", schema_id=schema, metadata={"description": "A"}),
        writer.register_channel(topic="/raw", message_encoding="mavlink", schema_id=0),
    ]
    for k, (channel, log_time, data) in enumerate(messages):
        writer.add_message(ids[channel], log_time=log_time, data=data, publish_time=log_time, sequence=k)
        if writer.chunk_full:
            writer.close_chunk()
        if k == len(messages) // 2:
            writer.flush()
    writer.add_metadata("run_end", {"ended": "clean"})
    writer.finish()
    return out.getvalue()


def _messages(n: int) -> list[tuple[int, int, bytes]]:
    rng = random.Random(3)
    t = 1_000_000_000
    out = []
    for k in range(n):
        t += rng.randint(0, 5_000_000)
        channel = rng.randint(0, 1)
        data = b'{"x": %d}' % k if channel == 0 else bytes(rng.randrange(256) for _ in range(rng.randint(0, 60)))
        out.append((channel, t, data))
    return out


def test_an_indexed_reader_gets_every_message_attachment_and_metadata_back():
    messages = _messages(3000)
    data = _write(messages, chunk_size=4096)
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    summary = reader.get_summary()
    assert summary.statistics.message_count == 3000
    assert len(summary.chunk_indexes) > 10
    assert {c.topic for c in summary.channels.values()} == {"/a", "/raw"}
    got = [(channel.topic, message.log_time, message.data, message.sequence) for _, channel, message in reader.iter_messages()]
    expected = sorted(
        ((["/a", "/raw"][c], t, d, k) for k, (c, t, d) in enumerate(messages)), key=lambda m: (m[1], m[3])
    )
    assert sorted(got, key=lambda m: (m[1], m[3])) == expected
    [attachment] = list(reader.iter_attachments())
    assert (attachment.name, attachment.data, attachment.log_time, attachment.create_time) == ("controller.json", b'{"a": 1}', 5, 4)
    metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert metadata == {"run": {"aircraft": "paper", "ü": "unicode"}, "run_end": {"ended": "clean"}}
    counts = summary.statistics.channel_message_counts
    assert sum(counts.values()) == 3000
    assert summary.statistics.message_start_time == min(t for _, t, _ in messages)
    assert summary.statistics.message_end_time == max(t for _, t, _ in messages)


def test_a_streaming_reader_checks_every_crc_and_sees_the_structure():
    data = _write(_messages(500), chunk_size=2048)
    records = list(StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True).records)
    assert len(list(StreamReader(io.BytesIO(data), validate_crcs=True).records)) > 500  # chunks broken up, CRCs checked
    kinds = [type(r) for r in records]
    assert Chunk in kinds and MessageIndex in kinds and Attachment in kinds and Metadata in kinds
    assert kinds.count(DataEnd) == 1 and kinds.count(Statistics) == 1 and isinstance(records[-1], Footer)
    # every chunk is followed by its message index records
    chunk_at = [i for i, k in enumerate(kinds) if k is Chunk]
    assert all(kinds[i + 1] is MessageIndex for i in chunk_at)


def test_a_file_with_no_messages_is_still_valid():
    data = _write([], chunk_size=1024)
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    assert reader.get_summary().statistics.message_count == 0
    assert list(reader.iter_messages()) == []


def test_records_pumped_on_the_callers_thread_land_in_order_with_the_writer_threads(tmp_path):
    from autopilot.recording import FanoutRecorder, NullRecorder
    from logs.reader import open_run
    from logs.recorder import McapRecorder

    recorder = McapRecorder.create(tmp_path / "pumped.mcap", aircraft_name="paper", chunk_size_bytes=2048)
    fanout = FanoutRecorder(recorder, NullRecorder())
    pumped = 0
    for k in range(2000):
        recorder.record_raw("/mavlink/in", 1_000_000 + k, bytes([k % 256]) * 5)
        if k % 3 == 0:
            pumped += fanout.pump(4)  # the rest is left to the writer thread
    recorder.close()
    assert pumped > 0 and recorder.written == 2000 and recorder.dropped == 0
    run = open_run(tmp_path / "pumped.mcap")
    times, datas = run.raw_messages("/mavlink/in")
    assert times.size == 2000
    assert datas == [bytes([k % 256]) * 5 for k in range(2000)]
    assert recorder.pump(4) == 0  # closed: nothing queued, nothing written
