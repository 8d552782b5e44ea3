"""Scenario files: defaults, loading, overrides, dumping, and ScenarioError messages."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from estimator.matching import parse_matcher_spec
from swarm_runtime.errors import ScenarioError, SwarmError
from swarm_runtime.scenario import (
    Scenario,
    apply_overrides,
    dump_scenario,
    load_scenario,
    parse_scalar,
    read_scenario_yaml,
    scenario_from_dict,
)
from swarm_runtime.wire import WireEncoding

REPO_SCENARIOS = sorted((Path(__file__).resolve().parents[3] / "scenarios").glob("*.yaml"))

SMALL = """\
name: small-test
seed: 3
duration_s: 2.5
rate_hz: 20
matcher: simple@0.9
formation:
  drones: 3
sensors:
  camera:
    fov_deg: 90
    slots: 4
world:
  obstacles:
    - {x_m: 1.0, y_m: 2.0, radius_m: 0.3}
"""


def _write(tmp_path: Path, text: str, name: str = "scen.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _error(tmp_path: Path, text: str, overrides: list[str] | None = None) -> tuple[str, Path]:
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(p, overrides)
    return str(info.value), p


# ---- defaults and loading ------------------------------------------------------------------


def test_defaults_load() -> None:
    s = Scenario()
    assert s == scenario_from_dict({})
    assert s.n_drones == 5 and s.seed == 0 and str(s.matcher) == "simple@0.99"
    assert s.n_frames == 200 and s.dt_s == pytest.approx(0.1)
    assert s.sensors.camera.fov_deg == 180.0 and s.faults.packet_loss == 0.0
    assert s.matcher.threshold == 0.99


def test_models_are_frozen() -> None:
    s = Scenario()
    with pytest.raises(ValueError):
        s.seed = 3


def test_load_scenario_from_tmp_yaml(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, SMALL))
    assert s.name == "small-test" and s.seed == 3 and s.n_drones == 3
    assert s.n_frames == 50 and s.dt_s == pytest.approx(0.05)
    assert s.sensors.camera.fov_deg == 90.0 and s.sensors.camera.slots == 4
    assert s.sensors.camera.range_m == 15.0  # untouched default
    assert len(s.world.obstacles) == 1 and s.world.obstacles[0].height_m == 20.0
    assert load_scenario(str(tmp_path / "scen.yaml")) == s  # str paths work too


@pytest.mark.parametrize("path", REPO_SCENARIOS, ids=lambda p: p.name)
def test_repository_scenarios_load(path: Path) -> None:
    s = load_scenario(path)
    assert s.n_frames >= 1
    assert s.matcher == parse_matcher_spec(str(s.matcher))


def test_n_frames_is_at_least_one() -> None:
    assert scenario_from_dict({"duration_s": 0.001, "rate_hz": 1}).n_frames == 1


# ---- overrides -----------------------------------------------------------------------------


def test_apply_overrides(tmp_path: Path) -> None:
    sets = ["seed=7", "sensors.camera.fov_deg=120", "faults.packet_loss=0.3"]
    s = load_scenario(_write(tmp_path, SMALL), sets)
    assert s.seed == 7 and isinstance(s.seed, int)
    assert s.sensors.camera.fov_deg == 120.0
    assert s.sensors.camera.slots == 4  # sibling keys survive
    assert s.faults.packet_loss == pytest.approx(0.3)


def test_apply_overrides_does_not_mutate_its_input() -> None:
    data: dict[str, Any] = {"sensors": {"camera": {"fov_deg": 90}}, "seed": 1}
    out = apply_overrides(data, ["sensors.camera.fov_deg=120", "world.area_m=[10, 20, 3]"], "x")
    assert data == {"sensors": {"camera": {"fov_deg": 90}}, "seed": 1}
    assert out["sensors"]["camera"]["fov_deg"] == 120 and out["seed"] == 1
    assert scenario_from_dict(out).world.area_m == (10.0, 20.0, 3.0)


def test_later_override_wins() -> None:
    assert apply_overrides({}, ["seed=1", "seed=2"], "x") == {"seed": 2}


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("7", 7),
        ("0.3", 0.3),
        ("true", True),
        ("[1, 2]", [1, 2]),
        ("simple@0.9", "simple@0.9"),
        ("none", "none"),
        ("{a: 1", "{a: 1"),
    ],
)
def test_parse_scalar(text: str, value: Any) -> None:
    assert parse_scalar(text) == value


@pytest.mark.parametrize("item", ["seed", "=7", " =7", ""])
def test_bad_set_syntax(tmp_path: Path, item: str) -> None:
    msg, p = _error(tmp_path, SMALL, [item])
    assert str(p) in msg and "KEY=VALUE" in msg and repr(item) in msg


def test_override_error_names_the_field_and_the_overrides(tmp_path: Path) -> None:
    msg, p = _error(tmp_path, SMALL, ["faults.packet_loss=1.5"])
    assert str(p) in msg and "--set faults.packet_loss=1.5" in msg
    assert "faults.packet_loss" in msg and "1.5" in msg


def test_override_of_unknown_key(tmp_path: Path) -> None:
    msg, _ = _error(tmp_path, SMALL, ["sensors.camera.fov=120"])
    assert "sensors.camera.fov" in msg and "unknown key" in msg


# ---- validation errors ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "field", "hint"),
    [
        ("sede: 3\n", "sede", "unknown key"),
        ("sensors:\n  camera:\n    fovdeg: 90\n", "sensors.camera.fovdeg", "unknown key"),
        (
            "world:\n  obstacles:\n    - {x_m: 1, y_m: 2, radius_m: 1, h: 2}\n",
            "world.obstacles.0.h",
            "unknown key",
        ),
        ("seed: abc\n", "seed", "valid integer"),
        ("formation:\n  drones: [1, 2]\n", "formation.drones", "valid integer"),
        ("sensors: 5\n", "sensors", "SensorsConfig"),
        ("mode: fast\n", "mode", "lockstep"),
        ("rate_hz: -10\n", "rate_hz", "greater than 0"),
        ("rate_hz: 1000\n", "rate_hz", "less than or equal to 100"),
        ("sensors:\n  uwb:\n    noise_m: -0.1\n", "sensors.uwb.noise_m", "greater than or equal"),
        ("faults:\n  packet_loss: 1.5\n", "faults.packet_loss", "less than or equal to 1"),
        ("sensors:\n  camera:\n    miss_prob: -0.1\n", "sensors.camera.miss_prob", "greater"),
        ("formation:\n  drones: 0\n", "formation.drones", "greater than or equal to 1"),
        ("seed: -1\n", "seed", "greater than or equal to 0"),
        ("world:\n  forest:\n    radius_m: [0.5, 0.1]\n", "world.forest.radius_m", "min <= max"),
        ("world:\n  area_m: [1, 2]\n", "world.area_m.2", "Field required"),
        ("name: 'has space'\n", "name", "pattern"),
        ("duration_s: .inf\n", "duration_s", "finite"),
        ("formation:\n  spin_rad_s: .nan\n", "formation.spin_rad_s", "finite"),
    ],
)
def test_validation_errors_name_file_and_field(
    tmp_path: Path, text: str, field: str, hint: str
) -> None:
    msg, p = _error(tmp_path, text)
    assert msg.startswith(f"{p}: invalid scenario")
    assert f"{field}: " in msg
    assert hint in msg


def test_all_problems_are_reported(tmp_path: Path) -> None:
    msg, _ = _error(tmp_path, "seed: -1\nrate_hz: 0\nbogus: 1\n")
    assert "(3 problems)" in msg
    for field in ("seed", "rate_hz", "bogus"):
        assert f"{field}: " in msg


def test_huber_delta_may_be_infinite_to_disable_the_robust_loss() -> None:
    assert scenario_from_dict({"pgo": {"huber_delta": float("inf")}}).pgo.huber_delta == float(
        "inf"
    )
    with pytest.raises(ScenarioError, match="pgo.huber_delta"):
        scenario_from_dict({"pgo": {"huber_delta": float("nan")}})


@pytest.mark.parametrize("matcher", ["none", "learned", "simple@0.9", "simple@.5", "simple@0.05"])
def test_good_matcher_strings(matcher: str) -> None:
    spec = scenario_from_dict({"matcher": matcher}).matcher
    assert str(spec) == matcher and spec == parse_matcher_spec(matcher)  # parsed once


@pytest.mark.parametrize(
    "matcher",
    [
        "simple",
        "simple@",
        "simple@1",
        "simple@1.0",
        "simple@1.5",
        "simple@0",
        "simple@0.0",
        "simple@.000",
        "simple@-0.5",
        "greedy",
        "none\n",
        "learned ",
        "Simple@0.9",
    ],
)
def test_bad_matcher_string(tmp_path: Path, matcher: str) -> None:
    msg, p = _error(tmp_path, yaml.safe_dump({"matcher": matcher}))
    assert str(p) in msg and "matcher: " in msg
    assert "'simple@T' with 0 < T < 1" in msg


# ---- file errors ---------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "nope.yaml"
    with pytest.raises(ScenarioError, match="no such scenario file") as info:
        load_scenario(p)
    assert str(p) in str(info.value)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path)  # a directory is not a scenario file


def test_invalid_yaml_names_the_line(tmp_path: Path) -> None:
    msg, p = _error(tmp_path, "seed: 1\nrate_hz: 10\nworld: [1, 2\nname: x\n")
    assert msg.startswith(f"{p}: not valid YAML at line ")
    line = int(msg.split(" at line ")[1].split(",")[0])
    assert line in (3, 4)  # the unclosed bracket opens on line 3; the parser stops at 4


def test_invalid_yaml_tab_indentation(tmp_path: Path) -> None:
    msg, p = _error(tmp_path, "seed: 1\nsensors:\n\tcamera: {}\n")
    assert str(p) in msg and "not valid YAML at line 3" in msg


def test_not_utf8(tmp_path: Path) -> None:
    p = tmp_path / "bin.yaml"
    p.write_bytes(b"seed: \xff\xfe\n")
    with pytest.raises(ScenarioError, match="UTF-8"):
        load_scenario(p)


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("", "got empty"),
        ("# only a comment\n", "got empty"),
        ("- seed: 1\n- rate_hz: 2\n", "got a list"),
        ("42\n", "got a int"),
        ("just text\n", "got a str"),
    ],
)
def test_not_a_mapping(tmp_path: Path, text: str, kind: str) -> None:
    msg, p = _error(tmp_path, text)
    assert msg == f"{p}: a scenario must be a YAML mapping of keys, {kind}"


def test_scenario_from_dict_rejects_non_mappings() -> None:
    with pytest.raises(ScenarioError, match="<scenario>: a scenario must be a YAML mapping"):
        scenario_from_dict([1, 2])
    with pytest.raises(ScenarioError, match="got empty"):
        scenario_from_dict(None, "cli")


def test_read_scenario_yaml_returns_the_raw_mapping(tmp_path: Path) -> None:
    data = read_scenario_yaml(_write(tmp_path, SMALL))
    assert data["seed"] == 3 and data["sensors"] == {"camera": {"fov_deg": 90, "slots": 4}}


def test_scenario_error_is_a_swarm_error() -> None:
    assert issubclass(ScenarioError, SwarmError)


# ---- dumping -------------------------------------------------------------------------------


@pytest.mark.parametrize("source", ["defaults", "small", "overridden"])
def test_dump_scenario_round_trip(tmp_path: Path, source: str) -> None:
    if source == "defaults":
        s = Scenario()
    elif source == "small":
        s = load_scenario(_write(tmp_path, SMALL))
    else:
        sets = ["pgo.huber_delta=.inf", "network.run_id=abc", "description=a longer text"]
        s = load_scenario(_write(tmp_path, SMALL), sets)
    text = dump_scenario(s)
    raw = yaml.safe_load(text)
    assert isinstance(raw, dict) and raw["seed"] == s.seed
    assert "sensors" in raw and "fov_deg" in raw["sensors"]["camera"]  # defaults written out
    back = load_scenario(_write(tmp_path, text, "dumped.yaml"))
    assert back == s
    assert dump_scenario(back) == text


def test_wire_encoding_defaults_to_compact_and_is_one_flag_away(tmp_path: Path) -> None:
    assert Scenario().network.encoding is WireEncoding.COMPACT
    s = load_scenario(_write(tmp_path, SMALL), ["network.encoding=float64"])
    assert s.network.encoding is WireEncoding.FLOAT64
    assert yaml.safe_load(dump_scenario(s))["network"]["encoding"] == "float64"
    with pytest.raises(ScenarioError, match="network.encoding"):
        load_scenario(_write(tmp_path, SMALL), ["network.encoding=float16"])
