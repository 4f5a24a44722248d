#!/usr/bin/env python3
"""A viewer of `shoal run --live` that stops reading: the test of a stalled client.

    python3 stalled_client.py HOST PORT

Speaks just enough of the WebSocket protocol (RFC 6455) and of Foxglove's v1 protocol (`foxglove.sdk.v1`, the SDK's name for `foxglove.websocket.v1`) to
connect with a 4 KiB receive buffer, take the server's channel advertisement and subscribe to
every channel. It then prints `subscribed N` and reads nothing more until its standard input
closes: the server's data piles up against a full TCP window. After that it drains what the
connection still holds (until the server closes it, or 30 s) and prints `received M`, the
message-data frames that reached it, then exits 0. Exits 1 if the handshake fails.
"""

import base64
import json
import os
import socket
import struct
import sys


def read_exact(sock, n):
    buf = b""
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise EOFError("connection closed")
        buf += chunk
    return buf


def read_frame(sock):
    """One server frame (unmasked): (opcode, payload)."""
    b0, b1 = read_exact(sock, 2)
    n = b1 & 0x7F
    if n == 126:
        (n,) = struct.unpack("!H", read_exact(sock, 2))
    elif n == 127:
        (n,) = struct.unpack("!Q", read_exact(sock, 8))
    return b0 & 0x0F, read_exact(sock, n)


def send_text(sock, text):
    """One masked client text frame."""
    payload = text.encode()
    mask = os.urandom(4)
    n = len(payload)
    if n < 126:
        header = bytes([0x81, 0x80 | n])
    elif n < 65536:
        header = bytes([0x81, 0x80 | 126]) + struct.pack("!H", n)
    else:
        header = bytes([0x81, 0x80 | 127]) + struct.pack("!Q", n)
    body = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    sock.sendall(header + mask + body)


def main():
    host, port = sys.argv[1], int(sys.argv[2])
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    # Small before connect, so the window the server sees stays small.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.settimeout(60)
    sock.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += read_exact(sock, 1)
    if b" 101 " not in head.split(b"\r\n")[0]:
        print(f"handshake refused: {head!r}", file=sys.stderr)
        return 1
    channels = []
    while not channels:
        opcode, payload = read_frame(sock)
        if opcode == 1:
            msg = json.loads(payload)
            if msg.get("op") == "advertise":
                channels = [c["id"] for c in msg["channels"]]
    subs = [{"id": i, "channelId": c} for i, c in enumerate(channels)]
    send_text(sock, json.dumps({"op": "subscribe", "subscriptions": subs}))
    print(f"subscribed {len(subs)}", flush=True)

    # The stall: nothing is read while the run goes on.
    sys.stdin.read()

    received = 0
    sock.settimeout(30)
    try:
        while True:
            opcode, payload = read_frame(sock)
            if opcode == 2 and payload[:1] == b"\x01":
                received += 1
            elif opcode == 8:
                break
    except (EOFError, OSError):
        pass
    print(f"received {received}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
