import tomllib

import pytest

from shared.config import default_robot_text, load_robot, parse_robot
from shared.errors import ConfigError


def _data():
    return tomllib.loads(default_robot_text())


def test_default_robot_loads_with_sourced_values():
    r = load_robot()
    assert r.name == "rl5-1450"
    assert r.geometry.l2 == 1.055 and r.geometry.r0 == 0.330
    assert r.drives.gear_a5 == 19.5
    assert r.cycle == 0.001
    assert len(r.axes) == 5 and len(r.machine) == 5
    assert r.machine[4].coupling == 1.0


def test_estimated_values_are_marked():
    text = default_robot_text()
    for line in text.splitlines():
        if line.startswith(("velocity", "acceleration", "jerk", "position", "offset", "tool_length")):
            assert "estimated" in line, line


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["geometry"].pop("l2"), "geometry.l2"),
    (lambda d: d["geometry"].__setitem__("r0", -0.3), "geometry.r0"),
    (lambda d: d["axes"]["a3"].__setitem__("position", [1.0, -1.0]), "axes.a3.position"),
    (lambda d: d["axes"]["a5"].__setitem__("jerk", 0), "axes.a5.jerk"),
    (lambda d: d["tcp"].__setitem__("velocity", "fast"), "tcp.velocity"),
    (lambda d: d.pop("plc"), "plc"),
    (lambda d: d["machine"]["a2"].__setitem__("unit", "grad"), "machine.a2.unit"),
    (lambda d: d["workzone"]["blocked"][0].__setitem__("max", [0.1, 0.2]), "workzone.blocked[0].max"),
])
def test_bad_config_names_the_field(mutate, field):
    data = _data()
    mutate(data)
    with pytest.raises(ConfigError) as info:
        parse_robot(data)
    assert info.value.field.startswith(field)
    assert field in str(info.value)


def test_unreadable_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_robot(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_robot(bad)


def test_blocked_boxes_are_cut_to_the_view_around_the_sphere():
    from shared.config import Box, WorkZone
    robot = load_robot(None)
    cut = {b.name: b for b in robot.workzone.blocked_within(0.6)}      # centre (0, 0, -0.95)
    assert cut["cage wall +x"].min == pytest.approx((0.55, -0.6, -1.55))
    assert cut["cage wall +x"].max == pytest.approx((0.6, 0.6, -0.35))
    assert cut["conveyor"].max == pytest.approx((0.6, 0.6, -1.25))
    assert cut["tool holder"] == next(b for b in robot.workzone.blocked if b.name == "tool holder")
    zone = WorkZone((0.0, 0.0, 0.0), 1.0, (Box("far", (5.0, 5.0, 5.0), (6.0, 6.0, 6.0)),
                                            Box("edge", (0.5, -1.0, -1.0), (2.0, 1.0, 1.0))))
    assert [(b.name, b.min, b.max) for b in zone.blocked_within(1.0)] == [("edge", (0.5, -1.0, -1.0), (1.0, 1.0, 1.0))]
