"""shared.plural: singular for exactly one, plural otherwise."""
import pytest

from shared.plural import plural


@pytest.mark.parametrize("n, want", [(0, "0 rows"), (1, "1 row"), (2, "2 rows"), (-1, "-1 rows"),
                                     (1000, "1000 rows")])
def test_plural_of_a_regular_word(n, want):
    assert plural(n, "row") == want


def test_plural_of_an_irregular_word_and_of_a_phrase():
    assert (plural(1, "axis", "axes"), plural(5, "axis", "axes")) == ("1 axis", "5 axes")
    assert plural(1, "measured point") == "1 measured point"


def test_the_command_line_says_1_row(tmp_path, capsys):
    """fk on a one-row table: 'wrote 1 row' (it said 'wrote 1 rows')."""
    from deltaplan.cli import main
    src = tmp_path / "q.csv"
    src.write_text("q1,q2,q3,q4,q5\n0.1,0.1,0.1,0,0\n")
    assert main(["fk", str(src), "-o", str(tmp_path / "o.csv")]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"fk: wrote 1 row to {tmp_path / 'o.csv'} "), out
