"""The one module that talks to the mcap library: raw records in and out, indexes, recovery.

Everything above this works on ``RawMessage`` (channel, times, bytes) and never sees MCAP
records. Reading is defensive: a session file may be truncated by a crash or damaged on disk,
and every problem surfaces as one ``SessionError`` naming the file.
"""

from __future__ import annotations

import hashlib
import heapq
import io
import json
import os
import struct
import threading
from collections import OrderedDict
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from isal.isal_zlib import crc32
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Chunk, Header, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import breakup_chunk, get_chunk_data_stream
from mcap.writer import CompressionType, Writer

from pipelines.session.errors import SessionError

MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
_RECORD_HEADER = struct.Struct("<BQ")  # opcode, length
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offset start, summary CRC
_MAX_CHUNK_BYTES = 1 << 30  # refuse to inflate a (corrupted) size field beyond this


@dataclass(frozen=True)
class ChannelInfo:
    """A channel as stored: its topic, encodings and schema."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    metadata: dict[str, str]


@dataclass(frozen=True)
class RawMessage:
    channel: ChannelInfo
    log_time_ns: int
    publish_time_ns: int
    data: bytes


# ---------------------------------------------------------------------------------------------
# Writing


class _Unbuffered:
    """File wrapper that is *not* an io.RawIOBase, so mcap's Writer does not add a buffer:
    every record batch it emits reaches the OS at once and survives SIGKILL of the recorder."""

    def __init__(self, raw: io.FileIO) -> None:
        self._raw = raw

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = self._raw.write(view)
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self._raw.tell()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._raw.close()

    def fsync(self) -> None:
        os.fsync(self._raw.fileno())


class McapOut:
    """A chunked MCAP file being written; ``flush_chunk`` closes the open chunk onto disk."""

    def __init__(self, path: Path, *, compression: str, chunk_size_bytes: int, library: str) -> None:
        if compression not in COMPRESSIONS:
            raise SessionError(f"{path}: unknown compression {compression!r} (use lz4, zstd or none)")
        self._file = _Unbuffered(io.FileIO(path, "xb"))  # never overwrite a recording
        self._writer = Writer(
            self._file,  # type: ignore[arg-type]
            chunk_size=chunk_size_bytes,
            compression=COMPRESSIONS[compression],
        )
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[str, int] = {}

    def channel(
        self,
        topic: str,
        *,
        message_encoding: str,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        metadata: dict[str, str] | None = None,
    ) -> int:
        """Id of the channel for ``topic``, registering it (and its schema) on first use."""
        if topic in self._channels:
            return self._channels[topic]
        schema_id = 0  # schemaless (see codec.json_message_schema)
        if schema_encoding:
            key = (schema_name, schema_encoding, schema_data)
            if key not in self._schemas:
                self._schemas[key] = self._writer.register_schema(schema_name, schema_encoding, schema_data)
            schema_id = self._schemas[key]
        cid = self._writer.register_channel(topic, message_encoding, schema_id, metadata or {})
        self._channels[topic] = cid
        return cid

    def message(self, channel_id: int, log_time_ns: int, data: bytes, publish_time_ns: int, seq: int) -> None:
        self._writer.add_message(channel_id, log_time_ns, data, publish_time_ns, seq)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def attachment(self, name: str, media_type: str, data: bytes, t_ns: int) -> None:
        self._writer.add_attachment(create_time=t_ns, log_time=t_ns, name=name, media_type=media_type, data=data)

    def flush_chunk(self) -> None:
        self._writer.flush()

    def finish(self) -> None:
        self._writer.finish()
        self._file.fsync()
        self._file.close()

    def abandon(self) -> None:
        self._file.close()


# ---------------------------------------------------------------------------------------------
# Reading


def _records_at(records: bytes, offset: int = 0) -> tuple[ReadDataStream, int]:
    """The mcap library's record stream over a chunk's decompressed records, from ``offset``."""
    buf = io.BytesIO(records)  # shares the bytes: no copy
    buf.seek(offset)
    return ReadDataStream(buf), len(records) - offset


def _message(stream: ReadDataStream, end: int) -> Message | None:
    """The next record, read by the mcap library: a Message, or None for any other record (skipped)."""
    opcode, length = stream.read1(), stream.read8()
    if stream.count + length > end:
        raise McapError("record runs past the end of its chunk")
    if opcode == Opcode.MESSAGE:
        if length < 22:  # channel id, sequence and two times: the library would read on into the next record
            raise McapError("message record too short")
        return Message.read(stream, length)
    stream.read(length)
    return None


def _chunk_messages(records: bytes) -> Iterator[Message]:
    """Every Message record in a chunk (``breakup_chunk`` without decompressing the chunk again)."""
    stream, end = _records_at(records)
    while stream.count < end:
        if (m := _message(stream, end)) is not None:
            yield m


def _message_at(records: bytes, offset: int) -> Message:
    """The Message record at ``offset`` in a chunk, where a message index points."""
    if not 0 <= offset < len(records):
        raise McapError("message index points outside its chunk")
    m = _message(*_records_at(records, offset))
    if m is None:
        raise McapError("message index points at no message")
    return m


class McapIn:
    """A finished, indexed MCAP file opened for reading (summary, indexes, chunk cache).

    Safe to read from any number of threads (the coding page, its Rerun replay and its 3D view
    read one session at once): after the summary, every read is a positional ``os.pread`` of a
    record whose extent the summary gives, so no thread moves a file position under another, and
    the chunk cache is behind a lock."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise SessionError(f"{path}: no such file") from None
        except OSError as e:
            raise SessionError(f"{path}: cannot read ({e.strerror})") from None
        if path.is_dir():
            raise SessionError(f"{path}: is a directory, not an MCAP session file")
        if size == 0:
            raise SessionError(f"{path}: empty file, not an MCAP session")
        self._f: IO[bytes] = open(path, "rb")
        try:
            if self._f.read(len(MAGIC)) != MAGIC:
                raise SessionError(f"{path}: not an MCAP file (bad magic bytes)")
            self._f.seek(0)
            reader = SeekingReader(self._f, record_size_limit=size)
            try:
                summary = reader.get_summary()
            except Exception:
                summary = None
            if summary is None or summary.statistics is None:
                raise SessionError(
                    f"{path}: incomplete MCAP (no readable summary: the recording did not finish "
                    f"or the file is damaged); run `gazewoz session recover {path}`"
                )
            self.library = reader.get_header().library
            self._summary = summary
            self.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            self._attachments = list(summary.attachment_indexes)
            self.channels = {cid: self._channel_info(ch) for cid, ch in summary.channels.items()}
            self.message_counts = dict(summary.statistics.channel_message_counts)
            self.start_ns = summary.statistics.message_start_time
            self.end_ns = summary.statistics.message_end_time
            self._chunks = sorted(summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
            for c in self._chunks:
                if c.chunk_start_offset + c.chunk_length > size:
                    raise McapError("chunk index points past the end of the file")
        except SessionError:
            self._f.close()
            raise
        except Exception as e:
            self._f.close()
            raise SessionError(f"{path}: damaged MCAP summary ({_describe(e)})") from None
        self._fd = self._f.fileno()
        self._lock = threading.Lock()  # the chunk cache's order; reads and decompression run unlocked
        self._cache: OrderedDict[int, bytes] = OrderedDict()
        self._indexes: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _channel_info(self, ch: Channel) -> ChannelInfo:
        schema: Schema | None = self._summary.schemas.get(ch.schema_id) if ch.schema_id else None
        meta = dict(ch.metadata)
        if schema is None:  # schemaless JSON channels name their schema in the metadata
            return ChannelInfo(
                ch.id,
                ch.topic,
                ch.message_encoding,
                meta.get("schema_name", ""),
                "",
                meta.get("json_schema", "").encode(),
                meta,
            )
        return ChannelInfo(ch.id, ch.topic, ch.message_encoding, schema.name, schema.encoding, bytes(schema.data), meta)

    def close(self) -> None:
        self._f.close()

    def content_hash(self) -> str:
        """SHA-256 of the summary section (schemas, channels, every chunk's extent, time span and
        size, the statistics) and of the metadata records: it names the file's content without
        reading its data, and any other recording differs in it."""
        size = os.fstat(self._fd).st_size
        footer = os.pread(self._fd, _FOOTER.size, size - len(MAGIC) - _FOOTER.size)
        opcode, _length, summary_start, _offsets, _crc = _FOOTER.unpack(footer)
        if opcode != Opcode.FOOTER or not 0 < summary_start <= size:
            raise SessionError(f"{self.path}: damaged MCAP footer")
        h = hashlib.sha256(os.pread(self._fd, size - summary_start, summary_start))
        h.update(json.dumps(self.metadata, sort_keys=True).encode())
        return h.hexdigest()

    def _record(self, offset: int, length: int | None = None) -> tuple[int, ReadDataStream]:
        """(opcode, body stream) of the record at ``offset``; ``length`` is the whole record's
        (opcode and length prefix included) where an index gives it."""
        if length is None:
            head = os.pread(self._fd, _RECORD_HEADER.size, offset)
            if len(head) < _RECORD_HEADER.size:
                raise McapError("record header past the end of the file")
            length = _RECORD_HEADER.size + _RECORD_HEADER.unpack(head)[1]
        if length > _MAX_CHUNK_BYTES + (1 << 20):
            raise McapError(f"record claims {length} bytes")
        data = os.pread(self._fd, length, offset)
        if len(data) < length:
            raise McapError("record runs past the end of the file")
        opcode, body_length = _RECORD_HEADER.unpack_from(data)
        if _RECORD_HEADER.size + body_length != length:
            raise McapError("record length disagrees with its index")
        return opcode, ReadDataStream(io.BytesIO(memoryview(data)[_RECORD_HEADER.size :]))

    def attachment(self, name: str) -> bytes | None:
        for a in self._attachments:
            if a.name == name:
                try:
                    opcode, body = self._record(a.offset, a.length)
                    if opcode != Opcode.ATTACHMENT:
                        raise McapError("attachment index points at another record")
                    return Attachment.read(body).data
                except Exception as e:
                    raise SessionError(f"{self.path}: damaged attachment {name!r} ({_describe(e)})") from None
        return None

    def attachment_names(self) -> list[str]:
        return [a.name for a in self._attachments]

    def _chunk_records(self, i: int) -> bytes:
        """Decompressed (by the mcap library), CRC-checked records of chunk ``i`` (small LRU cache)."""
        with self._lock:
            if i in self._cache:
                self._cache.move_to_end(i)
                return self._cache[i]
        ci = self._chunks[i]
        try:
            opcode, body = self._record(ci.chunk_start_offset, ci.chunk_length)
            if opcode != Opcode.CHUNK:
                raise McapError("chunk index points at another record")
            chunk = Chunk.read(body)
            if chunk.uncompressed_size > _MAX_CHUNK_BYTES:  # lz4 would inflate a corrupted size unbounded
                raise McapError(f"chunk claims {chunk.uncompressed_size} bytes")
            if chunk.compression not in ("", "lz4", "zstd"):  # the library would take it as uncompressed
                raise McapError(f"unsupported chunk compression {chunk.compression!r}")
            stream, size = get_chunk_data_stream(chunk)
            data = stream.read(size)  # the decompressed bytes themselves (BytesIO hands them over whole)
            # the CRC by isal, not the library's zlib.crc32: the same CRC-32, ~3.5x faster (0.4 ms a chunk)
            if size != chunk.uncompressed_size or (chunk.uncompressed_crc and crc32(data) != chunk.uncompressed_crc):
                raise McapError("chunk CRC or size mismatch")
        except Exception as e:
            raise SessionError(
                f"{self.path}: damaged chunk at byte {ci.chunk_start_offset} ({_describe(e)}); "
                f"`gazewoz session recover` can salvage the rest"
            ) from None
        with self._lock:
            self._cache[i] = data
            if len(self._cache) > 4:
                self._cache.popitem(last=False)
        return data

    def iter_messages(
        self, channel_ids: Iterable[int] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """Messages in log-time order (ties in file order), ``start_ns <= t < end_ns``."""
        wanted = set(self.channels) if channel_ids is None else set(channel_ids)
        heap: list[tuple[int, int, int, Any]] = []
        seq = 0
        for i, ci in enumerate(self._chunks):
            if not wanted & set(ci.message_index_offsets) and ci.message_index_offsets:
                continue
            if end_ns is not None and ci.message_start_time >= end_ns:
                continue
            if start_ns is not None and ci.message_end_time < start_ns:
                continue
            heap.append((ci.message_start_time, 0, i, i))
        heapq.heapify(heap)
        while heap:
            _t, kind, _, item = heapq.heappop(heap)
            if kind == 1:
                yield item
                continue
            records = self._chunk_records(item)
            try:
                for m in _chunk_messages(records):
                    if m.channel_id not in wanted:
                        continue
                    log_t = m.log_time
                    if (start_ns is not None and log_t < start_ns) or (end_ns is not None and log_t >= end_ns):
                        continue
                    channel = self.channels.get(m.channel_id)
                    if channel is None:
                        raise McapError(f"message on unknown channel {m.channel_id}")
                    seq += 1
                    heapq.heappush(heap, (log_t, 1, seq, RawMessage(channel, log_t, m.publish_time, m.data)))
            except Exception as e:
                raise SessionError(f"{self.path}: damaged chunk contents ({_describe(e)})") from None

    def index(self, channel_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(log times, chunk numbers, offsets) of every message on a channel, sorted by time,
        read from the message index records alone (no chunk is decompressed)."""
        if channel_id in self._indexes:
            return self._indexes[channel_id]
        times: list[int] = []
        chunks: list[int] = []
        offsets: list[int] = []
        try:
            for i, ci in enumerate(self._chunks):
                off = ci.message_index_offsets.get(channel_id)
                if off is None:
                    continue
                opcode, body = self._record(off)
                if opcode != Opcode.MESSAGE_INDEX:
                    raise McapError("message index offset points at another record")
                mi = MessageIndex.read(body)
                for t, o in mi.records:
                    if o >= ci.uncompressed_size:
                        raise McapError("message index offset outside its chunk")
                    times.append(t)
                    chunks.append(i)
                    offsets.append(o)
        except Exception as e:
            raise SessionError(f"{self.path}: damaged message index ({_describe(e)})") from None
        t_arr = np.asarray(times, dtype=np.int64)
        order = np.argsort(t_arr, kind="stable")
        idx = (t_arr[order], np.asarray(chunks, np.int64)[order], np.asarray(offsets, np.int64)[order])
        if len(t_arr) != self.message_counts.get(channel_id, len(t_arr)):
            raise SessionError(f"{self.path}: message index and statistics disagree for channel {channel_id}")
        self._indexes[channel_id] = idx
        return idx

    def read_at(self, chunk: int, offset: int) -> RawMessage:
        records = self._chunk_records(chunk)
        try:
            m = _message_at(records, offset)
            return RawMessage(self.channels[m.channel_id], m.log_time, m.log_time, m.data)
        except Exception as e:
            raise SessionError(f"{self.path}: damaged message record ({_describe(e)})") from None


def _describe(e: BaseException) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


# ---------------------------------------------------------------------------------------------
# Recovery


@dataclass(frozen=True)
class Salvage:
    """What a damaged file still holds, record by record, up to where it becomes unreadable."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: list[tuple[int, int, int, int, bytes]]  # channel id, seq, log, publish, data
    metadata: list[Metadata]
    attachments: list[Attachment]
    good_bytes: int
    total_bytes: int
    skipped_chunks: int
    chunk_compression: str


_SALVAGED = (Opcode.HEADER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.CHUNK, Opcode.METADATA, Opcode.ATTACHMENT)


def _parse_record(opcode: int, body: bytes) -> list[Any]:
    """The record(s) in one record body; a chunk gives its CRC-checked contents, then itself."""
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(stream)
        if chunk.uncompressed_size > _MAX_CHUNK_BYTES:
            raise McapError(f"chunk claims {chunk.uncompressed_size} bytes")
        return [*breakup_chunk(chunk, validate_crc=True), chunk]
    reader = {
        Opcode.HEADER: Header.read,
        Opcode.SCHEMA: Schema.read,
        Opcode.CHANNEL: Channel.read,
        Opcode.METADATA: Metadata.read,
        Opcode.ATTACHMENT: Attachment.read,
    }[opcode]
    return [reader(stream)]


def salvage(path: Path) -> Salvage:
    """Read every intact record of a possibly truncated or damaged MCAP file.

    Records are read one at a time; a chunk that fails its CRC is skipped, and reading stops at
    the first record that runs past the end of the file (the part a crash cut off)."""
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise SessionError(f"{path}: not an MCAP file (bad magic bytes)")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[tuple[int, int, int, int, bytes]] = []
    metadata: list[Metadata] = []
    attachments: list[Attachment] = []
    skipped = 0
    compression = "lz4"
    pos = len(MAGIC)
    good = pos
    while pos + _RECORD_HEADER.size <= len(data):
        opcode, length = _RECORD_HEADER.unpack_from(data, pos)
        end = pos + _RECORD_HEADER.size + length
        if end > len(data):
            break  # truncated: the crash cut this record off
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            good = end
            break
        record = data[pos:end]
        pos = end
        if opcode not in _SALVAGED:
            good = end  # indexes are rebuilt, so old ones are not needed
            continue
        try:
            parsed = _parse_record(opcode, record[_RECORD_HEADER.size :])
        except Exception:
            if opcode == Opcode.CHUNK:
                skipped += 1
                good = end
                continue
            break
        if opcode == Opcode.CHUNK:
            compression = parsed.pop().compression or "none"  # type: ignore[union-attr]
        for r in parsed:
            if isinstance(r, Schema):
                schemas[r.id] = r
            elif isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Metadata):
                metadata.append(r)
            elif isinstance(r, Attachment):
                attachments.append(r)
            elif isinstance(r, Message):
                messages.append((r.channel_id, r.sequence, r.log_time, r.publish_time, bytes(r.data)))
        good = end
    # A finished file repeats its schemas and channels in the summary: that rescues the messages
    # of later chunks when the chunk that first defined their channel is damaged.
    try:
        summary = SeekingReader(io.BytesIO(data), record_size_limit=len(data)).get_summary()
    except Exception:
        summary = None
    if summary is not None:
        for sid, schema in summary.schemas.items():
            schemas.setdefault(sid, schema)
        for cid, channel in summary.channels.items():
            channels.setdefault(cid, channel)
    return Salvage(schemas, channels, messages, metadata, attachments, good, len(data), skipped, compression)


def write_salvage(s: Salvage, out: Path, *, library: str, extra_metadata: dict[str, str]) -> int:
    """Write the salvaged records as a new, finished and indexed MCAP file (atomically)."""
    tmp = out.with_name(f".{out.name}.partial")
    tmp.unlink(missing_ok=True)
    w = McapOut(
        tmp,
        compression=s.chunk_compression if s.chunk_compression in COMPRESSIONS else "lz4",
        chunk_size_bytes=2 << 20,
        library=library,
    )
    written = 0
    try:
        ids: dict[int, int] = {}
        for cid, ch in s.channels.items():
            sc = s.schemas.get(ch.schema_id)
            if ch.schema_id != 0 and sc is None:
                continue  # its schema record was lost with a damaged chunk: nobody could decode it
            ids[cid] = w.channel(
                ch.topic,
                message_encoding=ch.message_encoding,
                schema_name=sc.name if sc else "",
                schema_encoding=sc.encoding if sc else "",
                schema_data=bytes(sc.data) if sc else b"",
                metadata=dict(ch.metadata),
            )
        for m in s.metadata:
            w.metadata(m.name, dict(m.metadata))
        for a in s.attachments:
            w.attachment(a.name, a.media_type, bytes(a.data), a.log_time)
        for cid, seq, log_t, pub_t, payload in s.messages:
            if cid in ids:
                w.message(ids[cid], log_t, payload, pub_t, seq)
                written += 1
        w.metadata("recovery", extra_metadata)
        w.finish()
    except BaseException:
        w.abandon()
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, out)
    return written
