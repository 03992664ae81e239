"""Decoding ROS 2 and JSON messages with the schema each file embeds, one channel at a time.

Never a fixed type store: Humble and Jazzy ``sensor_msgs/msg/Range`` differ in layout,
so each channel's ``ros2msg`` schema text is parsed (rosbags' message parser) into a
type store of its own. A channel whose encoding or schema cannot be decoded raises
:class:`~lfdpipe.errors.InputError` for that channel only; the caller skips it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from mcap.records import Channel, Schema
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from lfdpipe.errors import InputError

__all__ = ["decoder_for"]

Decoder = Callable[[bytes], Any]


def _json_decoder(data: bytes) -> Any:
    return json.loads(data)


def decoder_for(schema: Schema | None, channel: Channel, where: str) -> Decoder:
    """Return a function decoding this channel's message bytes.

    Raises
    ------
    InputError
        When the channel's encoding is not ``cdr`` (with a ``ros2msg`` schema) or
        ``json``, or when its schema cannot be parsed.
    """
    enc = channel.message_encoding
    if enc == "json":
        return _json_decoder
    if enc != "cdr":
        raise InputError(
            f"{where}: topic {channel.topic}: unsupported message encoding {enc!r} "
            "(expected cdr or json)"
        )
    if schema is None or schema.encoding != "ros2msg":
        got = "no schema" if schema is None else f"schema encoding {schema.encoding!r}"
        raise InputError(f"{where}: topic {channel.topic}: {got}, expected a ros2msg schema")
    try:
        types = get_types_from_msg(schema.data.decode(), schema.name)
        ts = get_typestore(Stores.EMPTY)
        ts.register(types)
    except Exception as exc:  # rosbags raises several parser errors
        raise InputError(
            f"{where}: topic {channel.topic}: cannot parse schema {schema.name} ({exc})"
        ) from None
    name = schema.name

    def decode(data: bytes) -> Any:
        return ts.deserialize_cdr(data, name)

    return decode
