"""Rebuild a truncated trial file (recorder killed, power cut, disk full) into a valid,
indexed MCAP holding every complete chunk.

The file is read *in file order* (records one after another from the start), not through
the summary: a footerless file has no summary, and a time-ordered streaming read of one
returns nothing. Every complete record before the break is kept (schemas, channels,
messages of complete chunks whose CRC checks, metadata, attachments); the damaged tail
is dropped and the loss is written as an ``/events`` message.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

LIBRARY = "graspkit-recover/0.1"


@dataclass
class RecoverReport:
    source: Path
    output: Path
    chunks: int
    bad_chunks: int
    messages: int
    metadata: int
    attachments: int
    truncated: bool
    stopped_at: int  # byte offset where reading stopped
    reason: str


def _records(path: Path):
    """Yield (record, offset_after) in file order until the file ends or breaks."""
    with open(path, "rb") as f:
        reader = StreamReader(f, emit_chunks=True, record_size_limit=1 << 32)
        it = reader.records
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - any parse error means the tail is damaged
                yield None, f.tell(), f"{type(exc).__name__}: {exc}" or "truncated"
                return
            yield rec, f.tell(), ""


def recover(path: str | Path, out: str | Path | None = None, *, in_place: bool = False,
            extra_events: list[dict] | None = None) -> RecoverReport:
    """Write ``<name>.recovered.mcap`` (or ``out``, or replace ``path`` when ``in_place``)."""
    src = Path(path)
    if not src.exists():
        raise FileNotFoundError(f"{src} does not exist")
    with open(src, "rb") as f:
        head = f.read(8)
    if head != b"\x89MCAP0\r\n":
        raise ValueError(f"{src} is not an MCAP file (bad magic); nothing to recover")
    if in_place:
        dst = src.with_name(src.stem + ".recovering.mcap")
    else:
        dst = Path(out) if out else src.with_name(src.stem + ".recovered.mcap")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    new_schema: dict[int, int] = {}
    new_channel: dict[int, int] = {}
    n_chunks = bad = n_msgs = n_meta = n_att = 0
    truncated, reason, stopped = True, "no footer (file was not closed)", 0
    last_time = 0
    events_channel_old: int | None = None
    with open(dst, "wb") as fo:
        w = Writer(fo, compression=CompressionType.ZSTD, index_types=IndexType.ALL)
        w.start(profile="", library=LIBRARY)

        def ensure_channel(cid: int) -> int | None:
            ch = channels.get(cid)
            if ch is None:
                return None
            if cid not in new_channel:
                sid = 0
                if ch.schema_id:
                    sc = schemas.get(ch.schema_id)
                    if sc is None:
                        return None
                    if sc.id not in new_schema:
                        new_schema[sc.id] = w.register_schema(sc.name, sc.encoding, sc.data)
                    sid = new_schema[sc.id]
                new_channel[cid] = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
            return new_channel[cid]

        def put(m: Message) -> None:
            nonlocal n_msgs, last_time
            cid = ensure_channel(m.channel_id)
            if cid is None:
                return
            w.add_message(cid, m.log_time, m.data, m.publish_time, m.sequence)
            n_msgs += 1
            last_time = max(last_time, m.log_time)

        def note(rec) -> None:
            nonlocal events_channel_old
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
                if rec.topic == "/events":
                    events_channel_old = rec.id

        for rec, off, err in _records(src):
            if rec is None:
                reason, stopped = err, off
                break
            stopped = off
            name = type(rec).__name__
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception:  # noqa: BLE001 - a damaged chunk is skipped, the rest kept
                    bad += 1
                    continue
                n_chunks += 1
                for r in inner:
                    note(r)
                    if isinstance(r, Message):
                        put(r)
            elif isinstance(rec, (Schema, Channel)):
                note(rec)
            elif isinstance(rec, Message):
                put(rec)
            elif isinstance(rec, Metadata):
                w.add_metadata(rec.name, dict(rec.metadata))
                n_meta += 1
            elif isinstance(rec, Attachment):
                w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                n_att += 1
            elif name == "DataEnd":
                truncated, reason = False, "file was complete"
        events = list(extra_events or [])
        if truncated:
            events.append({"type": "error", "detail": f"recovered by graspkit recover: {reason}; "
                           f"data after byte {stopped} lost"})
        if events:
            if events_channel_old is not None and ensure_channel(events_channel_old) is not None:
                cid = new_channel[events_channel_old]
            else:
                sid = w.register_schema("graspkit.Event", "jsonschema",
                                        json.dumps({"type": "object"}).encode())
                cid = w.register_channel("/events", "json", sid)
            for e in events:
                w.add_message(cid, last_time, json.dumps(e).encode(), last_time)
        w.finish()
        fo.flush()
        os.fsync(fo.fileno())
    if in_place:
        os.replace(dst, src)
        dst = src
    return RecoverReport(src, dst, n_chunks, bad, n_msgs, n_meta, n_att, truncated, stopped, reason)
