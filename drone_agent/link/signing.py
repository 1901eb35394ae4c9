"""MAVLink 2 message signing: the shared key, and how to make one.

With a key, the agent signs everything it sends and refuses PARAM_SET and commands that arrive
unsigned or wrongly signed (counted in SYS_STATUS ``errors_count1``); telemetry requests and
heartbeats are still accepted unsigned, so a ground station without the key can watch but not change
anything.

Key setup: the key is 32 random bytes shared by the drone and its ground station, kept in a file
readable only by its owner, either raw (32 bytes) or as 64 hexadecimal characters::

    python -c "import secrets; print(secrets.token_hex(32))" > signing.key
    chmod 600 signing.key
    searchlight agent --signing-key-file signing.key ...

Give the ground software the same key (MAVProxy: ``signing key`` with the hex text; pymavlink:
``conn.setup_signing(bytes.fromhex(text))``; QGroundControl and MAVSDK take it in their signing
settings). A passphrase is not a key: ArduPilot's habit of SHA-256 over a passphrase is
supported with ``passphrase:`` as the first line of the file.
"""

from __future__ import annotations

import hashlib
import logging
import os
import stat
from pathlib import Path

from drone_agent.errors import StartupError

log = logging.getLogger(__name__)

KEY_BYTES = 32


def parse_key(data: bytes) -> bytes:
    """Raw 32 bytes, 64 hex characters, or ``passphrase:TEXT`` (SHA-256 of TEXT, as MAVProxy does)."""
    if len(data) == KEY_BYTES and not data.strip().isalnum():
        return data
    text = data.decode("utf-8", "replace").strip()
    if text.startswith("passphrase:"):
        return hashlib.sha256(text.removeprefix("passphrase:").encode()).digest()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        if len(data) == KEY_BYTES:
            return data
        raise StartupError(
            f"a signing key is {KEY_BYTES} bytes: raw, or {2 * KEY_BYTES} hex characters "
            f"(got {len(data)} bytes)"
        )
    return key


def load_key(path: Path) -> bytes:
    try:
        data = path.read_bytes()
        mode = path.stat().st_mode
    except OSError as e:
        raise StartupError(f"cannot read signing key {path}: {e.strerror or e}") from e
    if os.name == "posix" and mode & (stat.S_IRGRP | stat.S_IROTH):
        log.warning("signing key %s is readable by other users; chmod 600 it", path)
    return parse_key(data)
