"""MAVLink 2 signing keys from a file: 32 raw bytes, 64 hex digits, or a passphrase (SHA-256).

The passphrase rule is MAVProxy's (``signing setup <passphrase>`` uses ``sha256(passphrase)``),
so a key set up there works here. Surrounding whitespace and a trailing newline are ignored for
the hex and passphrase forms.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from groundstation.errors import InputError

KEY_LEN = 32


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte secret key stored in ``path`` (see the module docstring for the formats)."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise InputError(f"{path}: cannot read signing key ({e.strerror})") from None
    if len(data) == KEY_LEN:
        return data
    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise InputError(f"{path}: a signing key file holds 32 raw bytes, 64 hex digits or a passphrase") from None
    if not text:
        raise InputError(f"{path}: signing key file is empty")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()
