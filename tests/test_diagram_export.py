"""`pbdr diagram`: the follow diagram exported as DOT, SVG and PNG, every block named."""

import pytest

from pbdr.cli import main

BLOCKS = ("WaltzLeader", "DancerEstimator", "FollowerMpc", "Omnibase")
# the sensing blocks: the world's mocap, or the world's scanners and the follower's perception
SENSOR = {"sim-velocity": ("MocapSensor",), "experiment-acceleration": ("LrfScanner", "ScanPerception")}


@pytest.mark.parametrize("scenario", ["sim-velocity", "experiment-acceleration"])
def test_pbdr_diagram_writes_dot_svg_png_naming_all_five_blocks(tmp_path, scenario):
    out = tmp_path / "diagram"
    assert main(["diagram", "--scenario", scenario, "--out", str(out)]) == 0
    dot = (out / "diagram.dot").read_text()
    svg = (out / "diagram.svg").read_text()
    png = (out / "diagram.png").read_bytes()
    for block in BLOCKS + SENSOR[scenario]:
        assert f"name={block}" in dot and block in svg, block
    for port in ("predicted_target", "robot_pose", "command", "measured_waist_pose"):
        assert port in dot and port in svg, port
    assert svg.lstrip().startswith("<?xml") and "<svg" in svg
    # the caption under the picture names the scenario and says what the edges' colours mean
    assert f"The follow diagram of scenario {scenario}: the world (" in dot and "Edges: black" in svg
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
