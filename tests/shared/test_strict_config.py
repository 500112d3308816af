"""A strict robot config: unknown keys are an error naming the dotted key and the nearest
valid one, and ``robot.name`` obeys the one name rule (shared.names); ``deltaplan robot``
answers one line and exit code 2."""
import tomllib

import pytest

from shared.config import SCHEMA, UnknownKeyError, check_known_keys, default_robot_text, parse_robot
from shared.errors import ConfigError

from deltaplan.cli import main


def _data():
    return tomllib.loads(default_robot_text())


@pytest.mark.parametrize("table, typo, meant", [
    ("geometry", "tool_lenght", "tool_length"),
    ("drives", "coupling_a5", "coupling_a4"),
    ("tcp", "velocty", "velocity"),
    ("plc", "cylce", "cycle"),
    ("workzone", "sphere_radus", "sphere_radius"),
    ("robot", "nmae", "name"),
])
def test_an_unknown_key_names_itself_and_the_nearest_valid_one(table, typo, meant):
    d = _data()
    d[table][typo] = 0.2
    with pytest.raises(UnknownKeyError) as info:
        parse_robot(d)
    assert str(info.value) == f"robot config: unknown key '{table}.{typo}' (did you mean '{meant}'?)"
    assert info.value.field == f"{table}.{typo}" and info.value.suggestion == meant
    assert isinstance(info.value, ConfigError) and info.value.exit_code == 2


def test_unknown_keys_in_nested_tables_and_arrays_of_tables():
    d = _data()
    d["axes"]["a3"]["jerc"] = 1
    with pytest.raises(UnknownKeyError, match=r"'axes\.a3\.jerc' \(did you mean 'jerk'\?\)"):
        parse_robot(d)
    d = _data()
    d["axes"]["a6"] = {"velocity": 1}
    with pytest.raises(UnknownKeyError, match=r"'axes\.a6'"):
        parse_robot(d)
    d = _data()
    d["machine"]["a5"]["couplng"] = 1
    with pytest.raises(UnknownKeyError, match=r"'machine\.a5\.couplng' \(did you mean 'coupling'\?\)"):
        parse_robot(d)
    d = _data()
    d["workzone"]["blocked"][2]["nmae"] = "x"
    with pytest.raises(UnknownKeyError, match=r"'workzone\.blocked\[2\]\.nmae' \(did you mean 'name'\?\)"):
        parse_robot(d)
    d = _data()
    d["zzz"] = {}
    with pytest.raises(UnknownKeyError, match=r"unknown key 'zzz' \(valid here: robot, geometry"):
        parse_robot(d)


def test_the_shipped_config_uses_known_keys_only_and_every_known_key_is_read():
    check_known_keys(_data())
    d = _data()
    for table, keys in SCHEMA.items():  # every listed key of a flat table is one the parser reads
        if isinstance(keys, tuple):
            for k in keys:
                assert k in d[table] or k in ("tool_length", "coupling_a4", "description"), (table, k)


def test_an_overlong_unknown_key_is_cut_in_the_message():
    d = _data()
    d["geometry"]["k" * 100_000] = 1
    with pytest.raises(UnknownKeyError) as info:
        parse_robot(d)
    assert len(str(info.value)) < 300


@pytest.mark.parametrize("name", ["..", "a/b", "rl5 1450", "ｒｌ５", "", "x" * 129, "r*", 5])
def test_robot_name_obeys_the_name_rule(name):
    d = _data()
    d["robot"]["name"] = name
    with pytest.raises(ConfigError) as info:
        parse_robot(d)
    assert info.value.field == "robot.name" and str(info.value).startswith("robot config: robot.name: ")
    assert len(str(info.value)) < 200


def test_deltaplan_robot_exits_2_with_the_typo_named(tmp_path, capsys):
    f = tmp_path / "typo.toml"
    f.write_text(default_robot_text().replace("tool_length = 0.0", "tool_lenght = 0.2"))
    assert main(["robot", "--robot", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: robot config: unknown key 'geometry.tool_lenght' (did you mean 'tool_length'?)"]
    f.write_text(default_robot_text().replace('name = "rl5-1450"', 'name = ".."'))
    assert main(["robot", "--robot", str(f)]) == 2
    assert capsys.readouterr().err.startswith("error: robot config: robot.name: ")
