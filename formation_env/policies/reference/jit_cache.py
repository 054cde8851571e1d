"""numba's disk cache of the controller, dropped whenever any of its sources changes.

numba checks a cached function against its own source file only, but `driver.act` has the
functions of the other modules here (and `sim/jit.py`'s wrap and arc) compiled into it: after an
edit of selection.py alone, numba would load a stale `act`, or fail to unpickle a renamed type.
So the cache files in this folder's __pycache__ are deleted whenever these sources differ from
the ones they were compiled from; a stamp file there records the digest of those sources.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

HERE = Path(__file__).parent
SOURCES = (*sorted(HERE.glob("*.py")), HERE.parent.parent / "sim" / "jit.py")


def drop_stale_cache(folder=HERE, sources=SOURCES):
    """Delete folder/__pycache__/*.nbi and *.nbc unless they were compiled from `sources` as they
    are now; returns whether it deleted them. Does nothing without a writable __pycache__ (an
    installed package's sources do not change either)."""
    digest = hashlib.sha256(b"".join(Path(p).read_bytes() for p in sources if Path(p).exists())).hexdigest()
    cache = Path(folder) / "__pycache__"
    stamp = cache / "jit_sources.sha256"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass  # no stamp yet: compiled from unknown sources, if at all
    try:
        cache.mkdir(exist_ok=True)
        for f in [*cache.glob("*.nbi"), *cache.glob("*.nbc")]:
            f.unlink(missing_ok=True)
        partial = stamp.with_suffix(f".{os.getpid()}")
        partial.write_text(digest)
        partial.replace(stamp)  # atomic: a process starting beside this one reads all of it or none
    except OSError:
        return False
    return True
