"""A property test: damaged MCAP logs are read up to the damage or refused, never a traceback.

A small ROS 2 log is written with the real ``mcap`` writer in small, uncompressed,
CRC-free chunks (so damage reaches the parser instead of a checksum); each mutant gets
bit flips, a truncation, a duplicated byte range or an oversized length field. Every
mutant must either be refused with an :class:`~lfdpipe.errors.LfdError` (one line in the
CLI) or be read, and a read that lost messages of the requested topics must say so (a
warning, the truncation) unless the damage renamed a topic itself.
"""

from __future__ import annotations

import builtins
import random
import re
import struct
from collections import Counter
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer

from lfdpipe.errors import LfdError
from lfdpipe.io.mcapstream import McapStream
from lfdpipe.io.ros2write import message_from_dict, typestore_for
from lfdpipe.io.sources import open_source

T0 = 1_767_225_600_000_000_000
TOPICS = {"/teleop/action", "/cmd_vel"}
N = 60


def _log(path: Path, compression: CompressionType = CompressionType.NONE) -> None:
    ts = typestore_for("humble")
    crcs = compression != CompressionType.NONE  # compressed logs as recorders write them
    with path.open("wb") as f:
        w = Writer(f, chunk_size=2048, compression=compression, enable_crcs=crcs)
        w.start(profile="ros2", library="test")
        ch = {}
        for topic, typename in (
            ("/teleop/action", "std_msgs/msg/String"),
            ("/cmd_vel", "geometry_msgs/msg/Twist"),
        ):
            text, _ = ts.generate_msgdef(typename, ros_version=2)
            sid = w.register_schema(typename, "ros2msg", text.encode())
            ch[topic] = (w.register_channel(topic, "cdr", sid), typename)
        for i in range(N):
            for topic, data in (
                ("/teleop/action", {"data": "forward"}),
                ("/cmd_vel", {"linear": {"x": 0.5}}),
            ):
                cid, typename = ch[topic]
                raw = bytes(ts.serialize_cdr(message_from_dict(ts, typename, data), typename))
                w.add_message(cid, T0 + i * 10**8, raw, T0 + i * 10**8)
        w.finish()


def _mutate(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    b = bytearray(data)
    kind = rng.choice(["flip", "length", "truncate", "duplicate"])
    if kind == "flip":
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(8, len(b) - 8)
            b[i] ^= 1 << rng.randrange(8)
    elif kind == "length":
        fmt = rng.choice(["<I", "<Q"])
        big = [2**31 - 1, 2**32 - 1] if fmt == "<I" else [2**40, 2**63 - 1]
        struct.pack_into(fmt, b, rng.randrange(8, len(b) - 16), rng.choice(big))
    elif kind == "truncate":
        b = b[: rng.randrange(8, len(b))]
    else:
        i = rng.randrange(8, len(b) - 100)
        j = i + rng.randrange(10, 100)
        b[j:j] = b[i:j]
    return kind, bytes(b)


#: what a message names when it leaks Python instead of the file: an exception class
_PYTHON = re.compile(
    r"\b(\w+Error|\w+Exception|\w+Exceeded|EndOfFile|InvalidMagic|"
    + "|".join(n for n in dir(builtins) if n[0].isupper() and not n.startswith("None"))
    + r")\b"
)


def _in_file_terms(message: str, k: int, kind: str) -> None:
    leak = _PYTHON.search(message)
    assert leak is None, f"mutant {k} ({kind}) names {leak.group(0)}: {message}"


@pytest.mark.parametrize(
    ("seed", "compression"),
    [(0, CompressionType.NONE), (1, CompressionType.NONE), (2, CompressionType.ZSTD),
     (3, CompressionType.LZ4)],
    ids=["plain-0", "plain-1", "zstd-crc", "lz4-crc"],
)  # fmt: skip
def test_mutants_are_read_to_the_damage_or_refused(
    tmp_path: Path, seed: int, compression: CompressionType
) -> None:
    """Every mutant: read, read with its loss reported, or refused in the file's terms."""
    base = tmp_path / "base.mcap"
    _log(base, compression)
    data = base.read_bytes()
    rng = random.Random(seed)
    outcome: Counter[str] = Counter()
    for k in range(120):
        kind, mutant = _mutate(data, rng)
        path = tmp_path / f"m{k}.mcap"
        path.write_bytes(mutant)
        try:
            src = open_source(path)
            n = sum(1 for _ in src.messages(TOPICS))
        except LfdError as exc:
            _in_file_terms(str(exc), k, kind)
            outcome["refused"] += 1
            continue
        except Exception as exc:  # an internal error: the property fails
            pytest.fail(f"mutant {k} ({kind}): {type(exc).__name__}: {exc}")
        for said in [src.error or "", *src.warnings]:
            _in_file_terms(said, k, kind)
        if n < 2 * N and not src.warnings and not src.truncated:
            stream = McapStream(path)
            for _ in stream.messages():
                pass
            topics = {c.topic for c in stream.channels.values()}
            assert not topics >= TOPICS, f"mutant {k} ({kind}): {n} of {2 * N} read, no word"
            outcome["topic renamed"] += 1
        else:
            outcome["read" if n == 2 * N else "read, loss reported"] += 1
        path.unlink()
    assert sum(outcome.values()) == 120 and outcome["refused"] > 0
