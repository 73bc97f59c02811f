"""Scenario files: loading, --set overrides, and the errors they raise (file, key, value, fix)."""

from __future__ import annotations

import pytest
from helpers import (
    PAPER_ADVANCED,
    PAPER_SIMPLE,
    point_mass_fleet,
    scenario,
    to_toml,
    write_scenario,
)

from fleet.errors import ScenarioError
from fleet.io.build import build_system
from fleet.io.scenario import apply_override, load_scenario, read_toml


def test_demo_scenarios_load_with_the_papers_parameters():
    simple, advanced = load_scenario(PAPER_SIMPLE), load_scenario(PAPER_ADVANCED)
    for sc in (simple, advanced):
        f = sc.cfg.formation
        assert (f.sensing_radius, f.avoidance_radius, f.graph, f.space) == (
            15.0,
            10.0,
            "path",
            "joint",
        )
        assert (sc.cfg.control.b, sc.cfg.control.k) == (10.0, 10.0)
        assert [a.q0 for a in sc.cfg.agents] == [
            [-50.0, -50.0],
            [50.0, -50.0],
            [50.0, 50.0],
            [-50.0, 50.0],
        ]
    assert simple.cfg.observer.type == "simple" and simple.cfg.observer.s == 20.0
    assert advanced.cfg.observer.type == "advanced" and advanced.cfg.observer.L == [7.0, 7.0]
    assert simple.name == "paper_simple_do" and simple.source == str(PAPER_SIMPLE)


def test_toml_helper_round_trips(tmp_path):
    raw = point_mass_fleet(
        [[0.0, 0.0], [20.0, 0.0]],
        agent_disturbances={1: [{"type": "constant", "value": [1.0, 2.0]}]},
    )
    path = write_scenario(tmp_path, raw)
    assert read_toml(path) == raw
    assert load_scenario(path).cfg == scenario(raw).cfg


@pytest.mark.parametrize(
    ("item", "path", "value"),
    [
        ("control.b=20", ("control", "b"), 20),
        ("control.b = 2.5e1", ("control", "b"), 25.0),
        ("observer.type=advanced", ("observer", "type"), "advanced"),  # bare word: a string
        ("observer.L=[3.0, 4.0]", ("observer", "L"), [3.0, 4.0]),
        ("agents[1].q0=[1, 2]", ("agents", 1, "q0"), [1, 2]),
        ("agents.2.v0=[0.5, 0.5]", ("agents", 2, "v0"), [0.5, 0.5]),
        ("formation.r_bar=12.0", ("formation", "r_bar"), 12.0),  # a new key
        ("simulation.seed=3", ("simulation", "seed"), 3),
        ("control.boundary_layer=0.01", ("control", "boundary_layer"), 0.01),
    ],
)
def test_overrides_set_values_in_toml_syntax(item, path, value):
    raw = read_toml(PAPER_SIMPLE)
    apply_override(raw, item, "x.toml")
    node = raw
    for p in path:
        node = node[p]
    assert node == value and type(node) is type(value)


def test_overrides_are_validated_like_the_file():
    sc = load_scenario(PAPER_SIMPLE, ["control.b=20", "agents[1].q0=[60, -50]"])
    assert sc.cfg.control.b == 20.0 and sc.cfg.agents[1].q0 == [60.0, -50.0]
    assert load_scenario(PAPER_SIMPLE).cfg.control.b == 10.0  # the file is untouched


@pytest.mark.parametrize(
    ("items", "key", "fragments"),
    [
        (["control.bb=3"], "control.bb", ["unknown key 'bb'", "did you mean 'b'?"]),
        (["control.b=abc"], "control.b", ["valid number", "'abc'"]),
        (["control.b=-2"], "control.b", ["greater than 0", "-2"]),
        (["agents[9].q0=[1, 2]"], "agents[9]", ["out of range", "there are 4"]),
        (["control.b"], None, ["key=value", "'control.b'"]),
        (["control..b=1"], None, ["not a key path"]),
        (["observer.type=magic"], "observer.type", ["one of", "'magic'"]),
    ],
)
def test_bad_overrides_raise_scenario_errors(items, key, fragments):
    with pytest.raises(ScenarioError) as info:
        load_scenario(PAPER_SIMPLE, items)
    err = info.value
    # blamed on the --set argument, in the file it overrides (issue 15)
    assert err.source == f"{PAPER_SIMPLE}: --set '{items[0]}'" and err.key == key
    for frag in fragments:
        assert frag in str(err)


def _raw():
    return read_toml(PAPER_SIMPLE)


def _mutate(fn):
    raw = _raw()
    fn(raw)
    return raw


