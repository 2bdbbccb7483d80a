"""One run's reads of files: each file read and hashed once while it stays as it was.

`make layout` keys every stage on the SHA-256 of the files it reads, and stages share files (the layout's
files key ingest and the gate, layout.npz keys segment and scenarios, a trained model evaluate and the
gate); it also parses some of them (layout.yaml, map.yaml, stamps.json, the promoted card). A FileHashes
remembers each file's SHA-256, and the bytes of the small ones (those it parses among them), with the
file's identity when it was read (inode, size, modification time in ns): a file rewritten since (a stage's
output, the card a promotion swaps in) is read again, and `forget` drops what a stage that ran says it
writes, whatever its identity.
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path


def identity(path: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime_ns) of a file; None when it is missing."""
    try:
        st = os.stat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


KEEP = 1 << 20      # bytes: a file this small is kept whole once read (the YAML files, stamps, a card); a larger one
                    # (an image, layout.npz, weights) is hashed in blocks and not kept


@dataclass
class FileHashes:
    # absolute path -> (identity when read, SHA-256, the bytes when kept)
    known: dict[str, tuple[tuple[int, int, int], str, bytes | None]] = field(default_factory=dict)

    def read(self, path: Path) -> bytes | None:
        """The file's bytes (None when it is missing), hashed as they are read; read again only once the
        file has changed or been forgotten."""
        entry = self._entry(path, whole=True)
        return None if entry is None else entry[2]

    def sha256(self, path: Path) -> str | None:
        """The file's SHA-256 (None when it is missing); read again only once the file has changed or been
        forgotten."""
        entry = self._entry(path, whole=False)
        return None if entry is None else entry[1]

    def forget(self, files) -> None:
        """Read these files again next time (a stage has just written them)."""
        for path in files:
            self.known.pop(os.path.abspath(path), None)

    def _entry(self, path: Path, whole: bool):
        from ..audit import sha256_file
        now, seen = identity(path), self.known.get(os.path.abspath(path))
        if now is None:
            return None
        if seen is not None and seen[0] == now and (seen[2] is not None or not whole):
            return seen
        if whole or now[1] <= KEEP:
            data = Path(path).read_bytes()
            entry = (now, hashlib.sha256(data).hexdigest(), data)
        else:
            entry = (now, sha256_file(path), None)
        self.known[os.path.abspath(path)] = entry
        return entry
