"""A cache of asyncua's OPC UA standard address space (some 6,000 nodes), so that the simulated
PLC need not build it at every start (1.2-1.3 s of its start-up on this machine, 0.05 s from
the cache).

asyncua can keep the standard nodes in a :mod:`shelve` file and load them from it lazily, node
by node as they are accessed (``Server.init(shelf_file)``).  Out of the box that never worked
here: this Python has neither ``_gdbm`` nor ``_dbm``, so :mod:`shelve` falls back to
``dbm.dumb``, which writes ``NAME.dat`` and ``NAME.dir``; asyncua 2.1 looks for ``NAME`` or
``NAME.db`` only, so it found no shelf, built the space, and wrote the shelf again at every start
(the "13 s to load" once noted in docs/design-decisions.md was that).  Here:

* the cache lives in ``<cache dir>/<key>/``, the key naming asyncua's version, Python's
  version and this format's (:func:`cache_key`), so another asyncua builds its own;
* it is built in a private temporary folder next to it (asyncua writes the shelf there while
  it builds the space for this start), described by ``manifest.json`` (each file's size and
  SHA-256) and moved into place with one ``rename``: a reader never sees half a cache, and two
  starts building at once leave one whole cache;
* each start checks the manifest (sizes, hashes: 0.03 s for the 20 MB) and rebuilds a cache
  that is missing, partial or corrupt, so a broken cache costs one slower start, never a
  failure later when a node is read lazily;
* ``NAME`` itself, which asyncua looks for, is the manifest (``dbm.whichdb`` reads the
  ``.dat`` / ``.dir`` files, not it).

The cache is a pickle: it is trusted as the virtual environment is (the user's own folder,
created ``0o700``).  What differs from a space built at this start: the standard variables'
``SourceTimestamp`` is when the cache was built.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

log = logging.getLogger("plc_sim")

#: the environment variable naming the cache folder; ``off`` (or empty): no cache
CACHE_ENV = "DELTAPLAN_CACHE_DIR"
#: this module's layout of a cache folder; a change makes a new key
FORMAT = 1
SHELF = "std"
MANIFEST = "manifest.json"


def default_cache_dir(env: dict[str, str] | None = None) -> Path | None:
    """The folder of deltaplan's caches: ``$DELTAPLAN_CACHE_DIR`` (``off`` or empty: none),
    else ``$XDG_CACHE_HOME/deltaplan``, else ``~/.cache/deltaplan``."""
    env = dict(os.environ) if env is None else env
    if CACHE_ENV in env:
        text = env[CACHE_ENV].strip()
        return None if text.lower() in ("", "off") else Path(text)
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "deltaplan"


def cache_key() -> str:
    """The name of the cache's folder: asyncua's version, Python's (pickle and dbm), the format."""
    import asyncua
    return (f"opcua-standard-nodes-asyncua-{asyncua.__version__}"
            f"-py{sys.version_info.major}.{sys.version_info.minor}-v{FORMAT}")


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def _files(folder: Path) -> dict[str, list[Any]]:
    """``{name: [size, sha256]}`` of the shelf's files in ``folder`` (not the manifest)."""
    return {p.name: [p.stat().st_size, _digest(p)]
            for p in sorted(folder.iterdir()) if p.name.startswith(SHELF + ".") and p.is_file()}


def problem(folder: Path) -> str | None:
    """Why the cache in ``folder`` cannot be used (missing, partial, corrupt), or None."""
    try:
        manifest = json.loads((folder / SHELF).read_text())
        want = manifest["files"]
        if manifest.get("key") != folder.name:
            return f"its manifest names {manifest.get('key')!r}"
        if not want:
            return "its manifest lists no files"
        for name, (size, digest) in want.items():
            p = folder / name
            if p.stat().st_size != size:
                return f"{name} has {p.stat().st_size} bytes, not {size}"
            if _digest(p) != digest:
                return f"{name} does not match its SHA-256"
    except FileNotFoundError as exc:
        return f"no {Path(exc.filename or '?').name}"
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"unreadable manifest or files ({type(exc).__name__}: {exc})"
    return None


def _discard(folder: Path) -> None:
    """Remove ``folder``: renamed aside first, so that no start takes a half-deleted cache."""
    aside = folder.with_name(f".old-{folder.name}-{os.getpid()}")
    with contextlib.suppress(OSError):
        folder.rename(aside)
        shutil.rmtree(aside, ignore_errors=True)


async def init_server(server: Any, cache_dir: Path | None) -> str:
    """``await server.init(...)`` (an :class:`asyncua.Server`) with the standard address space
    from the cache in ``cache_dir`` (None: no cache, built as asyncua does by default).
    Returns what happened: ``"off"``, ``"hit"``, ``"built"`` (missing or unusable before) or
    ``"unwritable"`` (built, the cache could not be written: the reason is logged)."""
    if cache_dir is None:
        await server.init()
        return "off"
    folder = cache_dir / cache_key()
    why = problem(folder) if folder.exists() else "missing"
    if why is None:
        await server.init(folder / SHELF)
        return "hit"
    if folder.exists():
        log.warning("address-space cache %s unusable (%s): rebuilding it", folder, why)
        _discard(folder)
    try:
        cache_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
        build = Path(tempfile.mkdtemp(prefix=".build-", dir=cache_dir))
    except OSError as exc:
        log.warning("address-space cache %s not written: %s", folder, exc)
        await server.init()
        return "unwritable"
    _sweep(cache_dir)
    try:
        # asyncua finds no shelf there, builds the space and writes the shelf before going on
        await server.init(build / SHELF)
        try:
            files = _files(build)
            (build / SHELF).write_text(json.dumps({"key": folder.name, "files": files}, indent=1) + "\n")
            try:
                build.rename(folder)
            except OSError:         # another start was quicker: its cache is as good
                if problem(folder) is not None:
                    raise
        except OSError as exc:
            log.warning("address-space cache %s not written: %s", folder, exc)
            return "unwritable"
        return "built"
    finally:
        shutil.rmtree(build, ignore_errors=True)


#: a build or discarded folder left this long [s] by a start that died is removed
STALE_S = 600.0


def _sweep(cache_dir: Path) -> None:
    """Remove what starts killed while building or discarding left behind (``.build-*``,
    ``.old-*`` older than :data:`STALE_S`)."""
    import time
    now = time.time()
    for p in cache_dir.iterdir():
        with contextlib.suppress(OSError):
            if p.name.startswith((".build-", ".old-")) and now - p.stat().st_mtime > STALE_S:
                shutil.rmtree(p, ignore_errors=True)
