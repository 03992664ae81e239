"""Sequential MCAP reading that survives truncation and reports where a file broke.

One pass, in file order, with chunk CRCs checked. A recorder that crashed leaves a file
without footer or with a cut chunk: every message before the break is still yielded,
and :attr:`McapStream.error` says what stopped the read.

The mcap library's stream reader walks the file's records (and checks the data
section's CRC); the records inside a chunk are walked here, after the chunk's CRC is
checked: one tight loop finds the record offsets, and the fixed fields of every Message
record (channel, sequence, times, payload bounds) are gathered with numpy, so a chunk
comes out as one :class:`MessageBlock` of arrays over its bytes. Message indexes are
skipped unparsed (a sequential pass does not use them). A bulk decoder reads the
payloads straight from the block; :meth:`McapStream.messages` makes one ``Message`` per
record from it for everything else.
"""

from __future__ import annotations

import re
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader

from lfdpipe.errors import InputError

__all__ = ["MCAP_MAGIC", "McapStream", "MessageBlock", "check_mcap_magic"]

MCAP_MAGIC = b"\x89MCAP0\r\n"

# What the mcap library raises on a cut or corrupted stream (CRC errors are ValueError).
_BREAK_ERRORS = (
    McapError,
    struct.error,
    zlib.error,
    zstandard.ZstdError,
    EOFError,
    ValueError,
    RuntimeError,
    KeyError,
    # a declared length larger than the file: refused at the read or the allocation
    OverflowError,
    MemoryError,
)


def break_reason(exc: BaseException) -> str:
    """Say in the file's terms why reading stopped (``chunk CRC mismatch``), not Python's."""
    text = str(exc)
    kind = type(exc).__name__
    if kind == "EndOfFile" or isinstance(exc, EOFError):
        return "the file ends inside a record"
    if kind == "RecordLengthLimitExceeded":
        m = re.match(r"(.+?) record has length (\d+)", text)
        what = m.group(1).lower().replace("_", " ") if m else "a"
        size = f" of {m.group(2)} bytes" if m else ""
        return f"{what} record declares a length{size}, more than the file holds"
    if kind == "InvalidMagic":
        return "a magic number is missing or damaged"
    m = re.match(r"crc validation failed in (\w+)", text)
    if m:
        return f"{m.group(1).lower()} CRC mismatch"
    if isinstance(exc, zstandard.ZstdError):
        return "zstd-compressed chunk data corrupt"
    if isinstance(exc, RuntimeError) and "LZ4" in text.upper():
        return "lz4-compressed chunk data corrupt"
    if isinstance(exc, zlib.error):
        return "compressed data corrupt"
    if isinstance(exc, UnicodeDecodeError):
        return "a text field (a topic, schema or metadata string) is not UTF-8"
    if isinstance(exc, struct.error):
        m = re.search(r"buffer of (\d+) bytes", text)
        return "a record is cut short" + (f" ({m.group(1)} bytes expected)" if m else "")
    if isinstance(exc, MemoryError | OverflowError):
        return "a record declares a length larger than can be read"
    if isinstance(exc, KeyError):
        return f"a record names an unknown id or compression ({text})"
    if isinstance(exc, McapError):
        return f"malformed record ({text})" if text else "malformed record"
    return text or "malformed record"


def check_mcap_magic(path: Path) -> None:
    """Raise InputError unless ``path`` starts with the MCAP magic bytes."""
    try:
        with path.open("rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise InputError(f"{path}: cannot open ({exc.strerror})") from None
    if head != MCAP_MAGIC:
        what = "empty file" if not head else "not an MCAP file"
        raise InputError(f"{path}: {what} (expected the MCAP magic bytes)")


_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length


class _Records(StreamReader):
    """The library's stream reader, message indexes skipped instead of parsed."""

    def _read_record(self, opcode: int, length: int) -> Any:
        if opcode == Opcode.MESSAGE_INDEX:
            self._stream.read(length)  # still counted in the data section's CRC
            return None
        return super()._read_record(opcode, length)


def _chunk_data(chunk: Chunk) -> bytes:
    """Return a chunk's records, decompressed and checked against its CRC."""
    if chunk.compression == "zstd":
        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        try:
            import lz4.frame  # type: ignore[import-untyped]
        except ImportError:
            raise McapError("lz4-compressed chunk and the lz4 package is not installed") from None
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(
            f"chunk decompresses to {len(data)} bytes, its record says {chunk.uncompressed_size}"
        )
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("crc validation failed in Chunk")
    return data


@dataclass(frozen=True)
class MessageBlock:
    """The messages of one chunk (or one message outside any chunk) as arrays.

    Message ``i`` is on channel ``channel_id[i]``, logged at ``log_time[i]`` (uint64 as on
    the wire), with its payload at ``data[start[i]:stop[i]]``; in file order. A bulk
    reader takes the payloads from ``data`` without one object per message.
    """

    data: bytes
    channel_id: npt.NDArray[np.int64]
    log_time: npt.NDArray[np.uint64]
    publish_time: npt.NDArray[np.uint64]
    sequence: npt.NDArray[np.int64]
    start: npt.NDArray[np.int64]
    stop: npt.NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.start.size)

    def payload(self, i: int) -> bytes:
        """Return message ``i``'s payload."""
        return self.data[int(self.start[i]) : int(self.stop[i])]

    def take(self, index: npt.NDArray[np.int64]) -> MessageBlock:
        """Return the block of the messages at ``index`` (same data)."""
        return MessageBlock(
            self.data, self.channel_id[index], self.log_time[index],
            self.publish_time[index], self.sequence[index], self.start[index],
            self.stop[index],
        )  # fmt: skip


