"""MAVLink over UDP, TCP or a serial port: one :class:`MavlinkLink` per peer, with its own I/O thread.

Connection strings (as in MAVProxy and pymavlink):

=================================  =========================================================================
``udpin:HOST:PORT`` (``udp:``)      listen on HOST:PORT; the peer is the first sender of a valid MAVLink packet
                                    from the expected system (PX4 SITL sends to 14540+k: listen there)
``udpout:HOST:PORT``                send to HOST:PORT (and receive the replies on the same socket)
``tcp:HOST:PORT``                   connect to a TCP server
``tcpin:HOST:PORT``                 accept one TCP client
``serial:DEVICE[:BAUD]``            a serial port (needs pyserial), 57600 baud by default
=================================  =========================================================================

The I/O thread waits on the socket with ``select`` (never busy), parses what arrives with pymavlink's
robust parser and hands each batch of messages to ``on_messages`` (which, in the fleet adapter, passes them
to the event loop with ``call_soon_threadsafe``). Sending from any thread only encodes the message and
queues the bytes; the I/O thread writes them. Nothing here blocks the caller.

What the link drops, and counts in :class:`LinkStats`, before anyone sees it: bytes that are not MAVLink or
fail their checksum (``malformed``), messages of an id neither pymavlink nor :mod:`fleet.mavlink.events` knows
(``unknown``), packets from another address
than the peer's or another system than the expected one (``foreign``), and packets whose sequence number
repeats (``duplicate``). A packet that runs backwards (``out_of_order``: it comes late, as a radio reorders)
is counted and handed on. Gaps in the sequence are counted as ``lost`` (the packets after a gap are kept,
and one of the gap that comes late is taken off the count); a message of an unknown id from the peer still
takes its place in the count, so the dialects we do not speak are not counted as lost.
"""

from __future__ import annotations

import contextlib
import fnmatch
import logging
import os
import queue
import select
import socket
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import common as mavlink

from fleet.mavlink.events import decode_packet

log = logging.getLogger(__name__)

Scheme = Literal["udpin", "udpout", "tcp", "tcpin", "serial"]
Message = Any
"""A decoded pymavlink message (``MAVLink_message`` subclass)."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    scheme: Scheme
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600

    @classmethod
    def parse(cls, url: str) -> Endpoint:
        """Parse ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT`` or
        ``serial:DEVICE[:BAUD]``; raises ``ValueError`` naming the bad part."""
        if not isinstance(url, str) or ":" not in url:
            raise ValueError(f"connection string must look like udpin:HOST:PORT or serial:DEVICE:BAUD, got {url!r}")
        scheme, rest = url.split(":", 1)
        scheme = {"udp": "udpin"}.get(scheme.lower(), scheme.lower())
        if scheme == "serial":
            device, _, baud = rest.rpartition(":") if rest.rpartition(":")[2].isdigit() else (rest, "", "")
            if not device:
                raise ValueError(f"serial connection needs a device, e.g. serial:/dev/ttyACM0:57600, got {url!r}")
            return cls("serial", device=device, baud=int(baud) if baud else 57600)
        schemes: dict[str, Scheme] = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin"}
        if scheme not in schemes:
            raise ValueError(
                f"unknown connection scheme {scheme!r} in {url!r}; use udpin, udpout, tcp, tcpin or serial"
            )
        host, _, port = rest.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"connection string {url!r} needs HOST:PORT with a port in 1..65535")
        return cls(schemes[scheme], host=host, port=int(port))

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.scheme}:{self.host}:{self.port}"


def connection_allowed(url: str, patterns: tuple[str, ...] | list[str]) -> bool:
    """Whether the connection string ``url`` matches one of ``patterns`` (``fnmatch``, e.g. ``udpin:10.0.0.*:*``
    or ``serial:/dev/ttyACM*:*``), compared in its normal form (``udp:`` is ``udpin:``, a serial baud written)."""
    normal = str(Endpoint.parse(url))
    return any(fnmatch.fnmatchcase(normal, pattern) for pattern in patterns)


@dataclass
class LinkStats:
    """What one link received, sent and dropped (counts since it opened)."""

    received: int = 0
    """Valid messages handed on."""
    sent: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    malformed: int = 0
    unknown: int = 0
    foreign: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    """Packets that came late (behind the newest): handed on, not dropped."""
    lost: int = 0
    """Packets the sequence numbers say never came."""
    ignored: dict[str, int] = field(default_factory=dict)
    """Counted by the link's user: valid messages it could not use (unexpected, stale, wrong mission seq...)."""

    def ignore(self, reason: str) -> None:
        self.ignored[reason] = self.ignored.get(reason, 0) + 1

    @property
    def dropped(self) -> int:
        """Everything dropped, by the link and by its user."""
        return self.malformed + self.unknown + self.foreign + self.duplicate + sum(self.ignored.values())

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "dropped": self.dropped}


