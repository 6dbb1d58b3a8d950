"""One logger for many signals: the output ports concatenated through a Multiplexer into one
VectorLogSink (one publish event per period instead of one per signal)."""

from typing import Dict, Tuple

from pydrake.systems.primitives import LogVectorOutput, Multiplexer, VectorLogSink


def log_ports(builder, ports: Dict[str, object], period_s: float, name: str = "log_all") -> Tuple[VectorLogSink, Dict[str, slice]]:
    """Logs every port of `ports` (name -> OutputPort) at `period_s` in one VectorLogSink.

    Returns:
        (logger, rows): the sink, and per name its rows in the sink's data.
    """
    mux = builder.AddSystem(Multiplexer([port.size() for port in ports.values()]))
    mux.set_name(f"{name}_signals")
    rows, start = {}, 0
    for i, (key, port) in enumerate(ports.items()):
        builder.Connect(port, mux.get_input_port(i))
        rows[key] = slice(start, start + port.size())
        start += port.size()
    logger = LogVectorOutput(mux.get_output_port(0), builder, period_s)
    logger.set_name(name)
    return logger, rows
