"""The one back-off rule of failed logins (shared.backoff): the console's login and the
simulated PLC's password check use it.  A fake clock: no timing in the test."""
import pytest

from shared.backoff import Backoff, client_key


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


def test_the_wait_doubles_per_failure_up_to_the_cap_and_a_success_forgets():
    clock = Clock()
    b = Backoff(1.0, 60.0, clock=clock)
    waits = []
    for _ in range(9):
        assert b.begin("10.0.0.5") == 0.0
        waits.append(b.end("10.0.0.5", ok=False))
        assert b.begin("10.0.0.5") == pytest.approx(waits[-1])   # refused until the wait is over
        clock.t += waits[-1]
    assert waits == [1, 2, 4, 8, 16, 32, 60, 60, 60]
    assert b.failures("10.0.0.5") == 9 and b.begin("10.0.0.6") == 0.0   # other clients are free
    assert b.begin("10.0.0.5") == 0.0
    assert b.end("10.0.0.5", ok=True) == 0.0 and b.failures("10.0.0.5") == 0
    assert b.begin("10.0.0.5") == 0.0 and b.end("10.0.0.5", ok=False) == 1.0   # starts again at base


def test_an_attempt_being_checked_blocks_a_second_one_of_the_same_client():
    b = Backoff(1.0, 60.0, clock=Clock())
    assert b.begin("c") == 0.0
    assert b.begin("c") > 0             # busy: refused at once, the password not looked at
    b.end("c", ok=True)
    assert b.begin("c") == 0.0


def test_clients_are_keyed_by_address_ipv6_by_its_64():
    assert client_key(("127.0.0.1", 51234)) == client_key("127.0.0.1") == "127.0.0.1"
    assert client_key("::ffff:10.0.0.5") == "10.0.0.5"
    assert client_key("2001:db8:1:2:aaaa::1") == client_key("2001:db8:1:2:ffff::9") == "2001:db8:1:2::/64"
    assert client_key("not an ip") == "not an ip"


def test_memory_is_bounded_forgetting_clients_no_longer_waiting():
    clock = Clock()
    b = Backoff(1.0, 60.0, max_clients=100, clock=clock)
    for i in range(100):
        b.begin(f"c{i}")
        b.end(f"c{i}", ok=False)
    clock.t += 2.0
    assert b.begin("new") == 0.0 and len(b._clients) == 1
    with pytest.raises(ValueError):
        Backoff(5.0, 1.0)
