"""package.xml names every ROS package the code uses (message packages of the topic contract, rclpy, the
launch file's imports) and accounts for every Python dependency of requirements.txt."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _deps() -> set[str]:
    root = ET.parse(REPO / "package.xml").getroot()
    return {e.text.strip() for e in root if e.tag in ("exec_depend", "depend")}


def test_every_message_package_of_the_contract_is_an_exec_depend():
    from tls_registration.io import messages as M

    used = {v.split("/")[0] for k, v in vars(M).items() if k.isupper() and isinstance(v, str) and v.count("/msg/") == 1}
    used |= {"builtin_interfaces", "std_msgs", "rclpy"}
    assert used <= _deps(), used - _deps()


def test_the_launch_files_imports_are_exec_depends():
    text = (REPO / "launch" / "onboard.launch.py").read_text()
    pkgs = set(re.findall(r"^\s*(?:from|import) (\w+)", text, re.M)) - {"os"}
    assert pkgs <= _deps(), pkgs - _deps()


def test_every_python_requirement_is_a_rosdep_key_or_named_for_pip():
    xml = (REPO / "package.xml").read_text()
    keys = {d for d in _deps() if d.startswith("python3-")}
    for line in (REPO / "requirements.txt").read_text().splitlines():
        name = re.split(r"[<>=\[ ]", line.strip(), maxsplit=1)[0]
        if not name or name.startswith("#"):
            continue
        key = "python3-" + {"pyyaml": "yaml"}.get(name, name)
        assert key in keys or re.search(rf"\b{re.escape(name)}\b", xml.split("without a Debian package")[1]), name
