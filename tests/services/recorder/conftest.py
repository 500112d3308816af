"""A small real disk for the recorder's disk-error tests: a tmpfs mounted for one test."""
import contextlib
import os
import secrets
import subprocess
from pathlib import Path

import pytest


class SmallDisk:
    """A tmpfs of ``size`` bytes at ``path``; :meth:`fill` takes every free byte with a filler
    file (the disk is full: writes fail with ENOSPC), :meth:`free` removes it."""

    def __init__(self, path: Path, size: int) -> None:
        self.path, self.size = path, size
        self.filler = path / "filler.bin"

    def fill(self) -> int:
        """Write the filler until the disk refuses; returns its size [bytes]."""
        fd = os.open(self.filler, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        block = bytes(4096)
        try:
            while True:
                try:
                    if os.write(fd, block) == 0:
                        break
                except OSError:
                    break
        finally:
            os.close(fd)
        return self.filler.stat().st_size

    def free(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.filler.unlink()

    def free_bytes(self) -> int:
        st = os.statvfs(self.path)
        return st.f_bavail * st.f_frsize


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs at ``tmp_path/disk`` (needs root to mount; skipped, saying why, if the
    mount is refused), unmounted after the test."""
    path = tmp_path / "disk"
    path.mkdir()
    size = 2 << 20
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(path)],
                       check=True, capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.SubprocessError) as exc:
        detail = getattr(exc, "stderr", "") or exc
        pytest.skip(f"cannot mount a tmpfs at {path} (root needed for the full-disk test): "
                    f"{str(detail).strip()}")
    try:
        yield SmallDisk(path, size)
    finally:
        result = subprocess.run(["umount", str(path)], capture_output=True, timeout=20)
        if result.returncode != 0:        # a process still holds a file: detach it anyway
            subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=20)


@pytest.fixture
def robot():
    # A robot name of this test only: other tests' messages never land in its folder.
    return f"rec-{secrets.token_hex(3)}"
