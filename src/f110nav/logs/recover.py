"""Recover an MCAP file that was never closed (a SIGKILLed or crashed recorder, a full disk).

Such a file has its header, schemas, channels and messages up to the last flush, but no summary
and no closing magic, so rosbags, mcap's default reader and f110nav refuse it. Recovery walks
the records from the start, keeps every one that is whole (its declared length is on disk and
it parses within it; chunks also pass their CRC) and stops at the first that is not, then
writes them to a new, properly closed file. Pure I/O on bytes: no ROS, no decoding of messages.
"""

from __future__ import annotations

import struct
from collections import Counter
from contextlib import ExitStack
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import IO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


class RecoveryError(ValueError):
    """Not an MCAP file, or nothing in it can be recovered; the message says which."""


@dataclass
class Recovery:
    """What was found: how many messages per topic, and where (and why) reading stopped."""

    messages: Counter[str] = field(default_factory=Counter)
    complete: bool = False  # the data section ended properly: the file was closed
    valid_bytes: int = 0  # bytes up to the end of the last whole record
    total_bytes: int = 0
    stopped: str = ""  # why reading stopped early ("" when complete)

    @property
    def message_count(self) -> int:
        return sum(self.messages.values())

    def describe(self, path: Path | str) -> str:
        if self.complete:
            return f"{path} is complete ({self.message_count} messages)"
        return (
            f"{path} was not closed (a killed recording?): recovered {self.message_count} messages, "
            f"{self.valid_bytes} of {self.total_bytes} bytes; {self.stopped}"
        )


def ends_with_magic(path: Path) -> bool:
    """Does the file end the way a closed MCAP file does?"""
    size = path.stat().st_size
    if size < 2 * len(MAGIC):
        return False
    with path.open("rb") as f:
        f.seek(size - len(MAGIC))
        return f.read(len(MAGIC)) == MAGIC


def recover(source: Path | str, target: Path | str | IO[bytes]) -> Recovery:
    """Copy every whole record of `source` into a closed MCAP file `target`."""
    data = Path(source).read_bytes()
    if not data.startswith(MAGIC):
        raise RecoveryError(f"{source}: not an MCAP file (it does not start with the MCAP magic)")
    report = Recovery(total_bytes=len(data))
    records = list(_whole_records(data, report))
    header = next((r for r in records if isinstance(r, Header)), None)
    if header is None:
        raise RecoveryError(f"{source}: not even the MCAP header is whole ({len(data)} bytes)")
    with ExitStack() as stack:
        out = stack.enter_context(Path(target).open("wb")) if isinstance(target, str | Path) else target
        writer = Writer(out, use_chunking=False, compression=CompressionType.NONE)
        writer.start(profile=header.profile, library=header.library)
        _copy(records, writer, report)
        writer.finish()  # type: ignore[no-untyped-call]
    return report


def _copy(records: list[McapRecord], writer: Writer, report: Recovery) -> None:
    """Schemas, channels, messages, metadata and attachments, ids renumbered as the writer does."""
    schemas: dict[int, int] = {0: 0}
    channels: dict[int, tuple[int, str]] = {}
    for record in records:
        if isinstance(record, Schema):
            schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.schema_id in schemas:
            new = writer.register_channel(
                record.topic, record.message_encoding, schemas[record.schema_id], dict(record.metadata)
            )
            channels[record.id] = (new, record.topic)
        elif isinstance(record, Message) and record.channel_id in channels:
            channel, topic = channels[record.channel_id]
            writer.add_message(channel, record.log_time, record.data, record.publish_time, record.sequence)
            report.messages[topic] += 1
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)


class _Strict(ReadDataStream):
    """A record body that must hold every byte its fields claim (mcap's stream returns short reads)."""

    def read(self, length: int) -> bytes:
        chunk = super().read(length) if length else b""
        if len(chunk) != length:
            raise EndOfFile()
        return chunk


def _whole_records(data: bytes, report: Recovery) -> list[McapRecord]:
    """The records of the data section that are whole, in file order (chunks opened)."""
    readers = {
        Opcode.HEADER: Header.read,
        Opcode.SCHEMA: Schema.read,
        Opcode.CHANNEL: Channel.read,
        Opcode.METADATA: Metadata.read,
        Opcode.ATTACHMENT: Attachment.read,
        Opcode.CHUNK: Chunk.read,
    }
    out: list[McapRecord] = []
    pos = len(MAGIC)
    while True:
        report.valid_bytes = pos
        if pos + _RECORD_HEAD.size > len(data):
            report.stopped = (
                "the file ends inside a record's head" if pos < len(data) else "the file ends after a record"
            )
            return out
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body = data[pos + _RECORD_HEAD.size : pos + _RECORD_HEAD.size + length]
        name = Opcode(opcode).name if opcode in Opcode._value2member_map_ else f"0x{opcode:02x}"
        if len(body) != length:
            report.stopped = f"the last record ({name}, {length} bytes) is cut off after {len(body)} bytes"
            return out
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            report.complete = True
            return out
        try:
            if opcode == Opcode.MESSAGE:
                if length < _MESSAGE_HEAD.size:
                    raise EndOfFile()
                channel, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body)
                data_bytes = body[_MESSAGE_HEAD.size :]
                out.append(Message(channel, log_time, data_bytes, publish_time, sequence))
            elif opcode in readers:
                record = readers[opcode](_Strict(BytesIO(body)))
                out.extend(breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record])
        except Exception as error:  # a record whole in length but damaged inside: stop before it
            report.stopped = f"record {name} at byte {pos} is damaged ({type(error).__name__})"
            return out
        pos += _RECORD_HEAD.size + length