class _Transport(ABC):
    """A socket or port: ``fileno``, ``read`` (datagrams or stream chunks with their source), ``write``."""

    datagrams = True

    @abstractmethod
    def fileno(self) -> int: ...

    @abstractmethod
    def read(self) -> list[tuple[bytes, Any]]: ...

    @abstractmethod
    def write(self, data: bytes) -> bool:
        """Write ``data``; ``False`` when there is nobody to write to yet."""

    def adopt_peer(self, address: Any) -> None:  # noqa: B027 (a no-op for every transport but listening UDP)
        """Remember ``address`` as the peer (UDP listening sockets only)."""

    def peer(self) -> Any:
        return None

    @abstractmethod
    def close(self) -> None: ...


class _Udp(_Transport):
    def __init__(self, endpoint: Endpoint) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.listening = endpoint.scheme == "udpin"
        self._peer: tuple[str, int] | None = None
        if self.listening:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((endpoint.host, endpoint.port))
        else:
            self._peer = (socket.gethostbyname(endpoint.host), endpoint.port)
            self.sock.bind(("127.0.0.1" if endpoint.host.startswith("127.") else "0.0.0.0", 0))

    def fileno(self) -> int:
        return self.sock.fileno()

    def read(self) -> list[tuple[bytes, Any]]:
        out: list[tuple[bytes, Any]] = []
        while True:
            try:
                data, address = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send: nobody listens yet
                continue
            out.append((data, address))

    def write(self, data: bytes) -> bool:
        if self._peer is None:
            return False
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError, InterruptedError):
            self.sock.sendto(data, self._peer)
        return True

    def adopt_peer(self, address: Any) -> None:
        if self.listening and self._peer is None:
            self._peer = address

    def peer(self) -> Any:
        return self._peer

    def close(self) -> None:
        self.sock.close()


class _Tcp(_Transport):
    datagrams = False

    def __init__(self, endpoint: Endpoint, connect_timeout_s: float) -> None:
        self._server: socket.socket | None = None
        self.sock: socket.socket | None = None
        if endpoint.scheme == "tcpin":
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind((endpoint.host, endpoint.port))
            self._server.listen(1)
            self._server.setblocking(False)
        else:
            self.sock = socket.create_connection((endpoint.host, endpoint.port), timeout=connect_timeout_s)
            self.sock.setblocking(False)
            self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def fileno(self) -> int:
        sock = self.sock if self.sock is not None else self._server
        assert sock is not None
        return sock.fileno()

    def read(self) -> list[tuple[bytes, Any]]:
        if self.sock is None:
            assert self._server is not None
            with contextlib.suppress(BlockingIOError):
                self.sock, _ = self._server.accept()
                self.sock.setblocking(False)
            return []
        chunks: list[tuple[bytes, Any]] = []
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return chunks
            if not data:  # the peer closed: wait for another client (tcpin) or stay silent (tcp)
                self.sock.close()
                self.sock = None
                return chunks
            chunks.append((data, None))

    def write(self, data: bytes) -> bool:
        if self.sock is None:
            return False
        with contextlib.suppress(BlockingIOError, BrokenPipeError, ConnectionResetError):
            self.sock.sendall(data)
        return True

    def close(self) -> None:
        for sock in (self.sock, self._server):
            if sock is not None:
                sock.close()


