"""Shared pieces of the fuzz tests: settings, a time limit per input, the finiteness walk.

Every fuzz test runs derandomized with no example database, so CI sees the same inputs on every
run (a failure reproduces with the same command); ``deadline=None`` because the time limit is
enforced by :func:`time_limit` instead (a hang fails the test with the input that caused it).

For a longer campaign (``python -m bench.fuzz``): ``DELTAPLAN_FUZZ_SCALE`` multiplies every
example count and ``DELTAPLAN_FUZZ_RANDOM=1`` draws fresh inputs (pytest's
``--hypothesis-seed=N`` makes such a run repeatable).
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
from hypothesis import HealthCheck, settings

SCALE = float(os.environ.get("DELTAPLAN_FUZZ_SCALE", "1"))
RANDOM = os.environ.get("DELTAPLAN_FUZZ_RANDOM", "") not in ("", "0")

FUZZ = settings(deadline=None, derandomize=not RANDOM, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much, HealthCheck.large_base_example])


def fuzz(max_examples: int) -> settings:
    """The settings of one fuzz test: ``max_examples`` inputs (times DELTAPLAN_FUZZ_SCALE)."""
    return settings(FUZZ, max_examples=max(1, round(max_examples * SCALE)))


class _Hang(BaseException):
    """Raised by the alarm inside the code under test (a BaseException, so that no
    ``except Exception`` there can swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float, what: str = "input") -> Iterator[None]:
    """Fail (AssertionError) when the body uses more than ``seconds`` of CPU time (ITIMER_PROF:
    a loaded CI machine does not make a fast input fail) or ten times that of wall time (a body
    blocked without using the CPU)."""
    def on_alarm(signum, frame):
        raise _Hang()

    old_prof = signal.signal(signal.SIGPROF, on_alarm)
    old_real = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    signal.setitimer(signal.ITIMER_REAL, 10.0 * seconds)
    try:
        yield
    except _Hang:
        raise AssertionError(f"hang: {what} took longer than {seconds} s of CPU "
                             f"(or {10 * seconds:g} s of wall time)") from None
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGPROF, old_prof)
        signal.signal(signal.SIGALRM, old_real)


def outcome(fn: Callable[[], Any], allowed: tuple[type[BaseException], ...], *,
            seconds: float = 2.0) -> tuple[Any, BaseException | None]:
    """Run ``fn`` under a time limit: ``(result, None)`` or ``(None, err)`` for an allowed
    error; any other exception propagates and fails the test."""
    with time_limit(seconds):
        try:
            return fn(), None
        except allowed as exc:
            return None, exc


def check_error(exc: BaseException) -> None:
    """A documented error has a one-line message (what the command line prints)."""
    text = str(exc)
    assert text and len(text.splitlines()) == 1, f"{type(exc).__name__} message is not one line: {text!r}"


def nonfinite(value: Any, path: str = "value", depth: int = 0) -> list[str]:
    """Paths of every NaN / inf float inside ``value`` (floats, numpy arrays and scalars,
    dataclasses, dicts, lists, tuples)."""
    if depth > 64:
        return []
    if isinstance(value, (bool, int, str, bytes, type(None))):
        return []
    if isinstance(value, (float, np.floating)):
        return [] if math.isfinite(value) else [f"{path}={value!r}"]
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "fc" and value.size and not np.isfinite(value).all():
            return [f"{path} (array {value.dtype} {value.shape})"]
        return []
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out = []
        for f in dataclasses.fields(value):
            out += nonfinite(getattr(value, f.name), f"{path}.{f.name}", depth + 1)
        return out
    if isinstance(value, dict):
        out = []
        for k, v in value.items():
            out += nonfinite(v, f"{path}.{k}", depth + 1)
        return out
    if isinstance(value, (list, tuple)):
        out = []
        for i, v in enumerate(value):
            out += nonfinite(v, f"{path}[{i}]", depth + 1)
        return out
    return []


def assert_finite(value: Any, what: str = "value") -> None:
    bad = nonfinite(value, what)
    assert not bad, f"non-finite values: {bad[:5]}"
