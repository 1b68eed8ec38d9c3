"""MAVLink 2 signing keys, shared by the SITL, the companion's autopilot link and the swarm link.

A key file holding 64 hex characters is the 32-byte key itself; any other file content
is a passphrase and the key is SHA-256 of its stripped text (as MAVProxy's
``signing setup <passphrase>``).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

_HEX64 = re.compile(r"^[0-9a-fA-F]{64}$")


class SigningError(ValueError):
    """A key file that cannot be used (missing, empty)."""


def key_from_text(text: str) -> bytes:
    """The 32-byte key of a key file's text (64 hex chars, else SHA-256 of the stripped text)."""
    s = text.strip()
    if not s:
        raise SigningError("signing key file is empty")
    if _HEX64.match(s):
        return bytes.fromhex(s)
    return hashlib.sha256(s.encode("utf-8")).digest()


def load_key(path: str | Path) -> bytes:
    """Read a key file (see module doc); SigningError names the file on failure."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise SigningError(f"cannot read signing key file {p}: {e}") from e
    try:
        return key_from_text(text)
    except SigningError as e:
        raise SigningError(f"{p}: {e}") from e
