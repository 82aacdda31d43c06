"""The sha256 of a file, streamed (provenance of datasets, manifests of shipped bases and models)."""

from __future__ import annotations

import hashlib
import os


def sha256_file(path: str | os.PathLike, bufsize: int = 1 << 20) -> str:
    """Hex sha256 of the file's bytes, read in `bufsize` chunks (a 20 GB dataset never in memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(bufsize):
            h.update(chunk)
    return h.hexdigest()