def _field(buf: npt.NDArray[np.uint8], at: npt.NDArray[np.int64], dtype: str) -> np.ndarray:
    """Gather one little-endian field at byte offsets ``at`` of ``buf``."""
    size = np.dtype(dtype).itemsize
    out: np.ndarray = buf[at[:, None] + np.arange(size)].view(dtype)[:, 0]
    return out


def _walk(data: bytes) -> tuple[list[int], list[int], Exception | None]:
    """Return the offsets of a chunk's Message records and of its Channel/Schema records.

    A record that runs past the chunk's end stops the walk: the records before it are
    returned with the error.
    """
    messages: list[int] = []
    others: list[int] = []
    add_message, add_other = messages.append, others.append
    unpack = _RECORD_HEAD.unpack_from
    pos, end = 0, len(data)
    try:
        while pos < end:
            opcode, length = unpack(data, pos)
            stop = pos + 9 + length
            if stop > end:
                raise ValueError(f"record of {length} bytes runs past its chunk's end")
            if opcode == 5:  # Opcode.MESSAGE
                add_message(pos)
            elif opcode == 4 or opcode == 3:  # Opcode.CHANNEL, Opcode.SCHEMA
                add_other(pos)
            pos = stop
    except (ValueError, struct.error) as exc:
        return messages, others, exc
    return messages, others, None


