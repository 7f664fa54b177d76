"""Parsing the robot and sensor options of ``execute --robot`` (no robot needed)."""

from __future__ import annotations

import pytest

from contact_skills.franka.base import FORCE_LIMIT_VIOLATION, WORKSPACE_VIOLATION
from contact_skills.hardware import connection as hw


def test_robot_and_sensor_targets():
    assert hw.parse_robot("fr3:172.16.0.2") == hw.RobotTarget("fr3", "172.16.0.2")
    assert hw.parse_robot("panda:robot.local").kind == "panda"
    for bad in ("ur5:1.2.3.4", "fr3", "fr3:"):
        with pytest.raises(ValueError, match="fr3:IP or panda:IP"):
            hw.parse_robot(bad)
    assert hw.parse_ft("robot") == hw.SensorTarget("robot")
    assert hw.parse_ft("netft:192.168.1.1") == hw.SensorTarget("netft", "192.168.1.1", 49152)
    assert hw.parse_ft("netft:10.0.0.5:50000,cpf=1000000,cpt=2e6") == hw.SensorTarget(
        "netft", "10.0.0.5", 50000, 1e6, 2e6)
    with pytest.raises(ValueError, match="--ft takes"):
        hw.parse_ft("ati:1.2.3.4")
    with pytest.raises(ValueError, match="unknown"):
        hw.parse_ft("netft:1.2.3.4,gain=2")


def test_calibration_from_the_sensors_netftapi2_xml():
    xml = ("<netft><cfgcpf>1000000</cfgcpf><cfgcpt>1000000</cfgcpt><scfgfu>N</scfgfu>"
           "<scfgtu>Nm</scfgtu></netft>")
    assert hw.parse_calibration(xml) == (1e6, 1e6)
    with pytest.raises(ValueError, match="cfgcpf"):
        hw.parse_calibration("<netft><cfgcpt>1</cfgcpt></netft>")


def test_workspace_guard_from_the_options():
    g = hw.workspace_guard([0.2, -0.3, 0.0, 0.7, 0.3, 0.6], 40.0)
    assert g.violation([0.5, 0.0, 0.7], [0.0] * 6) == WORKSPACE_VIOLATION
    assert g.violation([0.5, 0.0, 0.3], [41.0, 0, 0, 0, 0, 0]) == FORCE_LIMIT_VIOLATION
    with pytest.raises(ValueError, match="six numbers"):
        hw.workspace_guard([0.0, 1.0], None)


def test_an_unreadable_sensor_calibration_names_the_url_and_the_alternative(monkeypatch):
    """The Net F/T's web server refuses (issue 28: the bare urlopen error): the one line names
    the URL, the sensor and the cpf=/cpt= way round it, before any robot is contacted."""
    import urllib.error
    import urllib.request

    def refused(url, timeout):
        raise urllib.error.URLError(ConnectionRefusedError(111, "Connection refused"))

    monkeypatch.setattr(urllib.request, "urlopen", refused)
    with pytest.raises(ValueError) as e:
        hw.connect(hw.parse_robot("fr3:192.0.2.1"), hw.parse_ft("netft:192.0.2.7"),
                   tcp=(0.0, 0.0, 0.1))
    message = str(e.value)
    assert "http://192.0.2.7/netftapi2.xml" in message and "Connection refused" in message
    assert "--ft netft:192.0.2.7,cpf=N,cpt=N" in message
