"""Keep only some message types of an ArduPilot DataFlash (.bin) log, byte for byte.

    python shrink_dataflash.py IN.BIN OUT.bin

A DataFlash log is a sequence of messages ``0xA3 0x95 <type> <payload>``,
each type's payload length given by an earlier FMT message (type 128). The
messages kept are copied unchanged, in order; every FMT, FMTU, UNIT and MULT
is kept, so the output is a valid log pymavlink's DFReader reads.
"""

import struct
import sys

HEAD = b"\xa3\x95"
FMT_TYPE = 128
FMT = struct.Struct("<BB4s16s64s")  # type, length (header included), name, format, columns
KEEP = {
    "FMT",
    "FMTU",
    "UNIT",
    "MULT",
    "VER",
    "PARM",
    "MODE",
    "MSG",
    "CMD",
    "ATT",
    "ARSP",
    "CTUN",
    "TECS",
    "AETR",
    "RCOU",
    "BARO",
    "GPS",
}


def shrink(data: bytes) -> bytes:
    lengths = {FMT_TYPE: 3 + FMT.size}
    names = {FMT_TYPE: "FMT"}
    out = bytearray()
    i = 0
    while i + 3 <= len(data):
        if data[i : i + 2] != HEAD or data[i + 2] not in lengths:
            raise ValueError(f"no message at byte {i}")
        kind = data[i + 2]
        n = lengths[kind]
        if i + n > len(data):
            break  # the log's incomplete last message
        if kind == FMT_TYPE:
            t, length, name, _, _ = FMT.unpack_from(data, i + 3)
            lengths[t], names[t] = length, name.rstrip(b"\0").decode()
        if names[kind] in KEEP:
            out += data[i : i + n]
        i += n
    return bytes(out)


if __name__ == "__main__":
    with open(sys.argv[1], "rb") as f:
        small = shrink(f.read())
    with open(sys.argv[2], "wb") as f:
        f.write(small)
