"""A minimal XDF writer (tests): what LabRecorder writes, for streams recorded by inlets.

XDF 1.0 (github.com/sccn/xdf, "Specifications"): the magic "XDF:", then chunks of
[length-byte count][length][uint16 tag][content]. Tags used: 1 FileHeader, 2 StreamHeader,
3 Samples, 4 ClockOffset, 6 StreamFooter. Samples carry an 8-byte timestamp each;
double64 values are little-endian float64, strings are length-prefixed UTF-8.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape


@dataclass
class RecordedStream:
    name: str
    type: str
    channel_format: str  # "double64" or "string"
    nominal_srate: float
    samples: list = field(default_factory=list)
    stamps: list = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    clock_offsets: list[tuple[float, float]] = field(default_factory=list)
    channel_count: int = 1


def _varlen(value: int) -> bytes:
    if value < 256:
        return bytes([1]) + struct.pack("<B", value)
    if value < 2**32:
        return bytes([4]) + struct.pack("<I", value)
    return bytes([8]) + struct.pack("<Q", value)


def _chunk(tag: int, content: bytes) -> bytes:
    return _varlen(len(content) + 2) + struct.pack("<H", tag) + content


def write_xdf(path: Path, streams: list[RecordedStream]) -> Path:
    out = bytearray(b"XDF:")
    out += _chunk(1, b'<?xml version="1.0"?><info><version>1.0</version></info>')
    for sid, stream in enumerate(streams, start=1):
        channels = "".join(
            f"<channel><label>{escape(label)}</label></channel>" for label in stream.labels
        )
        header = (
            f'<?xml version="1.0"?><info><name>{escape(stream.name)}</name>'
            f"<type>{escape(stream.type)}</type><channel_count>{stream.channel_count}"
            f"</channel_count><nominal_srate>{stream.nominal_srate}</nominal_srate>"
            f"<channel_format>{stream.channel_format}</channel_format>"
            f"<created_at>0</created_at><desc><channels>{channels}</channels></desc></info>"
        )
        out += _chunk(2, struct.pack("<I", sid) + header.encode())
    for sid, stream in enumerate(streams, start=1):
        body = bytearray(struct.pack("<I", sid) + _varlen(len(stream.samples)))
        for sample, stamp in zip(stream.samples, stream.stamps, strict=True):
            body += bytes([8]) + struct.pack("<d", stamp)
            if stream.channel_format == "double64":
                body += struct.pack(f"<{stream.channel_count}d", *sample)
            else:
                for value in sample:
                    data = value.encode()
                    body += _varlen(len(data)) + data
        out += _chunk(3, bytes(body))
        for collected, offset in stream.clock_offsets:
            out += _chunk(4, struct.pack("<Idd", sid, collected, offset))
    for sid, stream in enumerate(streams, start=1):
        footer = (
            f'<?xml version="1.0"?><info><first_timestamp>{stream.stamps[0]}</first_timestamp>'
            f"<last_timestamp>{stream.stamps[-1]}</last_timestamp>"
            f"<sample_count>{len(stream.samples)}</sample_count></info>"
        )
        out += _chunk(6, struct.pack("<I", sid) + footer.encode())
    path.write_bytes(bytes(out))
    return path
