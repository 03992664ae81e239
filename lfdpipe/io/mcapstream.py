"""Sequential MCAP reading that survives truncation and reports where a file broke.

One pass, in file order, with chunk CRCs checked. A recorder that crashed leaves a file
without footer or with a cut chunk: every message before the break is still yielded,
and :attr:`McapStream.error` says what stopped the read.

The mcap library's stream reader walks the file's records (and checks the data
section's CRC); the records inside a chunk are walked here, after the chunk's CRC is
checked: a Message record's fixed fields come from one ``struct`` unpack instead of the
library's field-by-field reads, and message indexes are skipped unparsed (a sequential
pass does not use them). Together that is the largest part of an ingest's time.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader

from lfdpipe.errors import InputError

__all__ = ["MCAP_MAGIC", "McapStream", "check_mcap_magic"]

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


def _chunk_records(data: bytes) -> Iterator[Schema | Channel | Message]:
    """Yield the Schema, Channel and Message records of a chunk's data, in order."""
    pos, end = 0, len(data)
    while pos < end:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body, stop = pos + 9, pos + 9 + length
        if stop > end:
            raise ValueError(f"record of {length} bytes runs past its chunk's end")
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise ValueError(f"message record of {length} bytes")
            cid, seq, log_time, pub_time = _MESSAGE_HEAD.unpack_from(data, body)
            yield Message(
                channel_id=cid, log_time=log_time, data=data[body + 22 : stop],
                publish_time=pub_time, sequence=seq,
            )  # fmt: skip
        elif opcode == Opcode.CHANNEL:
            yield Channel.read(ReadDataStream(BytesIO(data[body:stop])))
        elif opcode == Opcode.SCHEMA:
            yield Schema.read(ReadDataStream(BytesIO(data[body:stop])))
        pos = stop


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
        with self.path.open("rb") as f:
            yield from self._records(f)

    def _records(self, f: BinaryIO) -> Iterator[tuple[Channel, Message]]:
        reader = _Records(f, validate_crcs=True, emit_chunks=True)
        saw_footer = False
        try:
            for outer in reader.records:
                inner = _chunk_records(_chunk_data(outer)) if isinstance(outer, Chunk) else [outer]
                yield from self._handle(inner)
                if type(outer).__name__ == "Footer":
                    saw_footer = True
        except _BREAK_ERRORS as exc:
            self.error = f"stream breaks at byte {f.tell()} ({type(exc).__name__}: {exc})"
            # a complete file ends with the magic: then the break is damage, not a cut
            f.seek(-len(MCAP_MAGIC), 2)
            self.corrupt = f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
        self.bytes_read = f.tell()
        if not saw_footer and not self.error:
            self.error = "file ends before the MCAP footer"

    def _handle(self, records: Any) -> Iterator[tuple[Channel, Message]]:
        for record in records:
            kind = type(record).__name__
            if isinstance(record, Message):
                channel = self.channels.get(record.channel_id)
                if channel is not None:
                    cid = record.channel_id
                    self.read_counts[cid] = self.read_counts.get(cid, 0) + 1
                    yield channel, record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            elif isinstance(record, Schema):
                self.schemas[record.id] = record
            elif kind == "Header":
                self.profile = getattr(record, "profile", "")
                self.library = getattr(record, "library", "")
            elif kind == "Statistics":
                self.announced = dict(getattr(record, "channel_message_counts", {}) or {})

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
