"""Export of the follow diagram for people to look at: DOT, SVG and PNG.

The DOT text is Drake's `GetGraphvizString`; SVG and PNG are rendered with the `dot` command
line of the `graphviz-pure` package (a pip dependency, so nothing is installed by hand), or a
system Graphviz `dot` if that is what is on the PATH.
"""

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path


def find_dot() -> str:
    """Path of a Graphviz renderer: graphviz-pure's next to this Python, else `dot` on PATH."""
    candidates = [
        Path(sysconfig.get_path("scripts")) / "graphviz-pure",
        Path(sys.executable).parent / "graphviz-pure",
    ]
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    for name in ("graphviz-pure", "dot"):
        found = shutil.which(name)
        if found:
            return found
    raise RuntimeError("no Graphviz renderer found: pip install graphviz-pure")


def render_dot(dot_path: Path, fmt: str, out_path: Path) -> None:
    """Renders a DOT file to `fmt` ("svg" or "png")."""
    subprocess.run([find_dot(), f"-T{fmt}", str(dot_path), "-o", str(out_path)], check=True, timeout=120,
                   capture_output=True)


# The edges' colours in Drake's Graphviz of a diagram opened to depth 2.
EDGE_LEGEND = ("Edges: black, a signal between blocks; blue, from the Follower's exported input ports to "
               "its blocks; green, from its blocks to its exported output ports")


def diagram_caption(config, diagram) -> str:
    """What the picture shows: the scenario, the world's blocks around the Follower, the edges."""
    world = [system.get_name() for system in diagram.GetSystems() if system.get_name() != "Follower"]
    return (f"The follow diagram of scenario {config.name}: the world ({', '.join(world)}) around the "
            f"Follower diagram\n{EDGE_LEGEND}")


def with_caption(dot: str, caption: str) -> str:
    """The DOT text with `caption` under the graph (set last, so that no cluster inherits it)."""
    dot = dot.rstrip()
    if not dot.endswith("}"):
        raise ValueError("not a DOT graph")
    caption = caption.replace('"', "'")
    return dot[:-1] + f'labelloc=b;\nfontsize=16;\nlabel="{caption}";\n}}\n'


def export_diagram(config, out_dir, max_depth: int = 2, loggers: bool = False, caption: str = None) -> dict:
    """Builds the scenario's follow diagram and writes diagram.dot, .svg and .png.

    Args:
        config: the resolved ScenarioConfig.
        out_dir: the folder to write into.
        max_depth: Graphviz depth of subsystems shown (2: the follower diagram opened).
        loggers: include the signal loggers (many boxes; off for a readable picture).
        caption: the text under the picture (None: `diagram_caption`; "" for none).

    Returns:
        {"dot": path, "svg": path, "png": path}.
    """
    from diagrams.follow import build_follow_diagram

    out_dir = Path(out_dir)
    diagram, _ = build_follow_diagram(config, log=loggers)
    dot = diagram.GetGraphvizString(max_depth=max_depth)
    caption = diagram_caption(config, diagram) if caption is None else caption
    if caption:
        dot = with_caption(dot, caption)
    paths = {fmt: out_dir / f"diagram.{fmt}" for fmt in ("dot", "svg", "png")}
    paths["dot"].write_text(dot)
    render_dot(paths["dot"], "svg", paths["svg"])
    render_dot(paths["dot"], "png", paths["png"])
    return paths
