"""The version of deltaplan: ``deltaplan --version``, every service's ``Alive.version``.

From the installed package's metadata (``pip install``); run from a checkout that was never
installed, from the ``version`` of its pyproject.toml; ``0+unknown`` when neither is there.
Standard library only, imported lazily by the command line.
"""
from __future__ import annotations

from pathlib import Path

PACKAGE = "deltaplan"
#: the checkout's pyproject.toml (beside shared/)
PYPROJECT = Path(__file__).resolve().parent.parent / "pyproject.toml"
UNKNOWN = "0+unknown"


def pyproject_version(path: Path | None = None) -> str | None:
    """``[project] version`` of ``path`` (default :data:`PYPROJECT`); None if the file is
    missing, unreadable or has none."""
    import tomllib
    try:
        data = tomllib.loads((path or PYPROJECT).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    version = data.get("project", {}).get("version")
    return version if isinstance(version, str) and version else None


def package_version() -> str:
    """The installed package's version, else the checkout's pyproject one, else ``0+unknown``."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(PACKAGE)
    except PackageNotFoundError:
        return pyproject_version() or UNKNOWN
