"""bench.summary: the table of issue 12's rows that ``python -m bench`` prints last (no times
measured here: the figures are given)."""
import pytest

from bench import summary


@pytest.fixture(autouse=True)
def _empty():
    summary.reset()
    yield
    summary.reset()


def test_every_row_of_the_issue_is_in_the_table_in_order_measured_or_not():
    summary.record("help", "0.06 s", True)
    summary.record("plan_cli", "0.43 s", False, "0.34 s of it is imports")
    lines = summary.table()
    assert len(lines) == 2 + len(summary.AIMS)
    body = lines[2:]
    for line, aim in zip(body, summary.AIMS):
        assert line.startswith(f"| {aim.what} |") and f"| {aim.aim} |" in line
    by_key = dict(zip((a.key for a in summary.AIMS), body))
    assert by_key["help"].endswith("| 0.06 s | <= 0.15 s | met |")
    assert by_key["plan_cli"].endswith("| NOT met: 0.34 s of it is imports |")
    assert "| not measured |" in by_key["up"] and "bench.startup did not run or failed" in by_key["up"]
    keys = [a.key for a in summary.AIMS]
    assert len(set(keys)) == len(keys) and {"memory_after", "bus", "fastest", "long"} <= set(keys)


def test_a_row_of_several_cases_says_which_miss_their_aim_and_by_how_much():
    summary.part("fastest", "pick-and-place", 0.010, 0.020)
    assert summary.rows()["fastest"].met
    summary.part("fastest", "Adept", 0.150, 0.050)
    summary.part("fastest", "pick-and-place", 0.030, 0.020)     # measured again: replaced
    m = summary.rows()["fastest"]
    assert m.now == "150 / 30 ms (Adept / pick-and-place)"
    assert not m.met and m.why == "Adept 3.0x its aim, pick-and-place 1.5x its aim"


def test_an_unknown_row_is_refused():
    with pytest.raises(KeyError, match="no row 'plan time'"):
        summary.record("plan time", "1 ms", True)
