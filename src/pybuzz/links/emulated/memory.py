"""The Crazyflie memory subsystem (CRTP port 4) as cflib's ``cf.mem`` sees it.

Three channels, as cflib's memory handler speaks them:

* info (channel 0): ``[1]`` asks for the number of memories (reply ``[1, n]``),
  ``[2, id]`` for one memory's details (reply ``[2, id, type, size:u32,
  address:8 bytes]``);
* read (channel 1): ``[id, addr:u32, length:u8]``, reply ``[id, addr:u32,
  status, data...]``;
* write (channel 2): ``[id, addr:u32, data...]``, reply ``[id, addr:u32, status]``.

Status 0 is success; a read or write outside a memory, or a write to a
read-only one, answers ``EIO`` and no data.  The emulated Crazyflie has the
memories a Crazyflie 2.x without expansion decks reports: the I2C
configuration EEPROM, the high-level commander's trajectory memory and the
deck-memory information block (listing no deck memories); each fitted deck
adds its 1-wire memory (:class:`OneWireMemory`), which cflib reads at connect.
"""
from __future__ import annotations

import errno
import struct
import zlib
from typing import List, Optional, Sequence

__all__ = [
    "Memory", "RamMemory", "ConfigEeprom", "DeckMemoryInfo", "OneWireMemory", "MemorySubsystem",
    "TYPE_I2C", "TYPE_TRAJ", "TYPE_DECK_MEMORY", "TRAJECTORY_MEMORY_SIZE",
    "default_memories",
]

#: memory type codes (cflib ``MemoryElement.TYPE_*``)
TYPE_I2C = 0x00
TYPE_1W = 0x01
TYPE_TRAJ = 0x12
TYPE_DECK_MEMORY = 0x19

#: bytes of trajectory memory (the firmware's high-level commander allots 4 KiB)
TRAJECTORY_MEMORY_SIZE = 4096
EEPROM_SIZE = 8192

CH_INFO, CH_READ, CH_WRITE = 0, 1, 2
CMD_INFO_VER, CMD_INFO_NBR, CMD_INFO_DETAILS = 0, 1, 2
#: most data bytes in one read reply (30 - id - address - status)
MAX_READ = 24


class Memory:
    """One memory: a type code, a size and byte-addressed read/write."""

    mem_type: int = 0
    writable: bool = False

    def __init__(self, size: int) -> None:
        self.size = size
        self.writes = 0

    def read(self, addr: int, length: int) -> Optional[bytes]:
        """``length`` bytes at ``addr``, or ``None`` if the range is outside."""
        if addr < 0 or length < 0 or addr + length > self.size:
            return None
        return self._read(addr, length)

    def _read(self, addr: int, length: int) -> bytes:
        return bytes(length)

    def write(self, addr: int, data: bytes) -> int:
        """Store ``data`` at ``addr``; return 0 or an errno value."""
        if not self.writable or addr < 0 or addr + len(data) > self.size:
            return errno.EIO
        self._write(addr, data)
        self.writes += 1
        return 0

    def _write(self, addr: int, data: bytes) -> None:
        raise NotImplementedError


class RamMemory(Memory):
    """Plain read/write bytes (the trajectory memory), zero at start."""

    writable = True

    def __init__(self, size: int, mem_type: int) -> None:
        super().__init__(size)
        self.mem_type = mem_type
        self.data = bytearray(size)

    def _read(self, addr: int, length: int) -> bytes:
        return bytes(self.data[addr:addr + length])

    def _write(self, addr: int, data: bytes) -> None:
        self.data[addr:addr + len(data)] = data


class ConfigEeprom(RamMemory):
    """The configuration EEPROM: magic ``0xBC``, version 1 radio settings, checksum.

    Layout (what cflib's I2C element parses): ``b"0xBC"``, version (u8), radio
    channel (u8), radio speed (u8), pitch trim (f32), roll trim (f32), radio
    address (u8 high byte + u32 low word), then a byte sum modulo 256.
    """

    def __init__(self, channel: int = 80, speed: int = 2,
                 address: int = 0xE7E7E7E7E7) -> None:
        super().__init__(EEPROM_SIZE, TYPE_I2C)
        image = b"0xBC" + struct.pack("<BBBffBI", 1, channel, speed, 0.0, 0.0,
                                      address >> 32, address & 0xFFFFFFFF)
        image += bytes([sum(image) % 256])
        self.data[:len(image)] = image


