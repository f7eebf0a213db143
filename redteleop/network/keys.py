"""The shared key of two sites: ``redteleop keygen FILE`` writes one, each site reads it.

A key file holds 32 random bytes (``secrets.token_bytes``) as 64 hexadecimal digits. It
is written with mode 0600 and never over an existing file; a key file that its group or
others may read or write is refused (as ssh refuses such a private key): whoever can read
it can send torques to the arm.
"""

from __future__ import annotations

import os
import secrets
import stat
from pathlib import Path

from ..errors import KeyFileError

KEY_BYTES = 32


def keygen(path: str | Path, force: bool = False) -> Path:
    """Write a new key to ``path`` (mode 0600); an existing file is kept unless ``force``."""
    path = Path(path)
    if path.is_dir():
        raise KeyFileError(f"key file {path}: a folder; give a file, e.g. {path / 'site.key'}")
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    try:
        fd = os.open(path, flags, 0o600)
    except FileExistsError:
        raise KeyFileError(f"key file {path} exists; give another file or --force to replace it") from None
    except OSError as err:
        raise KeyFileError(f"cannot write the key file {path}: {err.strerror or err}") from None
    try:
        os.fchmod(fd, 0o600)   # O_TRUNC keeps an old file's mode
        os.write(fd, (secrets.token_bytes(KEY_BYTES).hex() + "\n").encode())
    finally:
        os.close(fd)
    return path


def load_key(path: str | Path) -> bytes:
    """The key in ``path``; refused when missing, malformed, or open to group or others."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError as err:
        raise KeyFileError(f"key file {path}: {err.strerror or err} (write one with: redteleop keygen {path})") \
            from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"key file {path}: not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if os.name == "posix" and mode & 0o077:
        raise KeyFileError(f"key file {path} has permissions {mode:04o}: it must be readable by its owner only "
                           f"(chmod 600 {path})")
    try:
        text = path.read_text(encoding="ascii").strip()
        key = bytes.fromhex(text)
    except (OSError, UnicodeDecodeError, ValueError):
        raise KeyFileError(f"key file {path}: not a key written by redteleop keygen "
                           f"({2 * KEY_BYTES} hexadecimal digits)") from None
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"key file {path}: {len(key)} bytes, expected {KEY_BYTES} "
                           f"({2 * KEY_BYTES} hexadecimal digits)")
    return key