class _Serial(_Transport):
    datagrams = False

    def __init__(self, endpoint: Endpoint) -> None:
        try:
            import serial  # pyserial
        except ImportError:
            raise ValueError("serial connections need the pyserial package (pip install pyserial)") from None
        self.port = serial.Serial(endpoint.device, endpoint.baud, timeout=0, write_timeout=0.5)

    def fileno(self) -> int:
        return int(self.port.fileno())

    def read(self) -> list[tuple[bytes, Any]]:
        waiting = self.port.in_waiting
        return [(bytes(self.port.read(waiting)), None)] if waiting else []

    def write(self, data: bytes) -> bool:
        self.port.write(data)
        return True

    def close(self) -> None:
        self.port.close()


def open_transport(endpoint: Endpoint, *, connect_timeout_s: float = 5.0) -> _Transport:
    """Open the socket or port of ``endpoint`` (may block up to ``connect_timeout_s`` for ``tcp``)."""
    if endpoint.scheme in ("udpin", "udpout"):
        return _Udp(endpoint)
    if endpoint.scheme in ("tcp", "tcpin"):
        return _Tcp(endpoint, connect_timeout_s)
    return _Serial(endpoint)


class _SequenceCheck:
    """MAVLink packet sequence numbers per sending component: repeats are dropped, gaps counted as lost, and a
    packet that comes late (a radio or a mesh reorders) is handed on and taken off the lost count, since it
    came after all. Dropping it would lose what only it carries: the acknowledgement a command waits for
    (a position or attitude a late packet carries is judged by its own timestamp downstream)."""

    RESYNC_AFTER = 3
    """Consecutive packets far behind (more than :data:`REORDER_DEPTH`) after which the sender is taken to
    have restarted (its counter reset)."""
    REORDER_DEPTH = 32
    """How far behind the newest a packet that a link reordered may come: never a restart."""
    RESYNC_SILENCE_S = 0.5
    """After this long without a packet from its sender, a packet that runs backwards, or that numbers one of
    the first 16 of a count, starts a new count: the sender restarted or reconnected (a late packet is late by
    milliseconds, and every sender heartbeats). Packets lost in such a silence are then not counted."""
    WINDOW = 128
    """Sequence numbers remembered behind the newest: half the 8-bit count, beyond which 'behind' is 'ahead'."""

    def __init__(self) -> None:
        self._last: dict[tuple[int, int], int] = {}
        self._seen: dict[tuple[int, int], int] = {}
        """Bit ``d`` set: packet ``last - d`` arrived (bit 0 is ``last`` itself)."""
        self._counted: dict[tuple[int, int], int] = {}
        """How many numbers behind ``last`` belong to this count (a gap in them was counted as lost)."""
        self._late: dict[tuple[int, int], int] = {}
        self._heard: dict[tuple[int, int], float] = {}

    def heard(self, key: tuple[int, int], now_s: float) -> bool:
        """Note a packet of ``key`` at monotonic ``now_s``; whether its sender had been silent before it."""
        silent = now_s - self._heard.get(key, now_s) >= self.RESYNC_SILENCE_S
        self._heard[key] = now_s
        return silent

    def verdict(self, key: tuple[int, int], seq: int, silent: bool = False) -> tuple[str, int]:
        """``("ok", lost)`` for a packet ahead (``lost``: the numbers it skipped), ``("late", -1 or 0)`` for one
        behind that had not come (-1: it had been counted lost), ``("duplicate", 0)`` for one that had; ``silent``:
        its sender had been silent (:meth:`heard`)."""
        last = self._last.get(key)
        if last is None or (silent and seq < 16):
            return self._start(key, seq)
        step = (seq - last) & 0xFF
        if step == 0 and not silent:
            return "duplicate", 0
        if step < self.WINDOW or silent:
            self._late[key] = 0
            self._last[key] = seq
            self._seen[key] = ((self._seen[key] << step) | 1) & ((1 << self.WINDOW) - 1)
            self._counted[key] = min(self.WINDOW - 1, self._counted[key] + step)
            return "ok", step - 1 if step < self.WINDOW else 0
        behind = 256 - step
        if self._seen[key] >> behind & 1:
            return "duplicate", 0
        far = behind > self.REORDER_DEPTH
        self._late[key] = self._late.get(key, 0) + 1 if far else 0
        if self._late[key] >= self.RESYNC_AFTER:  # only packets far behind, one after another: a new count
            return self._start(key, seq)
        self._seen[key] |= 1 << behind
        return "late", -1 if behind <= self._counted[key] else 0

    def _start(self, key: tuple[int, int], seq: int) -> tuple[str, int]:
        self._last[key], self._seen[key], self._counted[key], self._late[key] = seq, 1, 0, 0
        return "ok", 0


