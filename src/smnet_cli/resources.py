"""What the machine has free now, for the size checks a command makes before heavy work (memory
for `simulate -n` and `compare --grid`), so that it refuses in one line instead of failing with
a MemoryError minutes in."""

from __future__ import annotations

import os


def available_memory() -> int | None:
    """Bytes of memory a new allocation can get now (Linux MemAvailable, else the free physical
    pages), or None where neither can be read."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None
