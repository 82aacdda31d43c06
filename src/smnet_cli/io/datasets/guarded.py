"""A binary file for h5py's `fileobj` driver that never reports a failed write to HDF5.

Once one of its writes fails (a full disk, a quota), HDF5 is left in a state that crashes the
process when the file is closed (a segmentation fault, exit 139), and a flush error inside
h5py's object destructors is only printed ("Exception ignored"), so the file can even look fine.
So the writer never sees the failure: the first `OSError` is kept in `error`, and from then on
writes go to memory pages that reads see, so HDF5 stays consistent until the owner (the atomic
writers in `h5base`) checks `error` after the block it wrote, closes the file and removes it.
Memory is bounded by what HDF5 writes between two such checks (a block of rows and the close).
"""

from __future__ import annotations

import os

_PAGE = 1 << 16


class GuardedFile:
    """`open(path, "w+b")` for HDF5 whose failed writes are recorded, not raised."""

    def __init__(self, path: str | os.PathLike):
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o666)
        self._pos = 0
        self._end = 0  # the file's size as HDF5 sees it
        self._pages: dict[int, bytearray] = {}  # what the disk refused, by page
        self.error: OSError | None = None

    # -- the calls h5py's fileobj driver makes ---------------------------------------------------
    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        base = {os.SEEK_SET: 0, os.SEEK_CUR: self._pos, os.SEEK_END: self._end}[whence]
        self._pos = base + offset
        return self._pos

    def tell(self) -> int:
        return self._pos

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        done = 0
        while self.error is None and done < len(view):
            try:
                done += os.pwrite(self._fd, view[done:], self._pos + done)
            except OSError as exc:
                self.error = exc
        if done < len(view):
            self._remember(self._pos + done, view[done:])
        self._pos += len(view)
        self._end = max(self._end, self._pos)
        return len(view)

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        n = max(0, min(len(view), self._end - self._pos))
        got = os.preadv(self._fd, [view[:n]], self._pos) if n else 0
        view[got:n] = bytes(n - got)  # a gap HDF5 never wrote, or a page the disk refused
        for k in range(self._pos // _PAGE, (self._pos + n + _PAGE - 1) // _PAGE):
            page = self._pages.get(k)
            if page is not None:
                lo, hi = max(self._pos, k * _PAGE), min(self._pos + n, (k + 1) * _PAGE)
                view[lo - self._pos : hi - self._pos] = page[lo - k * _PAGE : hi - k * _PAGE]
        self._pos += n
        return n

    def read(self, size: int = -1) -> bytes:
        buf = bytearray(self._end - self._pos if size < 0 else size)
        return bytes(buf[: self.readinto(buf)])

    def truncate(self, size: int | None = None) -> int:
        size = self._pos if size is None else size
        if self.error is None:
            try:
                os.ftruncate(self._fd, size)
            except OSError as exc:
                self.error = exc
        self._end = size
        for k in [k for k in self._pages if k * _PAGE >= size]:
            del self._pages[k]
        if size // _PAGE in self._pages:  # past the new end a later extension reads zeros
            page = self._pages[size // _PAGE]
            page[size % _PAGE :] = bytes(_PAGE - size % _PAGE)
        return size

    def flush(self) -> None:
        """Writes go straight to the file descriptor: nothing is buffered here."""

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
        self._pages.clear()

    # -- memory pages ----------------------------------------------------------------------------
    def _remember(self, offset: int, data: memoryview) -> None:
        end = offset + len(data)
        for k in range(offset // _PAGE, (end + _PAGE - 1) // _PAGE):
            page = self._pages.get(k)
            if page is None:  # start from what the disk holds (zeros past its end)
                page = bytearray(_PAGE)
                got = os.preadv(self._fd, [memoryview(page)], k * _PAGE)
                page[got:] = bytes(_PAGE - got)
                self._pages[k] = page
            lo, hi = max(offset, k * _PAGE), min(end, (k + 1) * _PAGE)
            page[lo - k * _PAGE : hi - k * _PAGE] = data[lo - offset : hi - offset]
