"""Layer 0: files written so that readers never see a half-written one, and no temporary file is left.

A write goes to ``.NAME.PID.RANDOM.tmp`` beside the file and replaces it only when
complete. A process killed mid-write (``kill -9``) leaves its temporary file behind;
the next write of the same file removes those of processes that are gone.
"""

from __future__ import annotations

import os
import pathlib
import secrets
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import IO, Any, TypeVar

__all__ = ["atomic_open", "stale_temporaries"]

T = TypeVar("T")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process, alive
        return True
    return True


def stale_temporaries(path: str | os.PathLike[str]) -> list[pathlib.Path]:
    """The temporary files of writes of `path` whose writing process is gone."""
    path = pathlib.Path(path)
    stale = []
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        pid = tmp.name[len(path.name) + 2 : -4].partition(".")[0]
        if pid.isdigit() and not _alive(int(pid)):
            stale.append(tmp)
    return stale


@contextmanager
def atomic_open(path: str | os.PathLike[str]) -> Iterator[IO[bytes]]:
    """Open a temporary file beside ``path`` that replaces it only on success.

    Readers never see a half-written file, and a failed write leaves any old file
    in place. The temporary file is opened with mode 0o666 (less the umask), so the
    result gets the permissions an ordinary ``open`` would give it.
    Missing parent folders are made; temporary files that killed writers left
    ([`stale_temporaries`][rip_gym.files.stale_temporaries]) are removed.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in stale_temporaries(path):
        stale.unlink(missing_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = _naming(path, os.open, tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _naming(path, os.replace, tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _naming(path: pathlib.Path, call: Callable[..., T], *args: Any) -> T:
    """``call(*args)``, whose OSError names `path`, the file asked for, not the temporary one."""
    try:
        return call(*args)
    except OSError as err:
        if err.filename is None:  # it names no file to correct
            raise
        raise type(err)(err.errno, err.strerror, str(path)) from None