class DeckMemoryInfo(Memory):
    """The deck-memory block: version 3 info section with no valid deck entries."""

    VERSION = 3
    SIZE = 0x1000 + 8 * 0x20       # info section, then 8 command sections

    def __init__(self) -> None:
        super().__init__(self.SIZE)
        self.mem_type = TYPE_DECK_MEMORY

    def _read(self, addr: int, length: int) -> bytes:
        out = bytearray(length)
        if addr == 0 and length:
            out[0] = self.VERSION
        return bytes(out)


class OneWireMemory(RamMemory):
    """A deck's 1-wire EEPROM: header and board-name elements, each with a CRC.

    Header: ``0xEB``, used pins (u32), vendor id, product id, then the low
    byte of the CRC-32 of those 7 bytes.  Elements block: version 0, length,
    (id, length, text) records (1 board name, 2 board revision), CRC byte.
    """

    SIZE = 112

    def __init__(self, pid: int, name: str, revision: str = "A", vid: int = 0xBC,
                 pins: int = 0) -> None:
        super().__init__(self.SIZE, TYPE_1W)
        self.writable = False
        head = struct.pack("<BIBB", 0xEB, pins, vid, pid)
        head += bytes([zlib.crc32(head) & 0xFF])
        elems = b""
        for eid, text in ((1, name), (2, revision)):
            raw = text.encode("latin-1")
            elems += bytes([eid, len(raw)]) + raw
        block = bytes([0, len(elems)]) + elems
        block += bytes([zlib.crc32(block) & 0xFF])
        image = head + block
        self.data[:len(image)] = image


def default_memories(one_wire: Sequence[OneWireMemory] = ()) -> List[Memory]:
    """The memories of a Crazyflie 2.x (plus the decks' 1-wire ones), in id order."""
    return [ConfigEeprom(), *one_wire, RamMemory(TRAJECTORY_MEMORY_SIZE, TYPE_TRAJ),
            DeckMemoryInfo()]


class MemorySubsystem:
    """Answers port-4 packets for a list of memories (id = list index)."""

    def __init__(self, memories: Sequence[Memory]) -> None:
        self.memories = list(memories)

    def of_type(self, mem_type: int) -> List[Memory]:
        return [m for m in self.memories if m.mem_type == mem_type]

    def handle(self, ch: int, data: bytes) -> Optional[bytes]:
        """The reply payload (same channel) for one request, or ``None``."""
        if not data:
            return None
        if ch == CH_INFO:
            cmd = data[0]
            if cmd == CMD_INFO_NBR:
                return bytes([CMD_INFO_NBR, len(self.memories)])
            if cmd == CMD_INFO_DETAILS and len(data) >= 2:
                i = data[1]
                if i >= len(self.memories):
                    return None
                m = self.memories[i]
                return struct.pack("<BBBI", CMD_INFO_DETAILS, i, m.mem_type, m.size) + bytes(8)
            if cmd == CMD_INFO_VER:
                return bytes([CMD_INFO_VER, 1])
            return None
        if ch == CH_READ and len(data) >= 6:
            i, addr, length = struct.unpack("<BIB", data[:6])
            head = data[:5]
            if i >= len(self.memories) or length > MAX_READ:
                return head + bytes([errno.EIO])
            chunk = self.memories[i].read(addr, length)
            if chunk is None:
                return head + bytes([errno.EIO])
            return head + b"\0" + chunk
        if ch == CH_WRITE and len(data) >= 5:
            i, addr = struct.unpack("<BI", data[:5])
            if i >= len(self.memories):
                return data[:5] + bytes([errno.EIO])
            return data[:5] + bytes([self.memories[i].write(addr, bytes(data[5:]))])
        return None
