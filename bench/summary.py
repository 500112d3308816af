"""The summary of ``python -m bench``: every row of issue 12's table against its aim, in one table.

The benchmarks that measure a row (bench.plan, bench.thesis, bench.adept, bench.startup,
bench.submit) call :func:`record` (or :func:`part`, for a row made of several cases) with what
they measured; nothing is run twice for the summary.  ``python -m bench`` prints :func:`table`
at its end: what, measured now, aim, and "met" or how far and why (a figure the benchmark
measured, e.g. which share of a whole-process time is the interpreter and its imports).  A row
whose benchmark did not run (``--only``) or failed says so.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Aim:
    """One row of the issue's table: ``key`` (what benchmarks record under), ``what``, ``aim``
    (the text of the aim), ``source`` (the benchmark that measures it)."""

    key: str
    what: str
    aim: str
    source: str


AIMS: tuple[Aim, ...] = (
    Aim("plan", "in-process plan, pick-and-place at 1 ms (checks and bound included)",
        "<= 5 ms (>= 2 M samples/s)", "bench.plan"),
    Aim("fastest", "the fastest plan (speeds blank, the default): pick-and-place / cuboids / Adept cycle",
        "<= 20 / 40 / 40 / 50 ms",
        "bench.plan, bench.thesis, bench.adept"),
    Aim("long", "22x longer path (96x no longer fits one run: 230,000 samples)",
        "<= 5 ms x 22 x 1.04 = 114 ms, linear", "bench.plan"),
    Aim("help", "`deltaplan --help` (whole process)", "<= 0.15 s", "bench.startup"),
    Aim("plan_cli", "`deltaplan plan examples/pick_and_place.csv -o out` (whole process)", "<= 0.4 s",
        "bench.startup"),
    Aim("plot", "the same with `--plot`", "<= 1.5 s", "bench.startup"),
    Aim("status", "`deltaplan status`", "<= 0.5 s", "bench.startup"),
    Aim("up", "`deltaplan up` until `ready`", "<= 3 s", "bench.startup"),
    Aim("bus", "bus overhead of `submit` over in-process", "<= 10 ms", "bench.submit"),
    Aim("trace", "`deltaplan trace RUN`", "<= 1 s", "bench.startup"),
    Aim("memory", "memory of the whole embedded stack at ready (RSS summed)", "<= 600 MB",
        "bench.startup"),
    Aim("memory_after", "memory after 50 plans (RSS summed)", "<= 600 MB", "bench.startup"),
)


@dataclass(frozen=True)
class Measured:
    now: str
    met: bool
    why: str = ""


_ROWS: dict[str, Measured] = {}
_PARTS: dict[str, list[tuple[str, float, float]]] = {}


def _aim(key: str) -> Aim:
    for a in AIMS:
        if a.key == key:
            return a
    raise KeyError(f"no row {key!r} in the summary (have {', '.join(a.key for a in AIMS)})")


def record(key: str, now: str, met: bool, why: str = "") -> None:
    """What a benchmark measured for row ``key``: ``now`` (text with its unit), whether the aim
    is ``met``, and, when not, ``why`` (a measured figure)."""
    _aim(key)
    _ROWS[key] = Measured(now, bool(met), why)


def part(key: str, name: str, seconds: float, aim_seconds: float) -> None:
    """One case of a row made of several (``fastest``): its time and aim [s]."""
    _aim(key)
    parts = [p for p in _PARTS.get(key, []) if p[0] != name] + [(name, float(seconds), float(aim_seconds))]
    _PARTS[key] = parts
    now = " / ".join(f"{s * 1e3:.0f}" for _n, s, _a in parts) + " ms (" + " / ".join(n for n, _s, _a in parts) + ")"
    missed = [f"{n} {s / a:.1f}x its aim" for n, s, a in parts if s > a]
    _ROWS[key] = Measured(now, not missed, ", ".join(missed))


def reset() -> None:
    _ROWS.clear()
    _PARTS.clear()


def rows() -> dict[str, Measured]:
    return dict(_ROWS)


def table() -> list[str]:
    """The summary table (markdown), every row of :data:`AIMS` in order."""
    out = ["| what | now | aim | met / how far and why |", "|---|---:|---:|---|"]
    for a in AIMS:
        m = _ROWS.get(a.key)
        if m is None:
            out.append(f"| {a.what} | not measured | {a.aim} | {a.source} did not run or failed |")
            continue
        verdict = "met" if m.met else "NOT met" + (f": {m.why}" if m.why else "")
        out.append(f"| {a.what} | {m.now} | {a.aim} | {verdict} |")
    return out
