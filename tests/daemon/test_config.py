"""Config loading: defaults, path resolution, and one clear line per error."""

from __future__ import annotations

from pathlib import Path

import pytest

from fare_patrol.daemon.config import ConfigError, DaemonConfig, load_config
from tests.helpers.maps import ROOT

NAV2 = "robot_id: r1\nmap: m.yaml\nbridge:\n  kind: nav2\n  nav2:\n"


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def test_minimal_config_gets_the_documented_defaults(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, "robot_id: r1\nmap: maps/m.yaml\n"))
    assert config.map == tmp_path / "maps" / "m.yaml"
    assert config.state_dir == tmp_path / "state"
    assert config.logging.mcap_dir == tmp_path / "logs"
    assert config.remote_commands.enabled is False
    assert config.failure.retries == 2 and config.failure.skip is True
    assert config.failure.ack_timeout_s == 2.0 and config.failure.ack_timeout_wall_s == 0.1
    assert config.failure.max_resends == 3
    assert config.revisit.deadline_factor == 1.5
    options = config.plan_options()
    assert options.robot.v_lin_mps == 0.3 and options.strategy == "lattice"
    assert options.sensor.range_m == 5.0


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        ("robot_id: r1\n", "map", "Field required"),
        ("robot_id: 'bad id'\nmap: m.yaml\n", "robot_id", "pattern"),
        ("robot_id: r1\nmap: m.yaml\nsensor:\n  fov_deg: 0\n", "sensor.fov_deg", "greater than"),
        ("robot_id: r1\nmap: m.yaml\nfailure:\n  retires: 2\n", "failure.retires", "Extra"),
        ("robot_id: r1\nmap: m.yaml\nzenoh:\n  mode: mesh\n", "zenoh.mode", "peer"),
        (
            "robot_id: r1\nmap: m.yaml\nfailure:\n  max_resends: -1\n",
            "failure.max_resends",
            "greater than",
        ),
        ("robot_id: r1\nmap: m.pgm\n", "map", "not a map_server YAML"),
        ("robot_id: r1\nmap: m.yaml\nplanner:\n  strategy: best\n", "planner.strategy", "lattice"),
        (
            "robot_id: r1\nmap: m.yaml\nrevisit:\n  deadline_factor: .nan\n",
            "revisit.deadline_factor",
            "",
        ),
        ("- a\n- b\n", "<top level>", "mapping"),
        ("", "<top level>", "empty"),
        ("robot_id: [\n", "line", "invalid YAML"),
        ("robot_id: r1\nmap: m.yaml\nsource: x\n", "source", "Extra"),
        ("robot_id: r1\nmap: m.yaml\nbridge:\n  kind: ros\n", "bridge.kind", "'fare' or 'nav2'"),
        (NAV2 + "    flavour: dds\n", "bridge.nav2.flavour", "'ros2dds' or 'rmw_zenoh'"),
        (NAV2 + "    namespace: bot1\n", "bridge.nav2.namespace", "must be '/' or like '/bot1'"),
        (NAV2 + "    map_topic: /my map\n", "bridge.nav2.map_topic", "letters, digits"),
        (NAV2 + "    distro: iron\n", "bridge.nav2.distro", "'humble', 'jazzy' or 'kilted'"),
        (NAV2 + "    domain_id: 300\n", "bridge.nav2.domain_id", "less than or equal to 232"),
        (NAV2 + "    pose_source: odom\n", "bridge.nav2.pose_source", "amcl_pose"),
        (NAV2 + "    frame_id: 'm a p'\n", "bridge.nav2.frame_id", "pattern"),
        (NAV2 + "    retry_max_s: 0.1\n", "bridge.nav2", "retry_max_s must be >= retry_initial_s"),
        (
            "robot_id: r1\nmap: m.yaml\nbridge:\n  kind: nav2\n  flavour: rmw_zenoh\n",
            "bridge",
            "'flavour' belongs under bridge.nav2",
        ),
        (
            "robot_id: r1\nmap: m.yaml\nbridge:\n  nav2:\n    distro: humble\n",
            "bridge",
            "kind is 'fare' (set kind: nav2)",
        ),
        (
            "robot_id: r1\nmap: m.yaml\nbridge:\n  kind: nav2\n  use_bridge_clock: false\n",
            "bridge",
            "set nav2.use_sim_time",
        ),
    ],
)
def test_each_error_is_one_line_naming_file_and_field(
    tmp_path: Path, text: str, field: str, words: str
) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: {field}")
    assert words in message


def test_a_missing_file_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")


def test_several_errors_report_the_first_and_count_the_rest(tmp_path: Path) -> None:
    path = write(tmp_path, "robot_id: r1\nmap: m.yaml\nrobot:\n  radius_m: -1\n  v_lin_mps: 0\n")
    with pytest.raises(ConfigError, match=r"robot.radius_m: .*\(and 1 more problem\)"):
        load_config(path)


@pytest.mark.parametrize(
    "name", ["default.yaml", "robot.yaml", "warehouse.yaml", "nav2_robot.yaml"]
)
def test_the_shipped_configs_load(name: str) -> None:
    config = load_config(ROOT / "configs" / name)
    assert isinstance(config, DaemonConfig)
    assert config.zenoh_settings() is not None


def test_zenoh_file_is_resolved_against_the_config(tmp_path: Path) -> None:
    config = load_config(write(tmp_path, "robot_id: r1\nmap: m.yaml\nzenoh:\n  file: z.json5\n"))
    assert config.zenoh.file == tmp_path / "z.json5"
    assert config.zenoh_settings().file == str(tmp_path / "z.json5")


def test_the_nav2_bridge_settings_and_which_clock_is_followed(tmp_path: Path) -> None:
    fare = load_config(write(tmp_path, "robot_id: r1\nmap: m.yaml\n"))
    assert fare.bridge.kind == "fare" and fare.bridge.follows_bridge_clock
    nav2 = load_config(write(tmp_path, NAV2 + "    namespace: /bot1\n    map_topic: null\n"))
    settings = nav2.bridge.nav2
    assert nav2.bridge.kind == "nav2" and not nav2.bridge.follows_bridge_clock  # wall clock
    assert (settings.flavour, settings.distro, settings.namespace) == ("ros2dds", "jazzy", "/bot1")
    assert (settings.pose_source, settings.frame_id, settings.map_topic) == (
        "amcl_pose",
        "map",
        None,
    )
    sim = load_config(write(tmp_path, NAV2 + "    use_sim_time: true\n"))
    assert sim.bridge.follows_bridge_clock
    # a dumped config loads again (the demo re-validates dumps)
    again = DaemonConfig.model_validate(nav2.model_dump(mode="json"))
    assert again.bridge == nav2.bridge
