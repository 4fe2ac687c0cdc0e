"""A filesystem of a few megabytes of a test's own (tmpfs, mounted as root), to fill up while
a server writes its SQLite database on it, and to free again."""

from __future__ import annotations

import errno
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path


@dataclass
class SmallDisk:
    folder: Path

    @property
    def filler(self) -> Path:
        return self.folder / "filler"

    def fill(self) -> int:
        """Write a file until the filesystem has no space left; returns its size."""
        written = 0
        chunk = b"\0" * 4096
        with self.filler.open("ab", buffering=0) as out:
            try:
                while True:
                    written += out.write(chunk) or 0
            except OSError as error:
                if error.errno != errno.ENOSPC:
                    raise
        return written

    def free(self) -> None:
        self.filler.unlink(missing_ok=True)


@contextmanager
def small_disk(megabytes: int) -> Iterator[SmallDisk]:
    """A tmpfs of ``megabytes`` mounted on a new folder; unmounted and removed afterwards."""
    folder = Path(tempfile.mkdtemp(prefix="kermitbot-disk-"))
    subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={megabytes}m,mode=0755", "tmpfs", str(folder)],
        check=True,
        capture_output=True,
    )
    try:
        yield SmallDisk(folder)
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False, capture_output=True)
        folder.rmdir()
