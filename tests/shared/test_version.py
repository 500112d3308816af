"""shared.version: the installed package's version, the checkout's pyproject one without it."""
import importlib.metadata
import tomllib

from shared import version

from tests.conftest import REPO


def test_the_version_is_the_installed_packages():
    assert version.package_version() == importlib.metadata.version("deltaplan")


def test_the_checkouts_pyproject_version_is_read():
    want = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert version.pyproject_version() == want


def test_not_installed_falls_back_to_pyproject_then_unknown(tmp_path, monkeypatch):
    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)
    monkeypatch.setattr(importlib.metadata, "version", missing)
    py = tmp_path / "pyproject.toml"
    py.write_text('[project]\nname = "deltaplan"\nversion = "9.8.7"\n')
    monkeypatch.setattr(version, "PYPROJECT", py)
    assert version.package_version() == "9.8.7"
    for text in ("", "[project]\nname = 'x'\n", "not toml [", '[project]\nversion = 3\n'):
        py.write_text(text)
        assert version.pyproject_version(py) is None
        assert version.package_version() == version.UNKNOWN
    py.unlink()
    assert version.package_version() == version.UNKNOWN