@pytest.mark.parametrize(
    ("raw", "key", "fragments"),
    [
        # a typo of a required key: the unknown key and its suggestion come first
        (
            _mutate(
                lambda r: r["formation"].update(sensing_radiu=r["formation"].pop("sensing_radius"))
            ),
            "formation.sensing_radiu",
            ["unknown key 'sensing_radiu'", "did you mean 'sensing_radius'?"],
        ),
        (
            _mutate(lambda r: r["agents"][0].update(q=[1.0, 2.0])),
            "agents[0].q",
            ["unknown key 'q'", "q0"],
        ),
        (_mutate(lambda r: r["control"].update(b="ten")), "control.b", ["valid number", "'ten'"]),
        (_mutate(lambda r: r["control"].update(b=True)), "control.b", ["valid number", "True"]),
        (_mutate(lambda r: r["control"].update(k=0)), "control.k", ["greater than 0", "got 0"]),
        (_mutate(lambda r: r["control"].update(b=float("nan"))), "control.b", ["finite", "nan"]),
        (
            _mutate(lambda r: r["simulation"].update(dt=float("inf"))),
            "simulation.dt",
            ["finite", "inf"],
        ),
        (
            _mutate(lambda r: r["formation"].update(graph="tree")),
            "formation.graph",
            ["one of", "'tree'"],
        ),
        (
            _mutate(lambda r: r["disturbance"][0].update(type="pulse")),
            "disturbance[0]",
            ["'constant', 'pulses', 'sine'", "'pulse'"],
        ),
        (_mutate(lambda r: r["agents"].append(dict(r["agents"][0]))), "agents", ["unique", "a1"]),
        (_mutate(lambda r: r.update(agents=[])), "agents", ["at least 1"]),
        (_mutate(lambda r: r.pop("control")), "control", ["required key is missing"]),
    ],
)
def test_schema_errors_name_key_value_and_fix(raw, key, fragments):
    with pytest.raises(ScenarioError) as info:
        scenario(raw, "bad.toml")
    assert info.value.key == key and info.value.source == "bad.toml"
    assert str(info.value).startswith(f"bad.toml: {key}: ")
    for frag in fragments:
        assert frag in str(info.value)


@pytest.mark.parametrize(
    ("change", "key", "fragments"),
    [
        (
            lambda r: r["formation"].update(sensing_radius=10.0),
            "formation.sensing_radius",
            ["R = 10.0", "larger than", "r = 10.0"],
        ),
        (lambda r: r["formation"].update(r_bar=20.0), "formation.r_bar", ["strictly between"]),
        (
            lambda r: r["agents"][1].update(q0=[50.0, -50.0, 3.0]),
            "agents[1].q0",
            ["2 entries", "[50.0, -50.0, 3.0]"],
        ),
        (
            lambda r: r["agents"][1].update(q0=[-45.0, -50.0]),
            "agents",
            ["'a1' and 'a2'", "5 apart", "more than r apart"],
        ),
        (
            lambda r: r["formation"].update(edges=[["a1", "a2"], ["a3", "a4"]]),
            "formation.edges",
            ["components {a1, a2} | {a3, a4}", "add an edge"],
        ),
        (
            lambda r: r["formation"].update(edges=[["a1", "a9"]]),
            "formation.edges",
            ["'a9'", "a1, a2, a3, a4"],
        ),
        (
            lambda r: r["agents"][2].update(robot="planar_pointmass"),
            "agents[2].robot",
            ["'planar_pointmass'", "did you mean 'planar_point_mass'", "known robots"],
        ),
        (
            lambda r: r["formation"].update(target=[1.0, 2.0, 3.0]),
            "formation.target",
            ["2 entries"],
        ),
        (lambda r: r["simulation"].update(dt=30.0), "simulation.dt", ["longer than the duration"]),
        (lambda r: r["simulation"].update(record_dt=1e308), "simulation.record_dt", ["longer than the duration"]),
        (
            lambda r: r["disturbance"].append(
                {"type": "pulses", "low": -1.0, "high": 1.0, "period": 0.7}
            ),
            "observer.eta",
            ["arbitrarily close", "give eta as a number"],
        ),
    ],
)
def test_model_errors_name_key_value_and_fix(change, key, fragments):
    raw = _raw()
    change(raw)
    with pytest.raises(ScenarioError) as info:
        build_system(scenario(raw, "bad.toml"))
    assert info.value.key == key and info.value.source == "bad.toml"
    for frag in fragments:
        assert frag in str(info.value)


def test_unknown_frame_lists_the_known_frames():
    raw = _raw()
    raw["formation"].update(space="task", target=[0.0, 0.0, 0.0])
    raw["agents"][1]["frame"] = "eex"
    with pytest.raises(ScenarioError) as info:
        build_system(scenario(raw, "bad.toml"))
    assert info.value.key == "agents[1].frame"
    assert "'eex'" in str(info.value) and "ee" in str(info.value).split("frames:")[1]


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (b"", "file is empty"),
        (b"   \n\n", "file is empty"),
        (b"\x00\x01\x02binary", "binary file"),
        (b"\xff\xfe[formation]\n", "not UTF-8"),
        (b"[formation\nx = 1\n", "invalid TOML"),
        (b"b = = 3\n", "invalid TOML"),
    ],
)
def test_unreadable_files_raise_scenario_errors(tmp_path, content, fragment):
    path = tmp_path / "s.toml"
    path.write_bytes(content)
    with pytest.raises(ScenarioError, match=fragment) as info:
        load_scenario(path)
    assert info.value.source == str(path)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match="is a directory"):
        load_scenario(tmp_path)


def test_scenario_values_are_data_never_code(tmp_path):
    marker = tmp_path / "pwned"
    raw = _raw()
    raw["name"] = f"__import__('os').system('touch {marker}')"
    raw["agents"][0]["robot"] = f"$(touch {marker})"
    path = tmp_path / "evil.toml"
    path.write_text(to_toml(raw))
    sc = load_scenario(path, [f"description=__import__('os').system('touch {marker}')"])
    with pytest.raises(ScenarioError, match="agents\\[0\\].robot: URDF file .* does not exist"):
        build_system(sc)
    assert not marker.exists()
    assert sc.name.startswith("__import__")  # kept as the string it is


def test_validated_configuration_is_frozen():
    sc = load_scenario(PAPER_SIMPLE)
    with pytest.raises(Exception, match="frozen"):
        sc.cfg.control.b = 3.0
