"""Layer 0: one line on stderr when numba compiles, which a first run does for minutes.

The kernels are compiled with ``cache=True``: the first run compiles them into numba's
cache (``__pycache__`` beside the sources, or ``$NUMBA_CACHE_DIR``), later runs load them
in seconds. With its output piped, the first run would say nothing while it compiles.
numba announces every compilation with its ``numba:compile`` event, and only a
compilation: a kernel loaded from the cache raises none, so a warm run prints nothing.
[`announce_compiling`][rip_gym.compiling.announce_compiling] (called by ``rip_gym.model``,
which every kernel's module imports) prints `NOTICE` at a process's first compilation.

numba keys a cached kernel on its own module's file (its time and size) only, so a kernel that
inlines another module's function, as every kernel here inlines the model's, would be loaded
from the cache after that other module changed, and run the old code: after a ``git pull``
that gave the dynamics an arm spring, the identification's cached kernels simulated the plant
without it, and the hybrid policies' read the spring as a Coulomb width.
[`refresh_stale_kernels`][rip_gym.compiling.refresh_stale_kernels] (called beside
`announce_compiling`) makes numba compile every kernel afresh when any kernel's module changed.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

from rip_gym.files import atomic_open

__all__ = ["KERNEL_PACKAGES", "NOTICE", "announce_compiling", "refresh_stale_kernels"]

#: The packages whose kernels inline one another's functions (the plugins inline the model's).
KERNEL_PACKAGES = ("rip_gym", "nmpc", "ilc")

NOTICE = "rip-gym: compiling (first run only): numba compiles the kernels into its cache, for a minute or more"

_registered = False


def announce_compiling() -> None:
    """Print `NOTICE` on stderr at this process's first numba compilation, once."""
    global _registered
    if _registered:
        return
    from numba.core import event

    class _Notice(event.Listener):
        said = False

        def on_start(self, _event: Any) -> None:
            if not self.said:
                self.said = True
                print(NOTICE, file=sys.stderr, flush=True)

        def on_end(self, _event: Any) -> None:
            pass

    event.register("numba:compile", _Notice())
    _registered = True


def refresh_stale_kernels(
    roots: Sequence[pathlib.Path] | None = None, stamp: pathlib.Path | None = None
) -> list[pathlib.Path]:
    """Make numba recompile every kernel when a kernel's module changed since the last call.

    A kernel module is a ``.py`` file under `roots` that mentions numba. The hash of their
    contents is kept in `stamp`; when it differs (or there is none), every kernel module's
    cached kernels are removed from numba's cache (where numba's own locators put them), so
    that numba compiles them afresh. A stamp of the files' times and sizes, kept beside it,
    spares reading them while nothing changed. A read-only installation changes only by a
    reinstall: where the stamp cannot be written, nothing is done.

    Parameters
    ----------
    roots : sequence of Path, optional
        Package folders; `KERNEL_PACKAGES`' by default.
    stamp : Path, optional
        The stamp file; ``__pycache__/kernels.stamp`` in the first root by default.

    Returns
    -------
    list of Path
        The kernel modules whose cached kernels were removed.
    """
    roots = _package_roots() if roots is None else list(roots)
    stamp = roots[0] / "__pycache__" / "kernels.stamp" if stamp is None else stamp
    files = sorted(f for root in roots for f in root.rglob("*.py"))
    try:
        saved = json.loads(stamp.read_text())
    except (OSError, ValueError):
        saved = {}
    files_stamp = _file_stamp(files)  # removing cache files leaves the sources' stamp as it is
    if saved.get("files") == files_stamp:
        return []
    sources = {f: f.read_bytes() for f in files}
    kernels = [f for f, text in sources.items() if b"numba" in text]
    content = hashlib.sha256(b"".join(str(f).encode() + sources[f] for f in kernels)).hexdigest()
    touched = [] if saved.get("kernels") == content else kernels
    try:
        for f in touched:
            for cached in _cached_kernels(f):
                cached.unlink(missing_ok=True)
        with atomic_open(stamp) as fh:
            fh.write(json.dumps({"files": files_stamp, "kernels": content}).encode())
    except OSError:  # a read-only installation
        return []
    return touched


def _cached_kernels(module: pathlib.Path) -> list[pathlib.Path]:
    """The index and data files of `module`'s kernels in numba's cache, found by numba's locators
    in numba's order (beside the source, ``$NUMBA_CACHE_DIR``, the user's cache)."""
    from numba.core import caching

    def probe() -> None:  # a locator asks only for a function's first line
        pass

    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # numba >= 0.61 names it so
    for locator_class in impl._locator_classes:
        locator = locator_class.from_function(probe, str(module))
        if locator is not None:
            folder = pathlib.Path(locator.get_cache_path())
            return [f for f in folder.glob(f"{module.stem}.*") if f.suffix in (".nbi", ".nbc")]
    return []


def _package_roots() -> list[pathlib.Path]:
    specs = [importlib.util.find_spec(name) for name in KERNEL_PACKAGES]
    return [pathlib.Path(s.origin).parent for s in specs if s is not None and s.origin]


def _file_stamp(files: Sequence[pathlib.Path]) -> str:
    """A hash of the files' paths, sizes and times."""
    text = "".join(f"{f}:{s.st_size}:{s.st_mtime_ns}\n" for f in files for s in [f.stat()])
    return hashlib.sha256(text.encode()).hexdigest()
