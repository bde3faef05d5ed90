"""The MCAP record layout both the writer and the reader rely on, written once.

From the MCAP specification (https://mcap.dev/spec): the magic that starts
and ends a file, the opcode of each record kind, and the little-endian heads
and integers the records are built from. ``logs/mcap_writer.py`` writes with
them; ``logs/mcap_scan.py`` and ``logs/chunks.py`` read with them.
"""

from __future__ import annotations

import struct

import numpy as np

MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

#: Every record starts with its opcode and the byte length of its body.
RECORD_HEAD = struct.Struct("<BQ")
#: A message record's body starts with channel_id, sequence, log_time, publish_time.
MESSAGE_HEAD = struct.Struct("<HIQQ")
#: A chunk record's body starts with message_start_time, message_end_time, uncompressed_size, uncompressed_crc.
CHUNK_HEAD = struct.Struct("<QQQI")
#: A message index record's body: channel_id, byte length of the (log_time, offset) entries that follow.
INDEX_HEAD = struct.Struct("<HI")
#: One message index entry: the message's log time and its offset in the decompressed chunk.
INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])
U16 = struct.Struct("<H")
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")
