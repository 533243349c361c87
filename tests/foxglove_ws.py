"""Test helper: a minimal Foxglove WebSocket protocol client on a plain socket (RFC 6455).

It connects with the ``foxglove.sdk.v1`` subprotocol, collects the advertised channels,
subscribes to all of them and records every binary ``messageData`` frame
(opcode 0x01, subscription id u32, log time u64, payload; all little-endian).
"""
from __future__ import annotations

import base64
import json
import os
import socket
import struct
import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field


@dataclass
class Received:
    """What the client has seen: channels by id and payloads per topic as ``(log_time, bytes)``."""

    channels: dict[int, dict] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=lambda: defaultdict(list))
    server_info: dict | None = None


class FoxgloveClient:
    """Connect to ``ws://host:port``, subscribe to every channel, record messages in a thread."""

    def __init__(self, host: str, port: int, timeout_s: float = 10.0):
        self.sock = socket.create_connection((host, port), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("the server closed the connection during the handshake")
            head += chunk
        head, self._buffer = head.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"handshake refused: {head.decode(errors='replace')}")
        self.received = Received()
        self._subscribed: set[int] = set()
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _read(self, n: int) -> bytes:
        while len(self._buffer) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            self._buffer += chunk
        out, self._buffer = self._buffer[:n], self._buffer[n:]
        return out

    def _frame_part(self) -> tuple[bool, int, bytes]:
        """One frame as sent: ``(fin, opcode, payload)`` (server frames are not masked)."""
        b0, b1 = self._read(2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", self._read(2))[0]
        elif n == 127:
            n = struct.unpack(">Q", self._read(8))[0]
        return bool(b0 & 0x80), b0 & 0x0F, self._read(n)

    def _frame(self) -> tuple[int, bytes]:
        fin, opcode, payload = self._frame_part()
        while not fin:   # continuation frames
            fin, _, more = self._frame_part()
            payload += more
        return opcode, payload

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 65536:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        with self._lock:
            self.sock.sendall(head + mask + masked)

    def _run(self) -> None:
        try:
            while not self._closed.is_set():
                opcode, payload = self._frame()
                if opcode == 0x1:
                    self._on_text(json.loads(payload))
                elif opcode == 0x2 and payload[:1] == b"\x01":
                    sub, log_time = struct.unpack("<IQ", payload[1:13])
                    topic = self.received.channels[sub]["topic"]
                    self.received.messages[topic].append((log_time, payload[13:]))
                elif opcode == 0x9:
                    self._send(0xA, payload)
                elif opcode == 0x8:
                    return
        except (ConnectionError, OSError):
            return

    def _on_text(self, msg: dict) -> None:
        if msg.get("op") == "serverInfo":
            self.received.server_info = msg
        elif msg.get("op") == "advertise":
            subs = []
            for channel in msg["channels"]:
                self.received.channels[channel["id"]] = channel   # subscription id = channel id
                if channel["id"] not in self._subscribed:
                    self._subscribed.add(channel["id"])
                    subs.append({"id": channel["id"], "channelId": channel["id"]})
            if subs:
                self._send(0x1, json.dumps({"op": "subscribe", "subscriptions": subs}).encode())

    def wait_for_channels(self, topics: set[str], timeout_s: float = 5.0) -> None:
        """Block until every topic in ``topics`` is advertised and subscribed."""
        end = time.monotonic() + timeout_s
        while {c["topic"] for c in self.received.channels.values()} < topics:
            if time.monotonic() > end:
                raise TimeoutError(f"not advertised: {topics - {c['topic'] for c in self.received.channels.values()}}")
            time.sleep(0.01)
        time.sleep(0.2)   # the server handles the subscription

    def close(self) -> None:
        self._closed.set()
        try:
            self._send(0x8, b"")
        except OSError:
            pass
        self.sock.close()
        self._thread.join(timeout=2.0)