def _message_arrays(data: bytes, at: npt.NDArray[np.int64]) -> tuple[np.ndarray, ...]:
    """Return the fields of the Message records at offsets ``at``.

    They are channel id, sequence, log time, publish time, payload start and stop.
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    length = _field(buf, at + 1, "<u8").astype(np.int64)
    short = np.flatnonzero(length < _MESSAGE_HEAD.size)
    if short.size:
        raise ValueError(f"message record of {int(length[short[0]])} bytes")
    body = at + 9
    return (
        _field(buf, body, "<u2").astype(np.int64),
        _field(buf, body + 2, "<u4").astype(np.int64),
        _field(buf, body + 6, "<u8"),
        _field(buf, body + 14, "<u8"),
        body + _MESSAGE_HEAD.size,
        body + length,
    )


class McapStream:
    """Iterate the messages of one MCAP file in file order.

    Attributes
    ----------
    schemas, channels : dict
        Records seen so far, keyed by id (channels with no message are kept too).
    profile, library : str
        From the header.
    error : str
        Empty when the file was read to its footer; otherwise why reading stopped.
    corrupt : bool
        The read broke although the file is complete (ends with the magic): a damaged
        chunk (CRC mismatch, bad compression), not a recorder that was cut off.
    """

    def __init__(self, path: Path) -> None:
        check_mcap_magic(path)
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.profile = ""
        self.library = ""
        self.error = ""
        self.corrupt = False
        self.bytes_read = 0
        #: messages read per channel id, and the counts the summary's Statistics announce
        self.read_counts: dict[int, int] = {}
        self.announced: dict[int, int] | None = None

    @property
    def truncated(self) -> bool:
        """Whether the read stopped before the footer."""
        return bool(self.error)

    def messages(self) -> Iterator[tuple[Channel, Message]]:
        """Yield ``(channel, message)`` for every message up to the end or the break."""
        for block in self.blocks():
            cols = (
                block.channel_id.tolist(), block.log_time.tolist(), block.publish_time.tolist(),
                block.sequence.tolist(), block.start.tolist(), block.stop.tolist(),
            )  # fmt: skip
            data, channels = block.data, self.channels
            for cid, log_time, pub_time, seq, a, b in zip(*cols, strict=True):
                yield channels[cid], Message(
                    channel_id=cid, log_time=log_time, data=data[a:b],
                    publish_time=pub_time, sequence=seq,
                )  # fmt: skip

    def blocks(self) -> Iterator[MessageBlock]:
        """Yield the messages, one :class:`MessageBlock` per chunk, up to the end or the break.

        Only messages on a channel known when they come are yielded (as the spec wants
        a Channel record before its messages); they are counted in :attr:`read_counts`.
        """
        with self.path.open("rb") as f:
            yield from self._blocks(f)

    def _blocks(self, f: BinaryIO) -> Iterator[MessageBlock]:
        reader = _Records(f, validate_crcs=True, emit_chunks=True)
        saw_footer = False
        try:
            for outer in reader.records:
                if isinstance(outer, Chunk):
                    yield from self._chunk_blocks(_chunk_data(outer))
                elif isinstance(outer, Message):
                    block = self._lone(outer)
                    if block is not None:
                        yield block
                else:
                    self._register(outer)
                    if type(outer).__name__ == "Footer":
                        saw_footer = True
        except _BREAK_ERRORS as exc:
            self.error = f"stream breaks at byte {f.tell()}: {break_reason(exc)}"
            # a complete file ends with the magic: then the break is damage, not a cut
            f.seek(-len(MCAP_MAGIC), 2)
            self.corrupt = f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
        self.bytes_read = f.tell()
        if not saw_footer and not self.error:
            self.error = "file ends before the MCAP footer"

    def _register(self, record: Any) -> None:
        """Keep what a record outside any chunk tells: a channel, a schema, the header..."""
        kind = type(record).__name__
        if isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif kind == "Header":
            self.profile = getattr(record, "profile", "")
            self.library = getattr(record, "library", "")
        elif kind == "Statistics":
            self.announced = dict(getattr(record, "channel_message_counts", {}) or {})

    def _lone(self, m: Message) -> MessageBlock | None:
        """Return a message outside any chunk as a block of one (None: unknown channel)."""
        if m.channel_id not in self.channels:
            return None
        self.read_counts[m.channel_id] = self.read_counts.get(m.channel_id, 0) + 1
        data = bytes(m.data)
        return MessageBlock(
            data, np.array([m.channel_id]), np.array([m.log_time], dtype=np.uint64),
            np.array([m.publish_time], dtype=np.uint64), np.array([m.sequence]),
            np.array([0]), np.array([len(data)]),
        )  # fmt: skip

    def _chunk_blocks(self, data: bytes) -> Iterator[MessageBlock]:
        offsets, others, error = _walk(data)
        known = set(self.channels)
        defined: dict[int, int] = {}  # channel id -> offset of its record in this chunk
        for pos in others:
            opcode, length = _RECORD_HEAD.unpack_from(data, pos)
            body = ReadDataStream(BytesIO(data[pos + 9 : pos + 9 + length]))
            if opcode == Opcode.CHANNEL:
                channel = Channel.read(body)
                if channel.id not in known:
                    defined.setdefault(channel.id, pos)
                self.channels[channel.id] = channel
            else:
                schema = Schema.read(body)
                self.schemas[schema.id] = schema
        if offsets:
            at = np.asarray(offsets, dtype=np.int64)
            cid, seq, log_time, pub_time, start, stop = _message_arrays(data, at)
            keep = np.isin(cid, list(known))
            for c, pos in defined.items():  # defined in this chunk: known after its record
                keep |= (cid == c) & (at > pos)
            if not keep.all():
                idx = np.flatnonzero(keep)
                cid, seq, log_time, pub_time = cid[idx], seq[idx], log_time[idx], pub_time[idx]
                start, stop = start[idx], stop[idx]
            if cid.size:
                ids, n = np.unique(cid, return_counts=True)
                for c, k in zip(ids.tolist(), n.tolist(), strict=True):
                    self.read_counts[c] = self.read_counts.get(c, 0) + k
                yield MessageBlock(data, cid, log_time, pub_time, seq, start, stop)
        if error is not None:
            raise error

    def count_mismatches(self) -> list[tuple[str, int, int]]:
        """Return (topic, read, announced) of every channel whose count is not the summary's.

        Empty without a Statistics record in the summary.
        """
        if self.announced is None:
            return []
        out = []
        for cid in sorted(set(self.announced) | set(self.read_counts)):
            got, want = self.read_counts.get(cid, 0), self.announced.get(cid, 0)
            if got != want:
                ch = self.channels.get(cid)
                out.append((ch.topic if ch else f"channel {cid}", got, want))
        return out

    def schema_of(self, channel: Channel) -> Schema | None:
        """Return the schema record of ``channel`` (None for schemaless channels)."""
        return self.schemas.get(channel.schema_id)
