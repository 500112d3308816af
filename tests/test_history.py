"""The history keeps its habit: every commit after the cut-off (the last commit before the rule
was enforced) has a subject of at most 72 characters, the detail in the body. The commits before
it are left as they are (rewriting a shared history is worse than a long subject)."""
from __future__ import annotations

import shutil
import subprocess

import pytest

from tests.conftest import REPO

#: the last commit before subjects were held to 72 characters (issue 18)
CUTOFF = "34831ff"
MAX_SUBJECT = 72
#: commits made on branches before this test reached them (merged as they were: rewriting merged
#: history is worse than a long subject); the list never grows
EXCEPTIONS = frozenset({"9cabf65", "438acbf"})


def _git(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, check=False)


def test_subjects_after_the_cutoff_fit_72_characters():
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    if _git("cat-file", "-e", f"{CUTOFF}^{{commit}}").returncode != 0:
        pytest.skip(f"shallow clone without {CUTOFF}")
    log = _git("log", "--format=%h %s", f"{CUTOFF}..HEAD")
    assert log.returncode == 0, log.stderr
    long = [line for line in log.stdout.splitlines()
            if len(line.split(" ", 1)[-1]) > MAX_SUBJECT and line.split(" ", 1)[0][:7] not in EXCEPTIONS]
    assert not long, f"commit subjects over {MAX_SUBJECT} characters: {long}"