class MavlinkLink:
    """One MAVLink peer over one connection, with its own I/O thread (see the module docstring).

    ``expected_system``: only packets from this system id are handed on (``None``: any). ``on_messages`` is
    called on the I/O thread with each batch of accepted messages.
    """

    def __init__(
        self,
        url: str,
        *,
        source_system: int,
        source_component: int,
        on_messages: Callable[[list[Message]], None],
        expected_system: int | None = None,
        name: str = "mavlink",
        connect_timeout_s: float = 5.0,
    ) -> None:
        self.endpoint = Endpoint.parse(url)
        self.name = name
        self.expected_system = expected_system
        self.stats = LinkStats()
        self._on_messages = on_messages
        self._connect_timeout_s = connect_timeout_s
        self._encoder = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._encoders: dict[tuple[int, int], Any] = {}
        self._encode_lock = threading.Lock()
        self._outbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._transport: _Transport | None = None
        self._sequence = _SequenceCheck()
        self.last_received_wall: float | None = None

    # --- life ----------------------------------------------------------------------------------------------
    def open(self) -> None:
        """Open the connection and start the I/O thread (may block for a TCP connect: call off the loop)."""
        if self._thread is not None:
            return
        self._transport = open_transport(self.endpoint, connect_timeout_s=self._connect_timeout_s)
        self._thread = threading.Thread(target=self._run, name=f"harp-mavlink-{self.name}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the I/O thread and close the connection (waits at most a second for the thread)."""
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        for fd in (self._wake_r, self._wake_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._wake_r = self._wake_w = -1

    @property
    def is_open(self) -> bool:
        return self._thread is not None

    # --- sending (any thread) ------------------------------------------------------------------------------
    def send(self, message: Message, *, source: tuple[int, int] | None = None) -> None:
        """Encode ``message`` with this link's system/component ids (or ``source``, for a link that carries
        several systems, like a ground-station link) and queue it for the I/O thread."""
        with self._encode_lock:  # queued under the lock too: two senders' packets leave in sequence order
            encoder = self._encoder if source is None else self._encoder_for(source)
            data = bytes(message.pack(encoder))
            encoder.seq = (encoder.seq + 1) % 256
            self.send_raw(data)

    def send_with_seq(self, build: Callable[[int], bytes]) -> None:
        """Queue the bytes ``build(seq)`` makes with this link's next packet sequence number, in their place
        in the sequence (for packets pymavlink cannot encode, such as PX4's EVENT in the tests)."""
        with self._encode_lock:
            data = build(self._encoder.seq)
            self._encoder.seq = (self._encoder.seq + 1) % 256
            self.send_raw(data)

    def _encoder_for(self, source: tuple[int, int]) -> Any:
        encoder = self._encoders.get(source)
        if encoder is None:
            encoder = self._encoders[source] = mavlink.MAVLink(None, srcSystem=source[0], srcComponent=source[1])
        return encoder

    def send_raw(self, data: bytes) -> None:
        """Queue raw bytes as they are (tests use it to put garbage on a link)."""
        if self._stop.is_set():
            return
        self._outbox.put(data)
        self._wake()

    @property
    def encoder(self) -> Any:
        """A pymavlink ``MAVLink`` object for building messages (``link.encoder.heartbeat_encode(...)``)."""
        return self._encoder

    def _wake(self) -> None:
        with contextlib.suppress(OSError, BlockingIOError):
            os.write(self._wake_w, b"x")

    # --- the I/O thread ------------------------------------------------------------------------------------
    def _run(self) -> None:
        transport = self._transport
        assert transport is not None
        try:
            while not self._stop.is_set():
                readable, _, _ = select.select([transport.fileno(), self._wake_r], [], [], 0.2)
                if self._wake_r in readable:
                    with contextlib.suppress(BlockingIOError):
                        os.read(self._wake_r, 4096)
                if transport.fileno() in readable:
                    self._receive(transport)
                self._flush(transport)
        except (OSError, ValueError) as exc:
            if not self._stop.is_set():
                log.warning("MAVLink link %s (%s) stopped: %s", self.name, self.endpoint, exc)

    def _flush(self, transport: _Transport) -> None:
        while True:
            try:
                data = self._outbox.get_nowait()
            except queue.Empty:
                return
            if transport.write(data):
                self.stats.sent += 1
                self.stats.bytes_out += len(data)

    def _receive(self, transport: _Transport) -> None:
        accepted: list[Message] = []
        for data, address in transport.read():
            self.stats.bytes_in += len(data)
            peer = transport.peer()
            from_peer = peer is None or address is None or address == peer
            for msg in self._parse(data, datagram=transport.datagrams):
                if self._accept(msg, from_peer):
                    if peer is None and address is not None:
                        transport.adopt_peer(address)
                        peer, from_peer = transport.peer(), True
                    accepted.append(msg)
        if accepted:
            self.last_received_wall = time.monotonic()
            self.stats.received += len(accepted)
            self._on_messages(accepted)

    def _parse(self, data: bytes, *, datagram: bool) -> list[Message]:
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:  # the robust parser should not raise; a bug there must not end the link
            self.stats.malformed += 1
            messages = []
        messages = [_known(m) for m in messages]
        if datagram and self._parser.buf_len() > 0:  # a datagram ends its packets: a partial one is garbage
            self.stats.malformed += 1
            self._parser.buf = bytearray()
            self._parser.buf_index = 0
            self._parser.expected_length = mavlink.HEADER_LEN_V1 + 2
        return messages

    def _accept(self, msg: Message, from_peer: bool) -> bool:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats.malformed += 1
            return False
        if kind.startswith("UNKNOWN_"):
            self.stats.unknown += 1
            header = _raw_header(bytes(msg.data))  # pymavlink does not decode an unknown message's header
            if from_peer and header is not None and self.expected_system in (None, header[1]):
                # a message of a dialect we do not speak still holds its place in the sender's count
                sender = (header[1], header[2])
                self.stats.lost += self._sequence.verdict(
                    sender, header[0], self._sequence.heard(sender, time.monotonic())
                )[1]
            return False
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        peer = from_peer and (self.expected_system is None or key[0] == self.expected_system)
        if not peer:
            self.stats.foreign += 1
            return False
        verdict, lost = self._sequence.verdict(key, msg.get_seq(), self._sequence.heard(key, time.monotonic()))
        if verdict == "duplicate":
            self.stats.duplicate += 1
            return False
        if verdict == "late":
            self.stats.out_of_order += 1  # handed on: see _SequenceCheck
        self.stats.lost += lost
        return True


def _known(msg: Message) -> Message:
    """A message pymavlink's dialect lacks but :mod:`fleet.mavlink.events` decodes (PX4's EVENT...), decoded."""
    if msg.get_type().startswith("UNKNOWN_"):
        return decode_packet(bytes(msg.data)) or msg
    return msg


def _raw_header(packet: bytes) -> tuple[int, int, int] | None:
    """``(seq, system, component)`` from a raw MAVLink 2 (0xFD) or 1 (0xFE) packet's header."""
    if len(packet) >= 7 and packet[0] == 0xFD:
        return packet[4], packet[5], packet[6]
    if len(packet) >= 5 and packet[0] == 0xFE:
        return packet[2], packet[3], packet[4]
    return None
